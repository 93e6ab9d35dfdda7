"""The latency targets of the fault table: asserted in `make faults`, with slack in `make test`.

bench/fault_table.py tabulates what the fault tests measured and fails on a measurement that
missed its target; test_faults.assert_latency holds a latency to its target when measuring
(COIL_DEPLOY_FAULT_LOG set) and to LOADED_SLACK times it otherwise.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import test_faults
from graph_helpers import ROOT

TABLE = ROOT / 'bench' / 'fault_table.py'


def _table(tmp_path, rows):
    m = tmp_path / 'measurements.jsonl'
    m.write_text(''.join(json.dumps(r) + '\n' for r in rows))
    out = tmp_path / 'latency.json'
    proc = subprocess.run([sys.executable, str(TABLE), str(m), '--out', str(out)],
                          capture_output=True, text=True, timeout=60)
    return proc, json.loads(out.read_text())


def test_table_passes_when_every_run_met_its_target(tmp_path):
    proc, table = _table(tmp_path, [
        {'fault': 'kill -9 joint_controller', 'latency_ms': 12.0, 'target_ms': 100.0},
        {'fault': 'kill -9 joint_controller', 'latency_ms': 30.0, 'target_ms': 100.0},
        {'fault': 'SIGINT to bringup', 'latency_ms': None}])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    entry = table['kill -9 joint_controller']
    assert entry['median_ms'] == 21.0 and entry['worst_ms'] == 30.0
    assert entry['target_ms'] == 100.0 and entry['missed'] == 0


def test_table_fails_on_a_missed_target_and_names_it(tmp_path):
    proc, table = _table(tmp_path, [
        {'fault': 'foreign Bool false on /safety/break', 'latency_ms': 20.0, 'target_ms': 100.0},
        {'fault': 'foreign Bool false on /safety/break', 'latency_ms': 356.6,
         'target_ms': 100.0}])
    assert proc.returncode == 1
    assert 'MISSED: foreign Bool false on /safety/break: 356.6 ms, target 100 ms' in proc.stdout
    assert table['foreign Bool false on /safety/break']['missed'] == 1


def test_latency_is_held_to_its_target_when_measuring(tmp_path, monkeypatch):
    log = tmp_path / 'm.jsonl'
    monkeypatch.setenv('COIL_DEPLOY_FAULT_LOG', str(log))
    assert test_faults.latency_bound(100.0) == 100.0
    test_faults.assert_latency('probe', 99.0)
    with pytest.raises(AssertionError, match='bound 100 ms'):
        test_faults.assert_latency('probe', 101.0)
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(r['latency_ms'], r['target_ms']) for r in rows] == [(99.0, 100.0), (101.0, 100.0)]


def test_latency_has_slack_in_make_test_but_still_a_bound(monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_FAULT_LOG', raising=False)
    bound = test_faults.latency_bound(100.0)
    assert bound == 100.0 * test_faults.LOADED_SLACK
    test_faults.assert_latency('probe', 356.6)
    with pytest.raises(AssertionError):
        test_faults.assert_latency('probe', bound)
    with pytest.raises(AssertionError):
        test_faults.assert_latency('probe', -1.0)              # a kill measured before it
    test_faults.assert_latency('probe', -1.0, nonnegative=False)  # break before first message
