"""The equations of motion (dynamics.py) and the closed loop they make with the joint
controller: structure of M, Property 2.2, energy balance, the storage function of
errata 13, and the compiled kernel against the pure-Python path.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coil_deploy.core.model import dynamics as dyn
from coil_deploy.core.plant import kernel
from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.control.joint import JointController
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import load_scenario
from coil_deploy.core.plant.physics import plant_from_values
from coil_deploy.core.loop.simulation import run

ROOT = Path(__file__).resolve().parents[1]
R3A = ROOT / 'config' / 'r3a_force_regulation.yaml'
R4A = ROOT / 'config' / 'r4a_deployment.yaml'
T_C, M_C = 0.05, 0.08          # Table 3-1 coil: helix length and mass
H = 1e-3                       # RK4 step of every scenario


@pytest.fixture(scope='module')
def scenario():
    return load_scenario([R3A])


@pytest.fixture(scope='module')
def model(scenario):
    return model_from_values(scenario.values)


def random_states(model, n: int, seed: int, contact: bool):
    """Seeded states (q1, q2, qc, q1d, q2d, qcd, m_c, w) with bends around [0, q_max],
    the coil inside the tip-contact segment; ``contact`` puts the coil into the wall
    (delta < 0), otherwise short of it (delta > 0)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q1 = model.q0 + rng.uniform(-0.3, model.q_max + 0.3)
        q2 = q1 + rng.uniform(-0.3, model.q_max + 0.3)
        w = rng.uniform(-0.06, 0.02)
        m_c = rng.uniform(0.04, 0.2)
        rho = dyn.contact(model, (q1, q2, 0.0), T_C, w)['rho']
        free_end = rho - model.delta_max - 0.5 * T_C        # delta = free_end - qc
        low, high = (free_end + 1e-3, 0.95 * rho) if contact else (0.1 * rho, free_end - 1e-3)
        if not 0.0 < low < high:
            continue
        qc = rng.uniform(low, high)
        v = rng.normal(size=3) * (1.0, 1.0, 0.1)
        out.append(((q1, q2, qc, *v), m_c, w))
    return out


STATES = ([('free', seed) for seed in range(100, 125)]
          + [('contact', seed) for seed in range(200, 225)])


# --- M(psi) ---------------------------------------------------------------------------

@pytest.mark.parametrize('contact', [False, True], ids=['no_contact', 'contact'])
def test_mass_matrix_symmetric_positive_definite(model, contact):
    states = random_states(model, 200, seed=11 + contact, contact=contact)
    for x, m_c, w in states:
        delta = dyn.contact(model, x, T_C, w)['delta']
        assert (delta < 0.0) == contact
        M = np.array(dyn.mass_matrix(model, x, m_c, w))
        np.testing.assert_array_equal(M, M.T)
        eig = np.linalg.eigvalsh(M)
        # The link block alone is positive definite (det = m^2 l^4 (4/9 - cos^2/4) > 0)
        # and the coil adds m_c [a; 1][a; 1]^T + m_c s^2 [b; 0][b; 0]^T: never singular.
        assert eig.min() > 1e-9 * eig.max(), (x, eig)
        np.linalg.cholesky(M)


def test_mass_matrix_matches_derivative(model):
    """mass_matrix is the M that derivative() inverts: M x_ddot = forces for a state."""
    for x, m_c, w in random_states(model, 20, seed=3, contact=True):
        M = np.array(dyn.mass_matrix(model, x, m_c, w))
        acc = np.array(dyn.derivative(model, x, 0.01, -0.02, T_C, m_c, w)[3:])
        free = dataclasses.replace(model, k=0.0, d=0.0, g=0.0, k_c=0.0, d_c=0.0, k_e=0.0)
        acc_h = np.array(dyn.derivative(free, x, 0.0, 0.0, 0.0, m_c, w)[3:])
        # M (acc - acc_h) is the generalised force without the convective term
        forces = M @ (acc - acc_h)
        c = dyn.contact(model, x, T_C, w)
        q1, q2, qc, q1d, q2d, qcd = x
        k, d, mgl = model.k, model.d, model.m * model.g * model.l
        ux, uy = c['u']
        a1 = model.l * (-math.sin(q1) * ux + math.cos(q1) * uy)
        a2 = model.l * (-math.sin(q2) * ux + math.cos(q2) * uy)
        fe = c['F_e']
        expect = [0.01 - k * (2 * q1 - q2 - model.q0) - d * (2 * q1d - q2d)
                  - 1.5 * mgl * math.cos(q1) + fe * a1,
                  -0.02 - k * (q2 - q1) - d * (q2d - q1d) - 0.5 * mgl * math.cos(q2) + fe * a2,
                  -model.k_c * (qc - 0.5 * T_C - model.dl0) - model.d_c * qcd + fe]
        np.testing.assert_allclose(forces, expect, rtol=1e-9, atol=1e-12)


# --- Property 2.2: dM/dt = C + C^T ------------------------------------------------------

def coriolis_matrix(model, x, m_c, w) -> np.ndarray:
    """C(psi, psi_dot) as a matrix from h = C psi_dot alone.

    h is a quadratic form in psi_dot, h_i = sum_jk Gamma_ijk v_j v_k with Gamma symmetric
    in (j, k) (Christoffel symbols of the first kind), so by polarisation
    0.25 (h(v + e_j) - h(v - e_j)) = sum_k Gamma_ijk v_k = C_ij(v) exactly: the Christoffel
    C for which Property 2.2 holds.
    """
    psi, v = list(x[:3]), np.array(x[3:])

    def h(vel):
        return np.array(dyn.convective_force(model, psi + list(vel), m_c, w))
    return np.column_stack([0.25 * (h(v + e) - h(v - e)) for e in np.eye(3)])


def mass_matrix_rate(model, x, m_c, w, step: float = 1e-3) -> np.ndarray:
    """dM/dt = d/de M(psi + e psi_dot) at e = 0, 4th-order central difference.

    Error budget: truncation step^4 |M^(5)| / 30 ~ 1e-12 x 0.1 (M's derivatives along
    psi_dot stay of the order of M; l/rho factors are below 10) and rounding
    eps |M| / step ~ 2e-16 x 0.1 / 1e-3 ~ 2e-14; step ~ eps^(1/5) ~ 1e-3 balances them, far
    below the 1e-10 asserted.
    """
    psi, v = np.array(x[:3]), np.array(x[3:])

    def M(e):
        return np.array(dyn.mass_matrix(model, list(psi + e * v) + [0.0] * 3, m_c, w))
    return (-M(2 * step) + 8 * M(step) - 8 * M(-step) + M(-2 * step)) / (12 * step)


@pytest.mark.parametrize('kind, seed', STATES)
def test_property_2_2_mdot_equals_c_plus_ct(model, kind, seed):
    (x, m_c, w), = random_states(model, 1, seed=seed, contact=kind == 'contact')
    C = coriolis_matrix(model, x, m_c, w)
    np.testing.assert_allclose(C @ np.array(x[3:]),
                               dyn.convective_force(model, x, m_c, w), rtol=1e-9, atol=1e-15)
    Mdot = mass_matrix_rate(model, x, m_c, w)
    assert np.abs(Mdot).max() > 1e-5          # not a vacuous comparison of zeros
    np.testing.assert_allclose(Mdot, C + C.T, rtol=0.0, atol=1e-10)


# --- Energy balance without damping ---------------------------------------------------

def integrate_energy(model, x, seconds=2.0, m_c=M_C, w=0.0):
    energies = [dyn.energy(model, x, T_C, m_c, w)]
    deltas = [dyn.contact(model, x, T_C, w)['delta']]
    for _ in range(int(round(seconds / H))):
        x = dyn.rk4_step(model, x, H, 0.0, 0.0, T_C, m_c, w)
        energies.append(dyn.energy(model, x, T_C, m_c, w))
        deltas.append(dyn.contact(model, x, T_C, w)['delta'])
    return np.array(energies), np.array(deltas)


def _initial(model, case):
    q1, q2 = math.pi / 3.5, math.pi / 3                       # Table 3-1
    qc = model.dl0 + 0.5 * T_C
    if case == 'no_contact':
        return (q1, q2, qc, 0.0, 0.0, 0.0)
    rho = dyn.contact(model, (q1, q2, 0.0), T_C, 0.0)['rho']
    if case == 'coil_in_wall':     # coil pushed 10 mm into the wall, at rest
        return (q1, q2, rho - model.delta_max - 0.5 * T_C + 0.01, 0.0, 0.0, 0.0)
    return (q1, q2, qc, 0.5, -0.5, 0.3)  # 'thrown_at_wall': coil moving towards the wall


# Relative drift over 2 s of RK4 (global error O(h^4), omega h ~ 0.01-0.05): measured
# 1.8e-9 without contact; the wall force is only C^0-smooth in delta (k_e delta for
# delta <= 0), which costs RK4 accuracy at each crossing: measured 9e-8 .. 4e-7.
ENERGY_CASES = [
    # case,             contact, relative tolerance
    ('no_contact',      False,   2e-8),
    ('coil_in_wall',    True,    2e-6),
    ('thrown_at_wall',  True,    2e-6),
]


@pytest.mark.parametrize('case, contact, rtol', ENERGY_CASES)
def test_energy_conserved_without_damping(model, case, contact, rtol):
    free = dataclasses.replace(model, d=0.0, d_c=0.0)
    E, delta = integrate_energy(free, _initial(model, case))
    assert (delta.min() < -1e-3) == contact, delta.min()
    if contact:
        assert delta.max() > 0.0 or case == 'coil_in_wall'
    assert np.ptp(E) <= rtol * abs(E[0]), (np.ptp(E) / abs(E[0]))


@pytest.mark.parametrize('case', ['no_contact', 'coil_in_wall'])
def test_energy_not_conserved_with_damping(model, case):
    """The same runs with d, d_c on: energy falls, monotonically (dE/dt = -psidot^T D
    psidot), by far more than the tolerance above - the conservation test can fail."""
    E, _ = integrate_energy(model, _initial(model, case))
    assert E[0] - E[-1] > 0.1 * abs(E[0])
    assert np.diff(E).max() <= 1e-12


# --- Storage function of errata 13 along the closed loop -------------------------------

def storage(model, x, q_star, t_c=T_C, m_c=M_C, w=0.0, with_force_term=True):
    """V of errata 13 (independent of the core's energy())."""
    k, mgl = model.k, model.m * model.g * model.l
    K = np.array([[2 * k, -k], [-k, k]])
    M = np.array(dyn.mass_matrix(model, x, m_c, w))
    pd = np.array(x[3:6])
    q, qs = np.array(x[:2]), np.array(q_star)
    qt = q - qs

    def G(a):
        return mgl * (1.5 * math.sin(a[0]) + 0.5 * math.sin(a[1]))
    g_star = mgl * np.array([1.5 * math.cos(qs[0]), 0.5 * math.cos(qs[1])])
    dl = x[2] - 0.5 * t_c - model.dl0
    rho = dyn.contact(model, x, t_c, w)['rho']
    delta = rho - model.delta_max - x[2] - 0.5 * t_c
    dL = rho - (t_c + model.dl0 + model.delta_max)
    V = (0.5 * pd @ M @ pd + 0.5 * qt @ K @ qt + G(q) - G(qs) - g_star @ qt
         + 0.5 * model.k_c * dl * dl + (0.5 * model.k_e * delta * delta if delta < 0 else 0.0))
    if with_force_term:
        V -= 0.5 * model.k_s * min(dL, 0.0) ** 2
    return V


def dissipation(model, x):
    d = model.d
    D = np.array([[2 * d, -d], [-d, d]])
    qd = np.array(x[3:5])
    return qd @ D @ qd + model.d_c * x[5] ** 2


@pytest.fixture(scope='module')
def closed_loop(scenario, model):
    """R3-A, joint controller evaluated at every 1 kHz physics step on the true state (so
    the torque hold adds only O(h^2) per step) with the fixed target q* (no growth, w=0)."""
    v = scenario.values
    ctrl = JointController(model, v['force.target'])
    q1, q2 = v['initial.joint_angles']
    x = (q1, q2, model.dl0 + 0.5 * T_C, 0.0, 0.0, 0.0)
    q_star = ctrl.update(q1, q2, 0.0, T_C, False).q_star
    xs, fe = [x], [dyn.contact(model, x, T_C, 0.0)['F_e']]
    for _ in range(int(round(v['scenario.duration'] / H))):
        cmd = ctrl.update(x[0], x[1], 0.0, T_C, False)
        assert cmd.q_star == q_star
        x = dyn.rk4_step(model, x, H, cmd.tau[0], cmd.tau[1], T_C, M_C, 0.0)
        xs.append(x)
        fe.append(dyn.contact(model, x, T_C, 0.0)['F_e'])
    return {'x': xs, 'f_e': np.array(fe), 'q_star': q_star}


def test_hand_loop_is_the_simulation_at_1khz(closed_loop, tmp_path):
    """The hand-written loop is core.simulation.run with every node at 1 kHz."""
    override = tmp_path / 'khz.yaml'
    override.write_text('/**:\n  ros__parameters:\n    control: {rate: 1000.0}\n'
                        '    sensors: {fbg_rate: 1000.0, fluoro_rate: 1000.0}\n')
    out = run(load_scenario([R3A, override]))
    np.testing.assert_allclose(out.trace.f_e, closed_loop['f_e'], rtol=1e-9, atol=1e-12)
    assert closed_loop['f_e'].min() < -0.11        # the loop went through contact


def test_storage_function_never_increases(model, closed_loop):
    V = np.array([storage(model, x, closed_loop['q_star']) for x in closed_loop['x']])
    dV = np.diff(V)
    # Tolerance: rounding of V (terms <= 0.1 J, eps 2e-16 -> 1e-17 J) and the RK4 local
    # error (h^5 terms, < 1e-15 J here) are far below 1e-12 J; the ZOH of the torque over
    # one step is O(h^2 |dtau/dq| |qdot|^2) ~ 1 % of the dissipation h qdot^T D qdot in
    # the same step, so it cannot make V grow. A wrong storage function grows by
    # ~4e-6 J per step (next test).
    assert dV.max() <= 1e-12, (dV.max(), int(dV.argmax()))
    assert V[0] > 1e-3 and V[-1] < 1e-3 * V[0]     # it did dissipate


def test_storage_function_without_force_term_does_increase(model, closed_loop):
    """Sensitivity: drop -1/2 k_s min(DeltaL, 0)^2 and V rises during contact."""
    V = np.array([storage(model, x, closed_loop['q_star'], with_force_term=False)
                  for x in closed_loop['x']])
    assert np.diff(V).max() > 1e-7


def test_storage_rate_is_minus_dissipation(model, closed_loop):
    xs = closed_loop['x']
    V = np.array([storage(model, x, closed_loop['q_star']) for x in xs])
    P = np.array([dissipation(model, x) for x in xs])
    dV_dt = np.diff(V) / H
    predicted = -0.5 * (P[1:] + P[:-1])        # trapezoid over the step
    # ZOH of the torque (~1 %) and the trapezoid (O(h^2)) set the pointwise tolerance.
    np.testing.assert_allclose(dV_dt, predicted, rtol=0.0, atol=0.01 * np.abs(predicted).max())
    np.testing.assert_allclose(V[-1] - V[0], H * predicted.sum(), rtol=1e-3)


# --- Compiled kernel vs pure Python ------------------------------------------------------

def _closed_loop_plant(values, ticks=1000, chunk=2):
    """A Plant driven like the simulation: controller every ``chunk`` ticks, base moving
    and coil growing (R4-A values), so every state variable changes."""
    model = model_from_values(values)
    plant = plant_from_values(values, model, growth_from_values(values))
    ctrl = JointController(model, values['force.target'])
    states = []
    for k in range(0, ticks, chunk):
        cmd = ctrl.update(plant.x[0], plant.x[1], plant.w, plant.growth.state.t_c, False)
        plant.command(tau=cmd.tau, wdot=-0.004, injection=0.005)
        plant.advance(chunk)
        st = plant.growth.state
        states.append(plant.x + (plant.w, st.t_c, st.m_c, st.injected))
    return states


def _loaded_kernel(monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_KERNEL', raising=False)
    fn = kernel.load()
    if fn is None:                     # an earlier load may have been forced off: retry
        monkeypatch.setattr(kernel, '_tried', False)
        fn = kernel.load()
    if fn is None:
        pytest.fail(f'compiled kernel unavailable: {kernel.why_not}')
    return fn


def test_kernel_and_python_bitwise_identical(monkeypatch):
    values = load_scenario([R4A]).values
    _loaded_kernel(monkeypatch)
    compiled = _closed_loop_plant(values)
    monkeypatch.setattr(kernel, '_lib', None)
    monkeypatch.setattr(kernel, '_tried', True)
    assert kernel.load() is None
    python = _closed_loop_plant(values)
    assert len(compiled) == 500
    first = next(i for i, (a, b) in enumerate(zip(compiled, python)) if a != b) \
        if compiled != python else None
    assert first is None, (f'first difference after {2 * (first + 1)} ticks:\n'
                           f'kernel {compiled[first]}\npython {python[first]}')
    model = model_from_values(values)
    assert dyn.contact(model, python[-1][:6], python[-1][7], python[-1][6])['delta'] < 0
    assert python[-1][6] < -1e-3 and python[-1][7] > values['growth.initial_helix_length']


def test_kernel_builds_from_source(tmp_path):
    """A fresh cache: the kernel compiles with the machine's C compiler and loads."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    env.pop('COIL_DEPLOY_KERNEL', None)
    code = ('from coil_deploy.core.plant import kernel; fn = kernel.load(); '
            'print("ok" if fn is not None else "FAILED: " + kernel.why_not)')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          env=env, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == 'ok', proc.stdout
    assert list((tmp_path / 'coil_deploy').glob('plant_kernel_*.so'))
