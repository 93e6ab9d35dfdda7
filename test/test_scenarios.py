"""Every scenario of spec/scenarios.md reaches its expected outcome, within the stated
tolerances, through core.simulation.run (the in-process closed loop)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coil_deploy.core.model.kinematics import smallest_singular_value
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import load_scenario
from coil_deploy.core.loop.simulation import run
from coil_deploy.analysis.metrics import settling_time

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
F_STAR, F_MAX = -0.1, -0.2
BETA_STAR = 0.0057794826


def _override(tmp_path_factory, name: str, text: str) -> Path:
    path = tmp_path_factory.mktemp('override') / f'{name}.yaml'
    path.write_text(text)
    return path


def _run(*files):
    scenario = load_scenario(list(files))
    out = run(scenario)
    tr = out.trace
    arrays = {k: np.asarray(getattr(tr, k), dtype=float)
              for k in ('t', 'f_e', 'w', 'delta_w', 'wdot', 'tip', 'target', 'bends')}
    return out, arrays, scenario


def _at(a, t):
    """Index of the trace sample at time t (one sample per control tick)."""
    i = int(np.argmin(np.abs(a['t'] - t)))
    assert abs(a['t'][i] - t) < 1e-9, (t, a['t'][i])
    return i


# --- R3-A ---------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def r3a():
    return _run(CONFIG / 'r3a_force_regulation.yaml')


@pytest.fixture(scope='module')
def r3a_10s(tmp_path_factory):
    ten = _override(tmp_path_factory, 't10',
                    '/**:\n  ros__parameters:\n    scenario:\n      duration: 10.0\n')
    return _run(CONFIG / 'r3a_force_regulation.yaml', ten)


def test_r3a_completes(r3a):
    out, a, _ = r3a
    assert out.completed and out.break_time is None and out.break_reason == ''
    assert a['t'][-1] == pytest.approx(5.0)


def test_r3a_final_force(r3a, r3a_10s):
    _, a, _ = r3a
    assert abs(a['f_e'][_at(a, 5.0)] - F_STAR) <= 0.02 * abs(F_STAR)       # -0.10017 N
    out, b, _ = r3a_10s
    assert out.completed and b['t'][-1] == pytest.approx(10.0)
    assert abs(b['f_e'][_at(b, 10.0)] - F_STAR) <= 0.002 * abs(F_STAR)     # -0.100001 N
    # the 10 s run is the 5 s run continued
    np.testing.assert_array_equal(b['f_e'][:len(a['f_e'])], a['f_e'])


def test_r3a_peak_and_overshoot(r3a):
    _, a, _ = r3a
    i = int(np.argmin(a['f_e']))
    peak = abs(a['f_e'][i])
    assert 0.116 <= peak <= 0.128                                           # 0.1219 N
    assert abs(a['t'][i] - 0.875) <= 0.05
    overshoot = 100.0 * (peak - abs(F_STAR)) / abs(F_STAR)
    assert abs(overshoot - 21.9) <= 3.0


def test_r3a_settling_and_first_contact(r3a):
    _, a, _ = r3a
    ts = settling_time(a['t'], a['f_e'], F_STAR, 0.02)
    assert ts is not None and abs(ts - 3.09) <= 0.3
    # independent of analysis/metrics.py: the last exit from the 2 % band lies between the
    # last sample outside it and the next one, where the interpolated error is the band edge
    error = np.abs(a['f_e'] - F_STAR)
    last = np.nonzero(error > 0.02 * abs(F_STAR))[0][-1]
    assert a['t'][last] < ts <= a['t'][last + 1]
    assert np.interp(ts, a['t'], error) == pytest.approx(0.02 * abs(F_STAR), rel=1e-9)
    first = a['t'][np.nonzero(a['f_e'] < 0.0)[0][0]]
    assert abs(first - 0.265) <= 0.02


def test_r3a_tip_error_and_singular_value(r3a):
    _, a, scenario = r3a
    model = model_from_values(scenario.values)
    err = np.hypot(*(a['tip'][-1] - a['target'][-1]))
    assert err <= 0.5e-3                                                    # 0.11 mm
    b1, b2 = a['bends'][-1]
    q1 = model.q0 + b1
    sigma = smallest_singular_value(model, q1, q1 + b2)
    assert 0.041 <= sigma <= 0.045                                          # 0.0431


def test_r3a_never_beyond_f_max(r3a, r3a_10s):
    for _, a, _ in (r3a, r3a_10s):
        assert np.abs(a['f_e']).max() <= abs(F_MAX)


# --- R3-B -----------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def r3b():
    return _run(CONFIG / 'r3b_thesis_ch3_literal.yaml')


@pytest.fixture(scope='module')
def r3b_nearest():
    return _run(CONFIG / 'r3b_thesis_ch3_literal.yaml', CONFIG / 'r3b_continue_nearest.yaml')


def test_r3b_breaks_at_once_naming_the_distance(r3b):
    out, a, _ = r3b
    assert not out.completed
    assert out.break_time == 0.0
    assert out.break_reason.startswith('target_unreachable')
    assert '2.10 mm' in out.break_reason
    assert np.abs(a['wdot']).max() == 0.0


def test_r3b_continue_nearest(r3b_nearest):
    out, a, _ = r3b_nearest
    assert out.completed
    f5 = a['f_e'][_at(a, 5.0)]
    assert -0.0944 <= f5 <= -0.0925                                         # -0.0935 N
    i = int(np.argmin(a['f_e']))
    assert abs(a['f_e'][i] - (-0.1180)) <= 0.003
    assert abs(a['t'][i] - 0.969) <= 0.05
    assert settling_time(a['t'], a['f_e'], F_STAR, 0.02) is None            # never settles
    err = np.hypot(*(a['tip'][-1] - a['target'][-1]))
    assert abs(err - 2.10e-3) <= 0.10e-3
    assert abs(a['bends'][-1][1]) < 0.01                                    # straight joint 2


# --- R4-A -----------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def r4a():
    return _run(CONFIG / 'r4a_deployment.yaml')


@pytest.fixture(scope='module')
def r4a_double():
    return _run(CONFIG / 'r4a_deployment_double_beta.yaml')


@pytest.fixture(scope='module')
def r4a_half():
    return _run(CONFIG / 'r4a_deployment_half_beta.yaml')


def _max_abs_dw(a, t0):
    sel = (a['t'] >= t0) & np.isfinite(a['delta_w'])
    assert sel.any()
    return np.abs(a['delta_w'][sel]).max()


def test_r4a_completes(r4a):
    out, a, _ = r4a
    assert out.completed and out.break_reason == ''
    assert a['t'][-1] == pytest.approx(25.0)


def test_r4a_delta_w(r4a):
    _, a, _ = r4a
    assert _max_abs_dw(a, 5.0) <= 1e-3                                      # 0.352 mm
    assert _max_abs_dw(a, 6.0) <= 0.5e-3                                    # 0.311 mm
    assert abs(a['delta_w'][_at(a, 25.0)]) <= 0.1e-3


def test_r4a_force_held_during_growth(r4a):
    _, a, _ = r4a
    t, f = a['t'], a['f_e']
    grow = (t >= 5.0) & (t <= 25.0)
    assert np.abs(f[grow] - F_STAR).max() <= 0.05 * abs(F_STAR)            # 2.83 %
    mean = f[(t >= 10.0) & (t <= 19.0)].mean()
    assert abs(mean - (-0.10126)) <= 0.02 * 0.10126
    assert abs(f[_at(a, 25.0)] - (-0.09999)) <= 0.01 * abs(F_STAR)
    assert np.abs(f).max() <= abs(F_MAX)


def test_r4a_base_motion(r4a):
    _, a, _ = r4a
    assert abs(a['w'][_at(a, 25.0)] - (-0.06056)) <= 1e-3
    assert np.abs(a['wdot']).max() <= BETA_STAR
    assert np.all(a['wdot'][a['t'] < 5.0 - 1e-9] == 0.0)                   # base from 5 s


def test_r4a_double_beta(r4a_double):
    out, a, _ = r4a_double
    assert out.completed
    assert _max_abs_dw(a, 6.0) <= 0.25e-3                                   # 0.113 mm
    assert abs(a['f_e'][_at(a, 25.0)] - (-0.09999)) <= 0.01 * abs(F_STAR)
    assert abs(a['w'][_at(a, 25.0)] - (-0.06056)) <= 1e-3
    assert np.abs(a['wdot']).max() <= 2 * BETA_STAR
    assert np.abs(a['f_e']).max() <= abs(F_MAX)


def test_r4a_half_beta_breaks(r4a_half):
    out, a, _ = r4a_half
    assert not out.completed
    assert abs(out.break_time - 9.968) <= 0.3
    assert out.break_reason.startswith('target_outside_c_join')
    f_break = a['f_e'][_at(a, out.break_time)]
    assert abs(f_break - (-0.1011)) <= 0.03 * 0.1011
    # after the break the base stops and the run ends post_break_duration later
    after = a['t'] > out.break_time + 1e-9
    assert np.all(a['wdot'][after] == 0.0)
    assert a['t'][-1] == pytest.approx(out.break_time + 0.25)


# --- R4-B -----------------------------------------------------------------------------------

R4B = [
    # beta_scale,  break time (s)
    (1.0,          14.591),
    (0.5,          7.484),
    (2.0,          14.504),
]


@pytest.mark.parametrize('scale, expected', R4B)
def test_r4b_breaks(tmp_path_factory, scale, expected):
    files = [CONFIG / 'r4b_thesis_growth_rate.yaml']
    if scale != 1.0:
        files.append(_override(tmp_path_factory, f'beta_{scale}',
                               'base_controller:\n  ros__parameters:\n    base:\n'
                               f'      beta_scale: {scale}\n'))
    out, a, scenario = _run(*files)
    assert not out.completed
    assert abs(out.break_time - expected) <= 0.3
    assert out.break_reason.startswith('target_outside_c_join')
    assert np.abs(a['wdot']).max() <= scale * 0.011559 * (1 + 1e-4)
    assert np.abs(a['f_e']).max() <= abs(F_MAX)
