"""core/safety/lost_nodes.py: which watched node the supervisor takes as lost, on
synthetic observations (no DDS)."""

from coil_deploy.core.safety.liveness import LivenessPolicy
from coil_deploy.core.safety.lost_nodes import BOND_CLOSED, LostNodeJudge, NodeLoss

GRACE, SILENCE, HB, P, ARM = 0.005, 0.06, 1.0, 2, 20
WATCHED = {'/coil/growth': ('growth',), '/catheter/tendon_torque_cmd': ('torque',
                                                                        'force_estimate')}
TORQUE = '/catheter/tendon_torque_cmd'


def judge(realtime=False):
    return LostNodeJudge(LivenessPolicy(GRACE, SILENCE), WATCHED, HB, ARM, P, realtime)


def ask(j, now, k=100, end=1000, due=(), **kw):
    args = dict(bonds_lost=set(), bonds_connected=set(), silent=set(), last_arrival={})
    args.update(kw)
    asked = []

    def due_fn():
        asked.append(True)
        return list(due)
    return j.judge(now, k, end, due=due_fn, **args), bool(asked)


def test_a_closed_bond_is_a_loss_at_once_naming_the_output_of_the_tick_before():
    loss, _ = ask(judge(), 10.0, k=100, bonds_lost={TORQUE}, last_arrival={TORQUE: 9.97})
    assert loss == NodeLoss(('torque@98',), loss.since, BOND_CLOSED)
    assert abs(loss.since - 0.03) < 1e-9


def test_a_closed_bond_of_a_node_already_declared_lost_is_not_found_again():
    loss, _ = ask(judge(), 10.0, bonds_lost={TORQUE}, silent={'torque'})
    assert loss is None


def test_a_closed_bond_before_the_first_tick_waits_and_after_the_end_is_ignored():
    assert ask(judge(), 10.0, k=0, bonds_lost={TORQUE})[0] is None
    assert ask(judge(), 10.0, k=1002, end=1000, bonds_lost={TORQUE})[0] is None


def test_realtime_a_bond_loss_names_the_outputs_and_silence_beyond_the_heartbeat_breaks():
    j = judge(realtime=True)
    loss, _ = ask(j, 10.0, bonds_lost={TORQUE}, last_arrival={TORQUE: 9.9})
    assert loss.outputs == ('torque',) and loss.how == BOND_CLOSED and not loss.silence
    assert ask(j, 10.0, last_arrival={TORQUE: 9.5, '/coil/growth': 9.99})[0] is None
    loss, _ = ask(j, 10.0, last_arrival={TORQUE: 8.8, '/coil/growth': 9.99})
    assert loss.outputs == ('torque',) and loss.silence and abs(loss.since - 1.2) < 1e-9


def test_a_lease_lost_while_the_bond_holds_is_a_stall():
    j = judge()
    j.liveliness(TORQUE, True, 0.0)
    j.liveliness(TORQUE, False, 1.0)
    loss, _ = ask(j, 5.0, bonds_connected={TORQUE}, last_arrival={TORQUE: 0.9},
                  due=['torque@98'])
    assert loss is None


def test_without_a_bond_a_lost_lease_and_a_due_output_is_a_loss():
    j = judge()
    j.liveliness(TORQUE, True, 0.0)
    j.liveliness(TORQUE, False, 1.0)
    # within the grace / not yet silent: not asked what is due, no loss
    assert ask(j, 1.002, last_arrival={TORQUE: 0.99}, due=['torque@98']) == (None, False)
    assert ask(j, 1.03, last_arrival={TORQUE: 0.99}, due=['torque@98']) == (None, False)
    # silent beyond node_silence, the loss younger than it: only a due output decides
    loss, asked = ask(j, 1.055, last_arrival={TORQUE: 0.99}, due=['growth@98'])
    assert asked and loss is None
    loss, _ = ask(j, 1.055, last_arrival={TORQUE: 0.99}, due=['force_estimate@98'])
    assert loss.outputs == ('force_estimate@98',) and loss.how is None
    assert abs(loss.since - 0.065) < 1e-9


def test_a_loss_lasting_beyond_node_silence_is_a_loss_whether_due_or_not():
    j = judge()
    j.liveliness(TORQUE, True, 0.0)
    j.liveliness(TORQUE, False, 1.0)
    loss, _ = ask(j, 1.2, k=100, last_arrival={TORQUE: 0.99})
    assert loss.outputs == ('torque@98',)


def test_a_lease_missed_and_regained_within_a_millisecond_is_not_a_loss():
    j = judge()
    j.liveliness(TORQUE, True, 0.0)
    j.liveliness(TORQUE, False, 1.0)
    assert j.liveliness(TORQUE, True, 1.001)         # the first flap: one warning
    assert ask(j, 3.0, last_arrival={TORQUE: 0.99}, due=['torque@98'])[0] is None


def test_the_lease_line_is_armed_once_the_run_is_under_way():
    j = judge()
    j.liveliness(TORQUE, True, 0.0)
    j.liveliness(TORQUE, False, 1.0)
    assert ask(j, 2.0, k=ARM - 2, last_arrival={TORQUE: 0.5})[0] is None
    assert ask(j, 2.0, k=ARM, last_arrival={TORQUE: 0.5})[0] is not None
