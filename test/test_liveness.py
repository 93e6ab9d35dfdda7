"""The lost-node policy (core/safety/liveness.py) on synthetic event sequences, no DDS."""

from __future__ import annotations

import pytest

from coil_deploy.core.safety.liveness import (LivenessPolicy, LockstepWatchdog, heartbeat_lost,
                                              output_overdue)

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


# -- the lockstep hung-node watchdog (LockstepWatchdog), without DDS ------------------------
def _dog():
    return LockstepWatchdog(heartbeat_timeout=1.0, first_output_timeout=10.0)


def test_the_wait_counts_from_the_arrival_of_the_ticks_sensors():
    dog = _dog()
    missing = [('wdot@0', True)]
    assert dog.check(2, True, missing, now=100.0, verdict_at=0.0) is None   # arrived now
    assert dog.check(2, True, missing, now=100.9, verdict_at=0.0) is None
    assert dog.check(2, True, missing, now=101.2, verdict_at=0.0) == (['wdot@0'],
                                                                      pytest.approx(1.2))


def test_a_new_tick_restarts_the_wait():
    dog = _dog()
    dog.check(2, True, [('wdot@0', True)], now=100.0, verdict_at=0.0)
    assert dog.check(4, True, [('wdot@2', True)], now=100.9, verdict_at=0.0) is None
    assert dog.check(4, True, [('wdot@2', True)], now=101.5, verdict_at=0.0) is None
    assert dog.check(4, True, [('wdot@2', True)], now=102.0, verdict_at=0.0)[0] == ['wdot@2']


def test_a_plant_stuck_on_the_tick_before_counts_from_the_verdict_and_names_nodes_only():
    """The sensors of tick k never come (the plant waits for a command of k - P): the wait
    is since that tick's verdict, and the plant's own streams are not the lost ones."""
    dog = _dog()
    missing = [('fbg@2', True), ('fluoro@2', True), ('wdot@0', True)]
    assert dog.check(2, False, missing, now=50.5, verdict_at=50.0) is None
    assert dog.check(2, False, missing, now=51.1, verdict_at=50.0) == (['wdot@0'],
                                                                       pytest.approx(1.1))


def test_a_graph_stuck_at_tick_0_breaks_after_the_first_output_timeout():
    """Outputs never delivered (the tick-0 hang of CI 2026-12-19): not after the heartbeat
    timeout, after supervisor.first_output_timeout; a stream that has spoken before and is
    missing as well is named at the heartbeat timeout already."""
    dog = _dog()
    never = [('wdot@0', False), ('torque@0', False)]
    assert dog.check(2, False, never, now=5.0, verdict_at=0.0) is None
    assert dog.check(2, False, never, now=10.5, verdict_at=0.0)[0] == ['wdot@0', 'torque@0']
    mixed = [('wdot@0', False), ('growth@0', True)]
    assert dog.check(2, False, mixed, now=1.5, verdict_at=0.0)[0] == ['growth@0']
