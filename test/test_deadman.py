"""core/safety/deadman.py: the plant's dead-man switch rules on synthetic observations
(no DDS): which line finds the supervisor gone, when, and with which reason."""

import pytest

from coil_deploy.core.safety.deadman import DeadmanSwitch
from coil_deploy.core.safety.liveness import LivenessPolicy

GRACE, SILENCE, HB, LEASE = 0.005, 0.06, 1.0, 0.03


def switch(realtime=False, arm_tick=50):
    return DeadmanSwitch(LivenessPolicy(GRACE, SILENCE), HB, arm_tick, LEASE, realtime)


def gone(d, now, **kw):
    args = dict(bond_lost=False, bond_connected=False, last_verdict=None,
                latest_verdict_tick=100, verdict_missing=True)
    args.update(kw)
    return d.gone(now, **args)


def test_a_closed_bond_is_gone_at_once_whatever_the_leases():
    d = switch()
    assert gone(d, 10.0, bond_lost=True, last_verdict=9.9) == \
        'its process is gone (bond closed), 100 ms after its last message'
    assert gone(d, 10.0, bond_lost=True, latest_verdict_tick=0) is not None  # not armed: still


def test_a_lease_lost_while_the_bond_holds_is_a_stall():
    d = switch()
    d.liveliness(True, 0.0)
    d.liveliness(False, 1.0)
    assert gone(d, 5.0, bond_connected=True, last_verdict=0.9) is None


def test_without_a_bond_a_lost_lease_is_a_loss_once_silent_and_due():
    d = switch()
    d.liveliness(True, 0.0)
    d.liveliness(False, 1.0)
    assert gone(d, 1.002, last_verdict=0.99) is None          # within the grace
    assert gone(d, 1.03, last_verdict=0.99) is None           # not silent beyond silence
    assert gone(d, 1.2, last_verdict=0.99, verdict_missing=False) is not None  # lasted > silence
    d2 = switch()
    d2.liveliness(True, 0.0)
    d2.liveliness(False, 1.0)
    assert gone(d2, 1.055, last_verdict=0.99, verdict_missing=False) is None   # not due yet
    assert gone(d2, 1.055, last_verdict=0.99) == \
        'its writer lost liveliness (lease 30 ms), 65 ms after its last message'


def test_a_lease_missed_and_regained_within_a_millisecond_is_not_a_loss():
    d = switch()
    d.liveliness(True, 0.0)
    d.liveliness(False, 1.0)
    assert d.liveliness(True, 1.001)            # the first flap: worth one warning
    assert gone(d, 5.0, last_verdict=0.5) is None
    d.liveliness(False, 6.0)
    assert not d.liveliness(True, 6.001)        # later flaps are counted, not warned


def test_the_liveliness_line_is_armed_once_the_run_is_under_way():
    d = switch(arm_tick=50)
    d.liveliness(True, 0.0)
    d.liveliness(False, 1.0)
    assert gone(d, 2.0, last_verdict=0.5, latest_verdict_tick=49) is None
    assert gone(d, 2.0, last_verdict=0.5, latest_verdict_tick=50) is not None


def test_realtime_takes_a_lost_lease_as_a_loss_only_after_a_heartbeat_of_silence():
    d = switch(realtime=True)
    d.liveliness(True, 0.0)
    d.liveliness(False, 1.0)
    assert gone(d, 1.5, last_verdict=0.9) is None             # a 100 ms stall is not a death
    assert gone(d, 1.95, last_verdict=0.9) is not None


@pytest.mark.parametrize('realtime, limit', [(False, 2.0), (True, 1.0)])
def test_a_hung_supervisor_is_silent_beyond_its_limit(realtime, limit):
    d = switch(realtime=realtime)
    assert d.silent(100.0, waiting_since=0.0, spoken=False) is None    # never spoke: no
    assert d.silent(10.0, waiting_since=None, spoken=True) is None     # verdict is in
    assert d.silent(10.0 + limit - 0.01, waiting_since=10.0, spoken=True) is None
    assert d.silent(10.0 + limit + 0.01, waiting_since=10.0, spoken=True) == \
        f'none within {1e3 * limit:.0f} ms'


def test_the_reason_names_the_time_and_what_the_plant_did():
    assert switch().reason('none within 2000 ms', 1.2345) == (
        'supervisor_lost: no /safety/status after t = 1.234 s: none within 2000 ms: '
        'injection and base motion stopped by the plant')
