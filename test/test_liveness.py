"""The lost-node policy (core/safety/liveness.py) on synthetic event sequences, no DDS."""

from __future__ import annotations

import pytest

from coil_deploy.core.safety.liveness import LivenessPolicy, heartbeat_lost, output_overdue

GRACE, SILENCE = 0.02, 0.06
T = '/coil/growth'


def policy() -> LivenessPolicy:
    p = LivenessPolicy(GRACE, SILENCE)
    p.alive_changed(T, True, 0.0)           # the writer's lease is asserted
    p.arrived(T, 0.0)
    return p


def test_a_lease_missed_and_regained_within_1ms_is_not_a_loss():
    p = policy()
    p.alive_changed(T, False, 1.000)
    assert p.alive_changed(T, True, 1.0009) is True       # a flap, counted
    assert p.watch(T).flaps == 1
    for now in (1.001, 1.05, 1.2, 5.0):                     # even long silent afterwards
        assert not p.lost(T, now, due=True)
    assert p.candidates(5.0) == [] and p.gone(5.0) == []


def test_a_writer_silent_beyond_node_silence_is_lost_when_due():
    p = policy()
    p.arrived(T, 1.0)
    p.alive_changed(T, False, 1.01)
    assert not p.lost(T, 1.05, due=True)                    # silent only 50 ms
    assert p.lost(T, 1.0601, due=True)                      # silent 60.1 ms, lost 50 ms
    assert p.candidates(1.0601) == [T]


def test_a_loss_shorter_than_the_grace_is_not_counted():
    p = policy()
    p.arrived(T, 0.9)
    p.alive_changed(T, False, 1.0)
    assert p.silent_for(T, 1.019) > SILENCE
    assert not p.lost(T, 1.019, due=True)                   # lost 19 ms < 20 ms grace
    assert p.lost(T, 1.0201, due=True)


def test_not_due_means_lost_only_once_the_loss_outlasts_node_silence():
    p = policy()
    p.arrived(T, 1.0)
    p.alive_changed(T, False, 1.0)
    assert not p.lost(T, 1.05, due=False)
    assert not p.lost(T, 1.0599, due=False)                 # within node_silence: not yet
    assert p.lost(T, 1.061, due=False)
    assert p.gone(1.061) == [T]


def test_a_writer_that_still_delivers_is_not_lost():
    p = policy()
    p.alive_changed(T, False, 1.0)
    for now in (1.02, 1.04, 1.06, 1.08, 1.10):              # messages keep coming
        p.arrived(T, now)
        assert not p.lost(T, now + 0.001, due=True)


def test_a_writer_never_seen_alive_cannot_be_lost():
    p = LivenessPolicy(GRACE, SILENCE)
    p.alive_changed(T, False, 1.0)                          # no assertion before
    assert p.watch(T).lost_since is None
    assert not p.lost(T, 10.0, due=True)


@pytest.mark.parametrize('last, now, lost', [(None, 10.0, False), (1.0, 1.5, False),
                                             (1.0, 2.0, False), (1.0, 2.0001, True)])
def test_heartbeat_without_leases(last, now, lost):
    assert heartbeat_lost(last, now, 1.0) is lost


@pytest.mark.parametrize('delivered, waited, overdue', [
    (True, 0.9, False), (True, 1.1, True),       # a stream that has spoken: the heartbeat
    (False, 1.1, False), (False, 9.9, False),    # a first message: the longer timeout
    (False, 10.1, True),                         # a graph that never gets going breaks
])
def test_an_output_is_overdue_after_its_timeout(delivered, waited, overdue):
    assert output_overdue(delivered, waited, heartbeat_timeout=1.0,
                          first_output_timeout=10.0) is overdue
