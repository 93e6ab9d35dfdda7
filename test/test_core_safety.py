"""The supervisor's input guard, command limits, storage watch and stale streams (ROS-free).

Every rule is shown to pass a plausible input (samples of a real run) and to fail the
implausible one with its reason code; the in-process simulation shows the FBG dropout
breaking at the expected time and the reset refused while the cause lasts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from coil_deploy.core.model import dynamics as dyn
from coil_deploy.core.control.joint import JointController
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import ScenarioError, load_scenario
from coil_deploy.core.safety.sensor_checks import SensorStream, limits_from_values
from coil_deploy.core.loop.simulation import NodeSet, run
from coil_deploy.core.safety.storage import StorageMonitor, storage_options
from coil_deploy.core.safety.supervisor import SupervisorInputs, command_out_of_range

ROOT = Path(__file__).resolve().parents[1]
R3A = ROOT / 'config' / 'r3a_force_regulation.yaml'
R4A = ROOT / 'config' / 'r4a_deployment.yaml'
FBG, FLUORO = '/fbg/joint_states', '/fluoro/base_displacement'


@pytest.fixture(scope='module')
def values():
    return load_scenario([R4A]).values


def stream(values, topic=FBG):
    return SensorStream(limits_from_values(values, topic))


def code(reason):
    return reason.split(':')[0] if reason else None


# --- one sample after another ------------------------------------------------------------

def test_samples_of_a_real_run_are_plausible(values):
    """Every FBG and fluoroscopy sample of the whole R4-A deployment (closed loop, base
    moving, coil growing) passes every check."""
    samples = []

    class Sink:
        def emit(self, kind, tick, payload):
            if kind in ('/fbg/joint_states', '/fluoro/base_displacement'):
                samples.append(('fbg' if kind == '/fbg/joint_states' else 'fluoro', tick,
                                payload))
    out = run(load_scenario([R4A]), Sink())
    assert out.completed
    h = values['sim.time_step']
    fbg, fluoro = stream(values, FBG), stream(values, FLUORO)
    for kind, tick, vals in samples:
        st = fbg if kind == 'fbg' else fluoro
        assert st.sample(tick * h, vals) is None, (kind, tick, vals)
    assert len(samples) == 2 * (25000 // 2 + 1)


@pytest.mark.parametrize('topic, bad, expected', [
    (FBG, (math.nan, 0.5), 'non_finite_input'),
    (FBG, (0.2, math.inf), 'non_finite_input'),
    (FBG, (4.0, 0.5), 'sensor_out_of_range'),          # |bend| > pi
    (FBG, (0.2,), 'non_finite_input'),                 # a value missing
    (FLUORO, (math.nan,), 'non_finite_input'),
    (FLUORO, (-math.inf,), 'non_finite_input'),
    (FLUORO, (1.0,), 'sensor_out_of_range'),           # |w| > supervisor.max_base_displacement
])
def test_implausible_values(values, topic, bad, expected):
    st = stream(values, topic)
    good = (0.2, 0.5) if topic == FBG else (0.001,)
    assert st.sample(0.0, good) is None
    reason = st.sample(0.002, bad)
    assert code(reason) == expected and topic in reason, reason


def test_stamps_must_move_forward(values):
    st = stream(values)
    assert st.sample(1.000, (0.2, 0.5)) is None
    assert code(st.sample(0.5, (0.2, 0.5))) == 'stale_stamp'         # an old sample
    st = stream(values)
    st.sample(1.000, (0.2, 0.5))
    assert code(st.sample(1.000, (0.21, 0.5))) == 'stale_stamp'      # same stamp, new values
    st = stream(values)
    assert code(st.sample(-1e-9, (0.2, 0.5))) == 'stale_stamp'       # unreadable stamp (-1 ns)


def test_a_resent_sample_is_harmless_a_flood_is_a_burst(values):
    st = stream(values)
    st.sample(1.000, (0.2, 0.5))
    copies = st.limits.max_copies
    for _ in range(copies):
        assert st.sample(1.000, (0.2, 0.5)) is None                  # stall recovery re-send
    assert code(st.sample(1.000, (0.2, 0.5))) == 'sensor_burst'
    # copies of a recent sample interleaved with newer real ones: still re-sends, a burst
    st = stream(values)
    st.sample(1.000, (0.2, 0.5))
    assert st.sample(1.002, (0.2, 0.5001)) is None
    assert st.sample(1.000, (0.2, 0.5)) is None                      # not 'stale_stamp'
    assert st.sample(1.004, (0.2, 0.5002)) is None
    for _ in range(copies - 1):
        assert st.sample(1.000, (0.2, 0.5)) is None
    assert code(st.sample(1.000, (0.2, 0.5))) == 'sensor_burst'


@pytest.mark.parametrize('heartbeat, recovery, allowed', [
    (1.0, 0.25, 4), (3.0, 0.25, 12), (0.5, 0.25, 2), (1.0, 0.3, 3)])
def test_the_plants_resends_are_never_a_burst_one_more_is(values, heartbeat, recovery,
                                                          allowed):
    # the lockstep plant re-sends a stalled tick as often as stall_recovery fits into the
    # heartbeat timeout; a delivery stall may hand them over all at once, plus a duplicate
    from coil_deploy.core.safety.sensor_checks import resends_allowed
    v = dict(values, **{'supervisor.heartbeat_timeout': heartbeat,
                        'lockstep.stall_recovery': recovery})
    assert resends_allowed(v) == allowed
    st = SensorStream(limits_from_values(v, FBG))
    st.sample(1.000, (0.2, 0.5))
    for _ in range(allowed + 1):
        assert st.sample(1.000, (0.2, 0.5)) is None
    reason = st.sample(1.000, (0.2, 0.5))
    assert code(reason) == 'sensor_burst' and f'more than {allowed + 1}' in reason


def test_samples_faster_than_the_rate_are_a_burst(values):
    st = stream(values)                     # 500 Hz: samples at least 1 ms apart
    st.sample(1.000, (0.2, 0.5))
    assert st.sample(1.002, (0.2, 0.5)) is None
    assert code(st.sample(1.0021, (0.2, 0.5))) == 'sensor_burst'


@pytest.mark.parametrize('topic, first, second', [
    (FBG, (0.2, 0.5), (0.45, 0.5)),          # 0.25 rad > supervisor.max_bend_jump 0.2
    (FLUORO, (0.001,), (0.0075,)),           # 6.5 mm > supervisor.max_base_jump 5 mm
])
def test_jumps(values, topic, first, second):
    st = stream(values, topic)
    st.sample(1.000, first)
    reason = st.sample(1.002, second)
    assert code(reason) == 'sensor_jump', reason
    st = stream(values, topic)
    st.sample(1.000, first)
    half = tuple(a + 0.5 * (b - a) for a, b in zip(first, second))
    assert st.sample(1.002, half) is None


def test_stale_stream(values):
    st = stream(values)
    assert st.stale(100.0) is None                       # never delivered: start-up
    st.sample(1.000, (0.2, 0.5))
    assert st.stale(1.000 + values['supervisor.sensor_timeout']) is None
    reason = st.stale(1.000 + values['supervisor.sensor_timeout'] + 1e-3)
    assert code(reason) == 'sensor_stale' and FBG in reason, reason
    st.sample(1.2, (0.2, 0.5), arrival=50.0)             # realtime: arrival on the wall clock
    assert st.stale(50.05, 'wall time') is None
    assert 'wall time' in st.stale(50.2, 'wall time')


def test_timeout_shorter_than_a_sample_period_is_refused(tmp_path):
    f = tmp_path / 'slow.yaml'
    f.write_text('/**:\n  ros__parameters:\n    sensors: {fluoro_rate: 5.0}\n')
    with pytest.raises(ScenarioError, match="supervisor.sensor_timeout.*sensors.fluoro_rate"):
        load_scenario([R4A, f])


# --- commands -----------------------------------------------------------------------------

@pytest.mark.parametrize('commands, expected', [
    ((0.05, -0.02, 0.004, 0.005), None),
    ((1.5, -0.02, 0.004, 0.005), 'tau1'),
    ((0.05, -1.01, 0.004, 0.005), 'tau2'),
    ((0.05, -0.02, 0.06, 0.005), 'wdot'),
    ((0.05, -0.02, 0.004, -0.001), 'injection'),
    ((0.05, -0.02, 0.004, 0.06), 'injection'),
    ((0.06, 0.0), 'wdot'),                      # before the first torque: (wdot, injection)
])
def test_command_limits(values, commands, expected):
    reason = command_out_of_range(commands, values['supervisor.max_torque'],
                                  values['supervisor.max_base_speed'],
                                  values['supervisor.max_injection_rate'])
    if expected is None:
        assert reason is None
    else:
        assert code(reason) == 'command_out_of_range' and expected in reason, reason


def test_supervisor_breaks_on_an_out_of_range_command():
    nodes = NodeSet(load_scenario([R3A]))
    sup, v = nodes.supervisor, nodes.values
    inp = SupervisorInputs(t=0.1, bends=tuple(np.subtract(v['initial.joint_angles'],
                                                          (nodes.models['plant_simulator'].q0,
                                                           v['initial.joint_angles'][0]))),
                           w=0.0, t_c=v['growth.initial_helix_length'], force_estimate=0.0,
                           commands=(0.05, 0.02, 0.0, 0.0))
    assert sup.check(inp) is None
    assert code(sup.check(inp._replace(commands=(2.0, 0.02, 0.0, 0.0)))) == \
        'command_out_of_range'


# --- storage function (errata 13) ---------------------------------------------------------

def _closed_loop(model, v, extra_damping: float, seconds: float = 3.0, h: float = 1e-3):
    """R3-A's regulation with the joint controller at 1 kHz and an extra torque
    -extra_damping qdot (negative: energy pumped in, a wrong gain or sign)."""
    t_c, m_c = v['growth.initial_helix_length'], v['growth.initial_mass']
    ctrl = JointController(model, v['force.target'])
    q1, q2 = v['initial.joint_angles']
    x = (q1, q2, model.dl0 + 0.5 * t_c, 0.0, 0.0, 0.0)
    out = []
    for k in range(int(seconds / h)):
        cmd = ctrl.update(x[0], x[1], 0.0, t_c, False)
        tau = (cmd.tau[0] - extra_damping * x[3], cmd.tau[1] - extra_damping * x[4])
        if k % 2 == 0:                          # the supervisor's 500 Hz
            out.append((k * h, (x[0], x[1]), cmd.q_star))
        x = dyn.rk4_step(model, x, h, tau[0], tau[1], t_c, m_c, 0.0)
    return out


def test_storage_watch_passes_the_reference_runs_and_catches_injected_energy():
    sc = load_scenario([R3A])
    v = sc.values
    model = model_from_values(v)
    rise_limit = v['supervisor.storage_rise']
    t_c = v['growth.initial_helix_length']

    def watch(samples):
        mon = StorageMonitor(model, rise_limit, v['supervisor.storage_target_tolerance'],
                             **dict(storage_options(v)))
        rise, reason = -math.inf, None
        for t, q, qs in samples:
            reason = reason or mon.update(t, q, qs, t_c, 0.0)
            rise = max(rise, mon.rise)
        return rise, reason

    rise, reason = watch(_closed_loop(model, v, 0.0))
    assert reason is None and rise < 0.2 * rise_limit, rise    # measured -5.7e-6 J (S10)
    rise, reason = watch(_closed_loop(model, v, -3.0 * model.d))     # negative damping
    assert code(reason) == 'storage_rise', (rise, reason)


@pytest.mark.parametrize('config', [R3A, R4A])
def test_reference_scenarios_never_trip_the_storage_watch(config):
    out = run(load_scenario([config]))
    assert out.completed, out.break_reason


# --- FBG dropout (in-process: sim time) -----------------------------------------------------

def _dropout(tmp_path, start, duration, extra=''):
    f = tmp_path / 'dropout.yaml'
    f.write_text('/**:\n  ros__parameters:\n    scenario: {duration: 2.0}\n'
                 f'    faults: {{fbg_dropout_start: {start}, fbg_dropout_duration: {duration}}}\n'
                 + extra)
    return load_scenario([R3A, f])


def test_dropout_breaks_at_the_timeout(tmp_path):
    sc = _dropout(tmp_path, 1.0, 0.2)
    out = run(sc)
    assert not out.completed
    assert code(out.break_reason) == 'sensor_stale' and FBG in out.break_reason
    # last sample at 0.998 s; stale once the gap exceeds 0.1 s: the tick after 1.098 s
    assert out.break_time == pytest.approx(1.1, abs=1e-9), out.break_time


def test_dropout_shorter_than_the_timeout_is_tolerated(tmp_path):
    out = run(_dropout(tmp_path, 1.0, 0.05))
    assert out.completed, out.break_reason


def test_dropout_before_the_second_sample_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match='faults.fbg_dropout_start'):
        _dropout(tmp_path, 0.0, 0.2)


def test_reset_only_when_every_condition_is_clear(values):
    nodes = NodeSet(load_scenario([R3A]))
    sup, v = nodes.supervisor, nodes.values
    m = nodes.models['plant_simulator']
    q1, q2 = v['initial.joint_angles']
    bends = (q1 - m.q0, q2 - q1)
    inp = SupervisorInputs(t=1.0, bends=bends, w=0.0, t_c=v['growth.initial_helix_length'],
                           force_estimate=0.0, commands=(0.0, 0.0, 0.0, 0.0))
    sup.sensor_sample(FBG, 1.0, bends, 1.0)
    sup.sensor_sample(FLUORO, 1.0, (0.0,), 1.0)
    assert not sup.update(inp).broken
    sup.stale(1.2, 1.2)                                          # FBG silent for 0.2 s
    assert sup.state.broken and code(sup.state.reason) == 'sensor_stale'
    ok, text = sup.reset(inp._replace(t=1.2), now=1.2)
    assert not ok and 'sensor_stale' in text and sup.state.broken
    sup.sensor_sample(FBG, 1.202, bends, 1.202)                  # the stream is back
    sup.sensor_sample(FLUORO, 1.202, (0.0,), 1.202)
    ok, text = sup.reset(inp._replace(t=1.202, force_estimate=-0.19), now=1.202)
    assert not ok and 'force_limit' in text                      # another cause remains
    ok, text = sup.reset(inp._replace(t=1.202), now=1.202)
    assert ok and not sup.state.broken, text


def test_a_late_watch_puts_off_one_staleness_verdict_only():
    from coil_deploy.core.safety.sensor_checks import WatchStall
    gate = WatchStall(0.05)
    assert gate.may_judge(0.000) and gate.may_judge(0.005)      # on time: judge
    assert not gate.may_judge(0.111)                           # 106 ms late: its own stall
    assert gate.may_judge(0.116)                               # the next pass judges
    # a process that is late on every pass cannot put the verdict off for good
    assert [gate.may_judge(t) for t in (0.3, 0.5, 0.7, 0.9)] == [False, True, False, True]
    assert gate.deferred == 3
