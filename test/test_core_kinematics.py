"""Forward / inverse kinematics (Eqs. 3-2, 3-12, 4-1, errata 10), the Jacobian's smallest
singular value and the stiffness check of errata 12."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from coil_deploy.core.model.dynamics import gravity_hessian, gravity_torque
from coil_deploy.core.control.joint import stiffness_check, target_tip
from coil_deploy.core.model.kinematics import (inverse_kinematics, jacobian, link_points,
                                         smallest_singular_value, tip_position)
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def model():
    return model_from_values(load_scenario([ROOT / 'config/r3a_force_regulation.yaml']).values)


@pytest.fixture(scope='module')
def literal():
    return model_from_values(load_scenario([ROOT / 'config/r3b_thesis_ch3_literal.yaml']).values)


W_VALUES = [0.0, -0.02, -0.06, 0.013]


def _fk(model, b1, b2, w):
    q1 = model.q0 + b1
    return tip_position(model, q1, q1 + b2, w)


@pytest.mark.parametrize('w', W_VALUES)
def test_ik_inverts_fk_on_random_feasible_bends(model, w):
    rng = np.random.default_rng(int(1000 * (w + 1)))
    bends = rng.uniform(0.0, model.q_max, size=(300, 2))
    for b1, b2 in bends:
        ik = inverse_kinematics(model, *_fk(model, b1, b2, w), w)
        assert ik.reachable and ik.in_range and ik.distance == 0.0
        # arccos loses accuracy near a straight second joint: ~eps / sin(dq2)
        tol = 1e-12 + 1e-15 / max(math.sin(b2), 1e-6)
        np.testing.assert_allclose([ik.q1 - model.q0, ik.q2 - ik.q1], [b1, b2],
                                   rtol=0.0, atol=max(tol, 1e-11))


# Corners of the bend square. Near dq2 = 0 the arccos argument (1 - dq2^2/2) carries a
# rounding error of a few ulp (n eps), so dq2 comes back with an error up to
# sqrt(2 n eps): 4e-8 rad for n = 4; 1e-7 allows n = 20.
CORNERS = [
    # b1,             b2,             angle tolerance
    (0.0,             math.pi / 3,    1e-12),
    (math.pi / 3,     math.pi / 3,    1e-12),
    (math.pi / 3,     0.0,            1e-7),
    (0.0,             0.0,            1e-7),
]


@pytest.mark.parametrize('w', W_VALUES)
@pytest.mark.parametrize('b1, b2, tol', CORNERS)
def test_ik_at_the_corners_of_the_bend_square(model, w, b1, b2, tol):
    ik = inverse_kinematics(model, *_fk(model, b1, b2, w), w)
    assert ik.reachable
    np.testing.assert_allclose([ik.q1 - model.q0, ik.q2 - ik.q1], [b1, b2], rtol=0, atol=tol)


@pytest.mark.parametrize('w', W_VALUES)
@pytest.mark.parametrize('b1, b2', [c[:2] for c in CORNERS])
def test_corners_of_the_bend_square_are_in_range(model, w, b1, b2):
    """Every point of [0, q_max]^2 is in C_cat (errata 15), corners included: in_range
    must not be decided by the IK's rounding (the straight catheter, bends (0, 0), comes
    back as (-1.8e-8, 3.7e-8) and in_range compares with a 1e-12 tolerance)."""
    ik = inverse_kinematics(model, *_fk(model, b1, b2, w), w)
    assert ik.in_range, (ik.q1 - model.q0, ik.q2 - ik.q1, ik.cos_argument)


def test_fk_agrees_with_link_points(model):
    rng = np.random.default_rng(5)
    for q1, q2, w in rng.uniform([-3, -3, -0.1], [3, 3, 0.1], size=(50, 3)):
        np.testing.assert_allclose(link_points(model, q1, q2, w)[-1],
                                   tip_position(model, q1, q2, w), rtol=0, atol=1e-15)
        b = model.base_point(w)
        assert math.dist(b, link_points(model, q1, q2, w)[1]) == pytest.approx(model.l)


# (direction of the target seen from the end of link 0 relative to q0, excess beyond 2l)
UNREACHABLE = [
    # angle (rad),  excess (m)
    (0.0,           1e-6),
    (0.3,           0.0021),
    (1.0,           0.01),
    (-0.4,          0.05),
    (2.5,           0.3),
]


@pytest.mark.parametrize('w', [0.0, -0.03])
@pytest.mark.parametrize('angle, excess', UNREACHABLE)
def test_unreachable_targets_are_detected(model, w, angle, excess):
    bx, by = model.base_point(w)
    p1 = np.array([bx + model.l * math.cos(model.q0), by + model.l * math.sin(model.q0)])
    direction = np.array([math.cos(model.q0 + angle), math.sin(model.q0 + angle)])
    target = p1 + (2 * model.l + excess) * direction
    ik = inverse_kinematics(model, *target, w)
    assert not ik.reachable and not ik.in_range
    assert ik.cos_argument > 1.0
    np.testing.assert_allclose(ik.distance, np.linalg.norm(target - p1) - 2 * model.l,
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(ik.distance, excess, rtol=1e-6)


def test_literal_ch3_target_is_unreachable(literal):
    """R3-B: x* = (0.1410806, 0.2601637) lies 0.2021 m from the end of link 0 (2l = 0.2):
    2.10 mm beyond the reach, arccos argument 1.0422 (scenarios.md, errata last table)."""
    x, y = target_tip(literal, -0.1, 0.05, 0.0)
    np.testing.assert_allclose([x, y], [0.1410806, 0.2601637], atol=1e-7)
    ik = inverse_kinematics(literal, x, y, 0.0)
    assert not ik.reachable
    np.testing.assert_allclose(ik.cos_argument, 1.0422, atol=1e-4)
    np.testing.assert_allclose(ik.distance, 0.00210, atol=5e-6)
    p1 = np.array(literal.base_point(0.0)) + literal.l * np.array(literal.c0)
    np.testing.assert_allclose(np.hypot(x - p1[0], y - p1[1]), 0.2021, atol=5e-5)


def test_r3a_derived_target_and_joint_targets(model):
    """scenarios.md R3-A: x* = (0.1405391, 0.2628881), q* = (0.9472007, 1.5664704)."""
    x, y = target_tip(model, -0.1, 0.05, 0.0)
    np.testing.assert_allclose([x, y], [0.1405391, 0.2628881], atol=1e-7)
    ik = inverse_kinematics(model, x, y, 0.0)
    assert ik.reachable and ik.in_range
    np.testing.assert_allclose([ik.q1, ik.q2], [0.9472007, 1.5664704], atol=1e-7)
    np.testing.assert_allclose([ik.q1 - model.q0, ik.q2 - ik.q1], [0.162, 0.619], atol=5e-4)


CLOCKWISE = [
    # b1,    b2
    (-0.1,   -0.2),
    (-0.5,   -1.0),
    (-1.0,   -0.05),
    (0.0,    -0.4),
    (-0.3,   0.0),
]


@pytest.mark.parametrize('w', [0.0, -0.03])
@pytest.mark.parametrize('b1, b2', CLOCKWISE)
def test_clockwise_targets_are_out_of_range(model, w, b1, b2):
    """Targets made by clockwise bends lie right of the base axis: IK takes the clockwise
    solution (dq = -arccos), reachable but not in C_cat = C_ccw."""
    x, y = _fk(model, b1, b2, w)
    ik = inverse_kinematics(model, x, y, w)
    assert ik.reachable and not ik.in_range
    tol = 3e-8 if b2 == 0.0 else 1e-11
    np.testing.assert_allclose([ik.q1 - model.q0, ik.q2 - ik.q1], [b1, b2], rtol=0, atol=tol)


BEYOND_QMAX = [
    # b1,                b2
    (math.pi / 3 + 0.1,  0.2),
    (0.2,                math.pi / 3 + 0.1),
    (-0.1,               0.6),
]


@pytest.mark.parametrize('b1, b2', BEYOND_QMAX)
def test_counter_clockwise_bends_beyond_the_square_are_out_of_range(model, b1, b2):
    ik = inverse_kinematics(model, *_fk(model, b1, b2, 0.0), 0.0)
    assert ik.reachable and not ik.in_range


def _random_angles(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2 * math.pi, 2 * math.pi, size=(n, 2))
    special = [(0.7, 0.7), (0.7, 0.7 + 1e-3), (0.7, 0.7 + math.pi / 2), (0.7, 0.7 + math.pi),
               (0.3, 0.3 - 1e-4), (1.2, 1.2 + 2 * math.pi)]
    return np.vstack([q, special])


def test_smallest_singular_value_formula_matches_svd(model):
    for q1, q2 in _random_angles(500, 9):
        J = np.array(jacobian(model, q1, q2))
        sv = np.linalg.svd(J, compute_uv=False)
        # The closed form l sqrt(1 - |cos|) loses precision at a straight joint (1 - cos
        # underflows below 1e-8 rad): absolute 1e-9 m/rad, relative 1e-7 elsewhere.
        np.testing.assert_allclose(smallest_singular_value(model, q1, q2), sv.min(),
                                   rtol=1e-7, atol=1e-9)


def test_jacobian_is_the_derivative_of_the_tip(model):
    rng = np.random.default_rng(13)
    e = 1e-6
    for q1, q2 in rng.uniform(-3, 3, size=(30, 2)):
        J = np.array(jacobian(model, q1, q2))
        col1 = (np.array(tip_position(model, q1 + e, q2, 0.0))
                - tip_position(model, q1 - e, q2, 0.0)) / (2 * e)
        col2 = (np.array(tip_position(model, q1, q2 + e, 0.0))
                - tip_position(model, q1, q2 - e, 0.0)) / (2 * e)
        np.testing.assert_allclose(J, np.column_stack([col1, col2]), atol=1e-9)


def _shaped_hessian(model, q1, q2):
    k = model.k
    K = np.array([[2 * k, -k], [-k, k]])
    return K + np.array(gravity_hessian(model, q1, q2))


def test_stiffness_check_matches_eigvalsh(model):
    for q1, q2 in _random_angles(300, 21):
        np.testing.assert_allclose(stiffness_check(model, q1, q2),
                                   np.linalg.eigvalsh(_shaped_hessian(model, q1, q2)),
                                   rtol=1e-9, atol=1e-14)


def test_gravity_hessian_is_the_derivative_of_gravity(model):
    e = 1e-6
    for q1, q2 in _random_angles(20, 3)[:20]:
        num = np.column_stack([
            (np.array(gravity_torque(model, q1 + e, q2)) - gravity_torque(model, q1 - e, q2)),
            (np.array(gravity_torque(model, q1, q2 + e)) - gravity_torque(model, q1, q2 - e))
        ]) / (2 * e)
        np.testing.assert_allclose(gravity_hessian(model, q1, q2), num, atol=1e-10)


STIFFNESS_AT_Q_STAR = [
    # scenario,                         expected eigenvalues,  tolerance (half a digit)
    ('r3b_thesis_ch3_literal.yaml',     (0.0083, 0.218),       (5e-5, 5e-4)),   # errata 12
    ('r3a_force_regulation.yaml',       (0.0100, 0.2226),      (5e-5, 5e-5)),   # measured
]


@pytest.mark.parametrize('name, expected, tol', STIFFNESS_AT_Q_STAR)
def test_shaped_potential_positive_definite_at_q_star(name, expected, tol):
    """Errata 12: lambda_min(K) = 0.038 < k_g fails, but K + dg/dq(q*) is positive
    definite. The 0.218 / 0.0083 of errata 12 are at the literal Table 3-1 q* (the
    nearest reachable configuration of R3-B); at the R3-A q* they are 0.2226 / 0.0100."""
    m = model_from_values(load_scenario([ROOT / 'config' / name]).values)
    ik = inverse_kinematics(m, *target_tip(m, -0.1, 0.05, 0.0), 0.0)
    lo, hi = stiffness_check(m, ik.q1, ik.q2)
    np.testing.assert_allclose(lo, expected[0], rtol=0.0, atol=tol[0])
    np.testing.assert_allclose(hi, expected[1], rtol=0.0, atol=tol[1])
    assert lo > 0.0
    k = m.k
    assert np.linalg.eigvalsh([[2 * k, -k], [-k, k]]).min() == pytest.approx(0.0382, abs=1e-4)
