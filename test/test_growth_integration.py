"""Geometric growth in the closed loop (issue 7, item 5): growth_source, r4c scenarios.

In-process runs of config/r4c_geometric_growth.yaml and its model-mismatch variant through
load_scenario + growth_source.growth_profiles + core.simulation.run, the parameters of the
geometric source and their refusals, and the simulate CLI on r4c. Plain pytest, no ROS.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coil_deploy.core.growth import source as growth_source
from coil_deploy.core.growth.aneurysm_mesh import conical_sac
from coil_deploy.core.control.constraints import beta_star
from coil_deploy.core.params.table import ScenarioError, load_scenario, scenario_for_node
from coil_deploy.core.loop.simulation import NodeSet, run
from coil_deploy.core.growth.source import GrowthRatio, growth_profiles, profile_for_scenario

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
R4C = CONFIG / 'r4c_geometric_growth.yaml'
MISMATCH = CONFIG / 'r4c_mismatch_plant_cylinder.yaml'
T_C0 = 0.05              # m, growth.initial_helix_length of R4-C
TAU_IN = 5e-3            # m/s, operator.injection_rate of R4-C
INJECTED = 0.075         # m, 5 mm/s from 5 s to 20 s


class GrowthSink:
    """Keeps what the growth estimator and the operator publish, by control tick."""

    def __init__(self) -> None:
        self.growth: dict[int, tuple] = {}
        self.injection: dict[int, float] = {}

    def emit(self, key, tick, payload) -> None:
        if key == '/coil/growth':
            self.growth[tick] = tuple(payload)
        elif key == '/coil/injection_rate_cmd':
            self.injection[tick] = float(payload)


def _override(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f'{name}.yaml'
    path.write_text(text)
    return path


def _growth_file(body: str, node: str = '/**') -> str:
    """A parameter file with ``body`` (YAML below growth:, 2-space indents) for ``node``."""
    lines = '\n'.join('      ' + line for line in body.strip('\n').splitlines())
    return f'{node}:\n  ros__parameters:\n    growth:\n{lines}\n'


def _run(*files):
    scenario = load_scenario(list(files))
    estimator, plant = growth_profiles(scenario)
    sink = GrowthSink()
    outcome = run(scenario, sink, growth_profile=estimator, plant_profile=plant)
    ticks = np.array(sorted(sink.growth))
    growth = np.array([sink.growth[k] for k in ticks])
    injection = np.array([sink.injection[k] for k in ticks])
    h = scenario['sim.time_step']
    period = ticks[1] - ticks[0]
    # Coil injected before each tick: the estimator integrates the previous interval's rate.
    injected = np.concatenate([[0.0], np.cumsum(injection[:-1] * period * h)])
    return dict(scenario=scenario, estimator=estimator, plant=plant, outcome=outcome,
                t=ticks * h, growth=growth, injection=injection, injected=injected)


@pytest.fixture(scope='module')
def r4c():
    return _run(R4C)


@pytest.fixture(scope='module')
def mismatch():
    return _run(MISMATCH)


# --- R4-C: the estimator's r_t and t_c follow the profile ------------------------------------

def test_r4c_profile_is_geometric_and_covers_the_schedule(r4c):
    est = r4c['estimator']
    assert isinstance(est, GrowthRatio)
    assert r4c['plant'] is est              # same parameters: one profile per process
    assert est.coil_length == pytest.approx(INJECTED, rel=1e-12)
    assert r4c['injected'][-1] == pytest.approx(INJECTED, rel=1e-9)
    # The literal Eq. A-3 rule: phi = 0 for the first n_prev = 20 segments (10 mm), then > 0.
    sin_phi = est.profile.sin_phi
    assert np.all(sin_phi[:20] == 0.0) and np.all(sin_phi[20:] > 0.0)


def test_r4c_t_c_is_the_integral_of_sin_phi_tau_in(r4c):
    est, t, growth, s = r4c['estimator'], r4c['t'], r4c['growth'], r4c['injected']
    delta_l = est.profile.trajectory.delta_l
    # integral of sin(phi(s)) ds: sin(phi) is constant on each segment [k dl, (k+1) dl).
    edges = delta_l * np.arange(len(est.profile.sin_phi) + 1)
    integral = np.interp(s, edges, np.concatenate([[0.0], np.cumsum(est.profile.sin_phi
                                                                     * delta_l)]))
    np.testing.assert_allclose(growth[:, 0], T_C0 + integral, rtol=0, atol=1e-12)
    # ... which is also the axial climb of the predicted coil heads (Eq. A-4).
    np.testing.assert_allclose(growth[:, 0], T_C0 + est.helix_length(s), rtol=0, atol=1e-12)
    # Growth happens in the injection window: 5.08 mm of helix for 75 mm of coil.
    t_c = growth[:, 0]
    assert t_c[t <= 7.0 + 1e-9] == pytest.approx(T_C0, abs=1e-15)    # the n_prev transient
    assert t_c[-1] - T_C0 == pytest.approx(5.0843e-3, abs=1e-6)
    assert np.all(np.diff(t_c) >= 0.0)
    assert np.all(t_c[t >= 20.0 - 1e-9] == t_c[-1])                # no injection after 20 s


def test_r4c_r_t_is_sin_phi_times_tau_in(r4c):
    est, growth, s, inj = r4c['estimator'], r4c['growth'], r4c['injected'], r4c['injection']
    expected = np.array([est(x) for x in s[:-1]]) * inj[:-1]       # rate of the interval
    np.testing.assert_array_equal(growth[1:, 2], expected)
    r_t = growth[:, 2]
    assert r_t.max() == pytest.approx(est.max_ratio * TAU_IN, rel=1e-12)
    assert r_t.max() == pytest.approx(0.8243e-3, abs=1e-7)          # 0.1649 x 5 mm/s
    # r_m = rho_c tau_in (Eq. 2-35), as in R4-A
    np.testing.assert_allclose(growth[1:, 3], 1.3333333333333333 * inj[:-1], rtol=1e-15)


def test_r4c_beta_is_beta_star_of_the_profiles_max_r_t(r4c):
    scenario, est = r4c['scenario'], r4c['estimator']
    nodes = NodeSet(scenario, est, r4c['plant'])
    max_rate = est.max_ratio * TAU_IN
    expected = beta_star(nodes.models['base_controller'], max_rate)
    assert nodes.base.beta == pytest.approx(expected, rel=1e-12)
    # Eq. 4-34: beta* = max r_t |n_perp_y| / cos q0 is linear in r_t: R4-A's 5.7795 mm/s for
    # r_t = 4.1667 mm/s scaled to max r_t = 0.16487 x 5 mm/s = 0.82434 mm/s: 1.1434 mm/s.
    assert max_rate == pytest.approx(0.82434e-3, abs=1e-8)
    assert nodes.base.beta == pytest.approx(0.0057794826 * 0.82434e-3 / (0.005 / 1.2),
                                            rel=1e-4)
    assert nodes.base.beta == pytest.approx(1.14343e-3, abs=1e-8)
    # The base controller node builds its own profile from its view: same max_ratio.
    assert profile_for_scenario(scenario, 'base_controller').max_ratio == est.max_ratio
    wdot = np.asarray(r4c['outcome'].trace.wdot, dtype=float)
    assert 0.0 < np.nanmax(np.abs(wdot)) <= nodes.base.beta * (1.0 + 1e-12)


def test_r4c_completes(r4c):
    out = r4c['outcome']
    tr = out.trace
    assert out.completed, (out.break_time, out.break_reason)
    assert out.break_time is None and out.break_reason == ''
    assert tr.t[-1] == pytest.approx(25.0)
    assert tr.w[-1] == pytest.approx(-5.4404e-3, abs=2e-7)        # R4-A: -60.56 mm
    assert tr.f_e[-1] == pytest.approx(-0.1, abs=1e-4)
    assert np.nanmax(np.abs(tr.delta_w[int(6.0 / 0.002):])) < 0.5e-3
    # The plant grows in the same conical sac: its t_c is the estimator's.
    assert tr.t_c[-1] == pytest.approx(r4c['growth'][-1, 0], abs=1e-12)


# --- model mismatch: the plant grows in a cylinder -------------------------------------------

def test_mismatch_plant_t_c_differs_from_the_estimate(r4c, mismatch):
    est, plant = mismatch['estimator'], mismatch['plant']
    assert plant is not est and plant.max_ratio > est.max_ratio
    # The estimator is unchanged by what the plant does ...
    np.testing.assert_array_equal(mismatch['growth'][:, 0], r4c['growth'][:, 0])
    # ... the plant's coil climbs its own (narrower) sac faster.
    t_c_plant = np.asarray(mismatch['outcome'].trace.t_c)
    t_c_est = mismatch['growth'][:, 0]
    np.testing.assert_allclose(t_c_plant, T_C0 + plant.helix_length(mismatch['injected']),
                               rtol=0, atol=1e-12)
    assert t_c_plant[-1] - t_c_est[-1] == pytest.approx(3.854e-3, abs=1e-5)
    assert t_c_plant[-1] - T_C0 > 1.5 * (t_c_est[-1] - T_C0)
    # The joint controller regulates the force it predicts from the estimated t_c; with the
    # longer true coil the true force misses F* = -0.1 N (-0.0822 N at 25 s), where R4-C
    # without mismatch holds it.
    out = mismatch['outcome']
    assert out.completed
    assert out.trace.f_e[-1] == pytest.approx(-0.0822, abs=5e-4)
    assert abs(r4c['outcome'].trace.f_e[-1] - (-0.1)) < 1e-4


# --- refusals ----------------------------------------------------------------------------------

def test_unknown_mesh_shape_is_refused_at_load(tmp_path):
    bad = _override(tmp_path, 'shape', _growth_file('mesh: sphere'))
    with pytest.raises(ScenarioError, match=r"'growth\.mesh' = 'sphere' is not allowed"):
        load_scenario([R4C, bad])


def test_missing_mesh_file_is_refused(tmp_path):
    bad = _override(tmp_path, 'missing', _growth_file(
        f'mesh: file\nmesh_file: {tmp_path / "nowhere.stl"}'))
    scenario = load_scenario([R4C, bad])
    with pytest.raises(ScenarioError, match=r"growth_estimator: parameter 'growth\.mesh_file'"
                                            r".*nowhere\.stl.*not found"):
        growth_profiles(scenario)


def test_empty_mesh_file_is_refused(tmp_path):
    scenario = load_scenario([R4C, _override(tmp_path, 'empty', _growth_file('mesh: file'))])
    with pytest.raises(ScenarioError, match=r"'growth\.mesh_file' is empty"):
        growth_profiles(scenario)


def test_open_mesh_file_is_refused(tmp_path):
    tm = conical_sac().trimesh.copy()
    tm.update_faces(np.arange(len(tm.faces)) != 0)         # punch a hole: drop one face
    path = tmp_path / 'holed.stl'
    tm.export(str(path))
    bad = _override(tmp_path, 'holed', _growth_file(f'mesh: file\nmesh_file: {path}'))
    with pytest.raises(ScenarioError, match=r"'growth\.mesh_file'.*not closed"):
        growth_profiles(load_scenario([R4C, bad]))


def test_bad_plant_mesh_names_the_plant(tmp_path):
    bad = _override(tmp_path, 'plant', _growth_file(
        f'mesh: file\nmesh_file: {tmp_path / "absent.ply"}', node='plant_simulator'))
    scenario = load_scenario([R4C, bad])
    assert profile_for_scenario(scenario, 'growth_estimator') is not None
    with pytest.raises(ScenarioError, match=r"plant_simulator: parameter 'growth\.mesh_file'"):
        growth_profiles(scenario)


def test_schedule_longer_than_the_profile_is_refused(tmp_path):
    bad = _override(tmp_path, 'short', _growth_file('geometric:\n  segments: 100'))
    with pytest.raises(ScenarioError, match=r"0\.075 m of coil.*'growth\.geometric\.segments'"
                                            r".*0\.05 m.*at least 150"):
        growth_profiles(load_scenario([R4C, bad]))


def test_too_small_w_col_is_refused(tmp_path):
    bad = _override(tmp_path, 'wcol', _growth_file('geometric:\n  w_col: 0.005'))
    with pytest.raises(ScenarioError, match=r"'growth\.geometric\.w_col' = 0\.005 m is too "
                                            r"small.*0\.0146"):
        growth_profiles(load_scenario([R4C, bad]))


def test_dome_longer_than_the_sac_is_refused(tmp_path):
    bad = _override(tmp_path, 'dome', _growth_file('mesh: dome\nmesh_length: 0.1'))
    with pytest.raises(ScenarioError, match=r"'growth\.mesh_length' = 0\.1 m leaves no neck"):
        growth_profiles(load_scenario([R4C, bad]))


def test_stuck_coil_names_i_max(tmp_path):
    # A cylinder of 10 mm radius is far too tight for turns of at most 2 x 0.00625 rad.
    bad = _override(tmp_path, 'stuck', _growth_file(
        'mesh: cylinder\nmesh_neck_radius: 0.01\ngeometric:\n  i_max: 2'))
    with pytest.raises(ScenarioError, match=r"'growth\.geometric\.i_max' = 2: coil stuck at "
                                            r"segment \d+"):
        growth_profiles(load_scenario([R4C, bad]))


# --- other meshes, files, determinism, clamping ------------------------------------------------

def test_mesh_file_gives_the_generators_profile(tmp_path, r4c):
    path = tmp_path / 'sac_mm.stl'
    mesh = conical_sac()
    mesh.trimesh.copy().apply_scale(1e3).export(str(path))        # as exported, in mm
    ok = _override(tmp_path, 'file', _growth_file(
        f'mesh: file\nmesh_file: {path}\nmesh_file_scale: 0.001'))
    est, _ = growth_profiles(load_scenario([R4C, ok]))
    assert est is not r4c['estimator']
    s = np.linspace(0.0, INJECTED, 301)
    np.testing.assert_allclose(est.helix_length(s), r4c['estimator'].helix_length(s),
                               rtol=0, atol=1e-6)
    assert est.max_ratio == pytest.approx(r4c['estimator'].max_ratio, abs=1e-9)


def test_dome_profile_builds_and_grows(tmp_path):
    ok = _override(tmp_path, 'dome', _growth_file('mesh: dome'))
    est, _ = growth_profiles(load_scenario([R4C, ok]))
    assert est.profile.mesh.name.startswith('dome_on_neck_sac')
    assert est.helix_length(INJECTED) > 1e-3
    assert np.all(est.profile.mesh.signed_distance(est.profile.trajectory.heads)
                  >= 2e-3 * (1 - 1e-9))


def _profile_digest() -> str:
    values = scenario_for_node(load_scenario([R4C]), 'plant_simulator')
    ratio = growth_source.profile_for_node(values, 'plant_simulator')
    traj = ratio.profile.trajectory
    return hashlib.sha256(traj.heads.tobytes() + traj.phi.tobytes()).hexdigest()


def test_profile_is_deterministic_across_builds_and_processes():
    first = _profile_digest()
    growth_source._build_profile.cache_clear()
    assert _profile_digest() == first
    code = ('import sys; sys.path.insert(0, %r); import test_growth_integration as t; '
            'print(t._profile_digest())' % str(Path(__file__).parent))
    other = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                           check=True, cwd=ROOT, timeout=120)
    assert other.stdout.strip() == first


def test_injected_length_beyond_the_profile_holds_the_last_value(r4c, caplog):
    est = GrowthRatio(r4c['estimator'].profile, 'test copy')
    last = float(est.profile.sin_phi[-1])
    with caplog.at_level(logging.WARNING, logger='coil_deploy.core.growth.source'):
        assert est(INJECTED) == last                     # the end itself: no warning
        assert not caplog.records
        assert est(INJECTED * 1.5) == last and est(1.0) == last
    assert len(caplog.records) == 1 and 'exceeds' in caplog.records[0].getMessage()


def test_segment_boundaries_belong_to_the_next_segment(r4c):
    est = r4c['estimator']
    sin_phi, dl = est.profile.sin_phi, est.profile.trajectory.delta_l
    k = 20                                              # first segment with phi > 0
    assert est(k * dl) == sin_phi[k] > 0.0
    assert est(k * dl - 1e-15) == sin_phi[k]            # rounding below the boundary
    assert est(k * dl - 1e-6) == sin_phi[k - 1] == 0.0


# --- the CLI ---------------------------------------------------------------------------------

def test_simulate_cli_on_r4c(tmp_path):
    out = tmp_path / 'r4c'
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    proc = subprocess.run([sys.executable, '-m', 'coil_deploy.simulate', '--scenario', str(R4C),
                           '--out', str(out), '--no-report'], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=300)
    assert proc.returncode in (0, 3), proc.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['scenario'] == 'r4c_geometric_growth'
    assert proc.returncode == 0 and summary['outcome'] == 'completed', summary
    assert math.isclose(summary['force']['final_N'], -0.1, abs_tol=1e-4)
