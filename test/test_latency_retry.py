"""test_faults.once_more_on_a_latency_miss: a kill test whose latency missed its bound runs
once more in `make test` (it must then meet it); any other failure, a second miss, and
every miss under `make faults` (COIL_DEPLOY_FAULT_LOG) fail at once."""

from __future__ import annotations

import pytest

from test_faults import LatencyMiss, assert_latency, once_more_on_a_latency_miss


def _recording(outcomes):
    """A test body that raises outcomes[i] on its i-th call (None: passes)."""
    calls = []

    def body(tmp_path, victim):
        calls.append((tmp_path, victim))
        outcome = outcomes[len(calls) - 1]
        if outcome is not None:
            raise outcome
    return once_more_on_a_latency_miss(body), calls


def test_a_miss_runs_once_more_in_a_fresh_folder_and_warns(tmp_path, monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_FAULT_LOG', raising=False)
    test, calls = _recording([LatencyMiss('kill -9 x', '1004.0 ms'), None])
    with pytest.warns(UserWarning, match='latency miss, run once more'):
        test(tmp_path=tmp_path, victim='x')
    assert calls == [(tmp_path, 'x'), (tmp_path / 'once_more', 'x')]


def test_a_second_miss_fails(tmp_path, monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_FAULT_LOG', raising=False)
    test, calls = _recording([LatencyMiss('first'), LatencyMiss('second')])
    with pytest.warns(UserWarning), pytest.raises(LatencyMiss, match='second'):
        test(tmp_path=tmp_path, victim='x')
    assert len(calls) == 2


def test_any_other_failure_is_not_run_again(tmp_path, monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_FAULT_LOG', raising=False)
    test, calls = _recording([AssertionError('the break named the wrong node'), None])
    with pytest.raises(AssertionError, match='wrong node'):
        test(tmp_path=tmp_path, victim='x')
    assert len(calls) == 1


def test_make_faults_counts_the_miss(tmp_path, monkeypatch):
    monkeypatch.setenv('COIL_DEPLOY_FAULT_LOG', str(tmp_path / 'log.jsonl'))
    test, calls = _recording([LatencyMiss('kill -9 x'), None])
    with pytest.raises(LatencyMiss):
        test(tmp_path=tmp_path, victim='x')
    assert len(calls) == 1


def test_assert_latency_raises_a_latency_miss_over_the_bound(monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_FAULT_LOG', raising=False)
    assert_latency('kill -9 x', 999.0)                     # bound 10 x 100 ms in make test
    with pytest.raises(LatencyMiss, match='1000.0 ms'):
        assert_latency('kill -9 x', 1000.0)
    with pytest.raises(LatencyMiss):
        assert_latency('kill -9 x', -1.0)                   # negative: a clock error
