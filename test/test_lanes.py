"""test/lanes.py: under `make test` (-n 2 --dist loadgroup) every graph test runs in one
worker at normal priority and every other test in the other worker under SCHED_IDLE;
without -n nothing changes. Run on a synthetic suite through the real hooks; and every module
that starts the graph carries the marker."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import lanes

HERE = Path(__file__).parent

_RECORD = '''
import json, os, time
def record(name, seconds=0.0):  # lane, pid, niceness, scheduling policy, start, end
    start = time.time()
    time.sleep(seconds)
    with open({out!r}, 'a') as f:
        f.write(json.dumps([name, os.getpid(), os.getpriority(os.PRIO_PROCESS, 0),
                            os.sched_getscheduler(0), start, time.time()]) + '\\n')
'''
_GRAPH = '''
import pytest
from record import record
pytestmark = pytest.mark.graph
@pytest.mark.parametrize('i', range(4))
def test_graph(i):
    record('graph')
'''
_OTHER = '''
import pytest
from record import record
@pytest.mark.parametrize('i', range(4))
def test_other(i):
    record('other', 0.3)          # the other lane ends well after the graph's first tests
'''
_ALONE = '''
import pytest
from record import record
pytestmark = pytest.mark.graph(alone=True)
def test_timed():
    record('alone')
@pytest.mark.graph
def test_untimed_in_a_timed_module():
    record('graph')
'''


def _run_synthetic_suite(tmp_path: Path, *args: str) -> list[tuple[str, int, int]]:
    suite = tmp_path / 'suite'
    suite.mkdir()
    out = tmp_path / 'ran.jsonl'
    (suite / 'conftest.py').write_text('from lanes import *  # noqa\n')
    (suite / 'record.py').write_text(_RECORD.format(out=str(out)))
    (suite / 'test_a_graph.py').write_text(_GRAPH)
    (suite / 'test_b_other.py').write_text(_OTHER)
    (suite / 'test_c_graph.py').write_text(_GRAPH)
    (suite / 'test_0_alone.py').write_text(_ALONE)         # collected first
    env = {k: v for k, v in os.environ.items() if not k.startswith('PYTEST_XDIST')}
    env['PYTHONPATH'] = os.pathsep.join([str(HERE), str(suite)])
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                           *args, str(suite)], cwd=suite, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r'\b14 passed\b', proc.stdout), proc.stdout
    return [tuple(json.loads(line)) for line in out.read_text().splitlines()]


def test_graph_tests_share_one_worker_at_normal_priority_the_rest_another_idle(tmp_path):
    ran = _run_synthetic_suite(tmp_path, '-n', '2', '--dist', 'loadgroup')
    graph = {tuple(r[1:4]) for r in ran if r[0] in ('graph', 'alone')}
    other = {tuple(r[1:4]) for r in ran if r[0] == 'other'}
    assert len([r for r in ran if r[0] == 'graph']) == 9
    assert len(graph) == 1 and len(other) == 1, (graph, other)
    (graph_pid, graph_nice, graph_policy), = graph
    (other_pid, other_nice, other_policy), = other
    assert graph_pid != other_pid
    assert (graph_nice, graph_policy) == (0, os.SCHED_OTHER)
    assert (other_nice, other_policy) == (lanes.OTHER_LANE_NICE, os.SCHED_IDLE)
    # the timed test, collected first, ran last in its lane and after the other lane's end
    graph_lane = [r for r in ran if r[1] == graph_pid]          # in the order they ran
    assert [r[0] for r in graph_lane] == ['graph'] * 9 + ['alone']
    alone_start = graph_lane[-1][4]
    assert alone_start >= max(r[5] for r in ran if r[0] == 'other')


def test_without_workers_nothing_changes(tmp_path):
    before = (os.getpriority(os.PRIO_PROCESS, 0), os.sched_getscheduler(0))
    ran = _run_synthetic_suite(tmp_path)
    assert {tuple(r[2:4]) for r in ran} == {before}
    assert len({r[1] for r in ran}) == 1
    assert ran[0][0] == 'alone'                     # collection order: nothing moved


# what starts the graph, a node process or a DDS participant in a test module
_STARTS_DDS = re.compile(r"\bbringup\(|BRINGUP|bringup\.py|executable_command|rclpy\.init|"
                         r"create_node|Probe\(|trust_helpers|--composed|'container'")


def test_every_module_that_starts_the_graph_is_in_the_graph_lane():
    modules = sorted(HERE.glob('test_*.py'))
    starting = [m for m in modules if _STARTS_DDS.search(m.read_text())]
    assert len(starting) >= 10, [m.name for m in starting]    # the pattern still finds them
    unmarked = [m.name for m in starting if m.name not in lanes.OTHER_LANE_WITH_DDS
                and not re.search(r'^pytestmark = .*pytest\.mark\.graph\b', m.read_text(), re.M)]
    assert not unmarked, f'start DDS but are not marked graph (test/lanes.py): {unmarked}'
    for name in lanes.OTHER_LANE_WITH_DDS:          # the exceptions are real modules
        assert (HERE / name).exists() and name in [m.name for m in starting]
