"""The storage rule (core.safety.storage) under noise, model mismatch and injected energy.

Every run is the in-process lockstep loop (core.loop.simulation.run). A run that must
complete is paired with the same run without the allowance that makes it complete, which
breaks (so the allowance, not a blind rule, is what passes it). Onset of an injected
instability: the control tick at which the energy-injecting torque is switched on, while
the catheter moves (from then on the fault does positive work every tick).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from coil_deploy.core.control import joint as joint_module
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.loop.simulation import run
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import load_scenario
from coil_deploy.core.safety.storage import fit_weights, storage_options
from coil_deploy.core.safety.supervisor import supervisor_from_values

ROOT = Path(__file__).resolve().parents[1]
R3A = ROOT / 'config' / 'r3a_force_regulation.yaml'
R4A = ROOT / 'config' / 'r4a_deployment.yaml'
PLANT = 'plant_simulator:\n  ros__parameters:\n'
SUP = 'safety_supervisor:\n  ros__parameters:\n    supervisor: {%s}\n'
NOISE_1MRAD = PLANT + '    sensors: {fbg_noise: 0.001, seed: 7}\n'


def scenario(tmp_path, base, *extra):
    files = [base]
    for i, text in enumerate(extra):
        f = tmp_path / f'extra{i}.yaml'
        f.write_text(text)
        files.append(f)
    return load_scenario(files)


def code(reason):
    return reason.split(':', 1)[0]


def stiffness(k_e, k_c):
    return PLANT + f'    model: {{wall_stiffness: {9.0 * k_e}, coil_stiffness: {6.0 * k_c}}}\n'


def test_fit_weights_are_exact_for_a_quadratic():
    times = [0.002 * i + 0.0003 * (i % 2) for i in range(9)]        # irregular, as realtime
    c, d, tm = fit_weights(times)
    ys = [1.0 + 2.0 * (t - tm) - 30.0 * (t - tm) ** 2 for t in times]
    assert sum(ci * y for ci, y in zip(c, ys)) == pytest.approx(1.0, abs=1e-12)
    assert sum(di * y for di, y in zip(d, ys)) == pytest.approx(2.0, abs=1e-9)


def test_r4a_with_1_mrad_fbg_noise_completes(tmp_path):
    out = run(scenario(tmp_path, R4A, NOISE_1MRAD))
    assert out.completed, out.break_reason


def test_without_the_noise_allowance_the_noise_breaks(tmp_path, monkeypatch):
    # load_scenario refuses plant noise beyond the rule's allowance (the last test below);
    # bypassed here to show what that check protects against
    from coil_deploy.core.params import table
    monkeypatch.setattr(table, 'check_consistency', lambda scenario: None)
    out = run(scenario(tmp_path, R4A, NOISE_1MRAD,
                       SUP % 'storage_fbg_noise: 0.0, storage_window: 0.0'))
    assert code(out.break_reason) == 'storage_rise', out.break_reason


@pytest.mark.parametrize('k_e, k_c', [(0.8, 1.2), (1.2, 1.2)])
def test_mismatched_plants_complete(tmp_path, k_e, k_c):
    out = run(scenario(tmp_path, R4A, stiffness(k_e, k_c)))
    assert out.completed, out.break_reason


def test_without_the_mismatch_allowance_a_stiffer_patient_breaks(tmp_path):
    """Issue 12 (d): k_e, k_c x1.2 broke the old rule at 1.47 s."""
    out = run(scenario(tmp_path, R4A, stiffness(1.2, 1.2), SUP % (
        'storage_model_mismatch: 0.0, storage_fbg_noise: 0.0, storage_window: 0.0')))
    assert code(out.break_reason) == 'storage_rise', out.break_reason


def negative_damping(monkeypatch, factor: float, t_on: float, period: float):
    """From t_on the joint controller adds +factor D qdot (qdot: finite difference of the
    measured angles over one control period): negative damping, energy pumped in."""
    original = joint_module.JointController.update
    work = {'J': 0.0}

    def update(self, q1, q2, w, t_c, broken):
        cmd = original(self, q1, q2, w, t_c, broken)
        k = getattr(self, '_tick', 0)
        self._tick, prev, self._prev_q = k + 1, getattr(self, '_prev_q', None), (q1, q2)
        if k * period < t_on - 1e-9 or prev is None or broken:
            return cmd
        qd = ((q1 - prev[0]) / period, (q2 - prev[1]) / period)
        c = factor * self.model.d
        extra = (c * (2.0 * qd[0] - qd[1]), c * (qd[1] - qd[0]))           # c/d D qdot
        work['J'] += period * (extra[0] * qd[0] + extra[1] * qd[1])
        return cmd._replace(tau=(cmd.tau[0] + extra[0], cmd.tau[1] + extra[1]))

    monkeypatch.setattr(joint_module.JointController, 'update', update)
    return work


@pytest.mark.parametrize('base, extra, t_on', [
    (R3A, '', 1.0),                 # in contact, moving (measured delay 0.076 s)
    (R4A, '', 0.5),                 # approaching the wall (0.076 s)
    (R4A, NOISE_1MRAD, 1.0),        # with 1 mrad noise (0.052 s)
])
def test_injected_energy_breaks_as_storage_rise_within_100_ms(tmp_path, monkeypatch, base,
                                                               extra, t_on):
    sc = scenario(tmp_path, base, *([extra] if extra else []))
    work = negative_damping(monkeypatch, 3.0, t_on, 1.0 / sc['control.rate'])
    out = run(sc)
    assert code(out.break_reason) == 'storage_rise', out.break_reason
    assert t_on <= out.break_time <= t_on + 0.1, out.break_time
    assert work['J'] > 0.0              # the fault did positive work before the break


def test_the_rule_is_on_in_realtime_with_the_transport_delay(tmp_path):
    v = scenario(tmp_path, R4A).values
    model = model_from_values(v)
    region = FeasibleRegion(model, v['base.centre_line_cuts'])
    sup = supervisor_from_values(v, model, region, realtime=True)
    assert sup.storage is not None
    lockstep = dict(storage_options(v))['delay']
    assert sup.storage.delay == pytest.approx(lockstep + v['supervisor.storage_delay'])
    assert lockstep == pytest.approx(1.0 / v['control.rate'] + v['sensors.fbg_latency'])


def test_plant_noise_beyond_the_rules_allowance_is_refused(tmp_path):
    """The supervisor's declared noise bound must cover the plant's FBG noise."""
    from coil_deploy.core.errors import ScenarioError
    extra = tmp_path / 'noisy.yaml'
    extra.write_text('plant_simulator:\n  ros__parameters:\n    sensors:\n'
                     '      fbg_noise: 0.002\n')
    with pytest.raises(ScenarioError, match='supervisor.storage_fbg_noise'):
        load_scenario([R4A, extra])
