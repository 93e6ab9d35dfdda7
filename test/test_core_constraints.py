"""Constraint geometry of Chapter 4 (constraints.py): C_wall, C_cat, C_join membership,
Delta_w by the corrected Algorithm 4 and by brentq, the centre line, beta*."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from coil_deploy.core.control.constraints import (FeasibleRegion, base_speed_needed, beta_star,
                                          catheter_region, delta_w_bisection, delta_w_brentq,
                                          wall_region)
from coil_deploy.core.control.joint import target_tip
from coil_deploy.core.model.kinematics import tip_position
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import ScenarioError, load_scenario
from coil_deploy.core.loop.simulation import run

ROOT = Path(__file__).resolve().parents[1]
R4A = ROOT / 'config' / 'r4a_deployment.yaml'


@pytest.fixture(scope='module')
def model():
    return model_from_values(load_scenario([R4A]).values)


@pytest.fixture(scope='module')
def region(model):
    return FeasibleRegion(model)


# --- C_wall ------------------------------------------------------------------------------

BAD_WALLS = [
    # id,            polygon,                                                  message part
    ('non_convex',   ((0.0, 0.0), (1.0, 0.0), (0.3, 0.3), (0.0, 1.0)),          'not convex'),
    ('dented_wall',  ((0.0626757467, 0.2955568399), (0.1310925435, 0.1052435668),
                      (0.15, 0.2), (0.2095574013, 0.1208405569),
                      (0.1999892478, 0.3228515725)),                            'not convex'),
    ('bow_tie',      ((0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)),          'not a simple'),
    ('bow_tie_wall', ((0.0626757467, 0.2955568399), (0.2095574013, 0.1208405569),
                      (0.1310925435, 0.1052435668), (0.1999892478, 0.3228515725)),
                                                                                'not a simple'),
    ('two_points',   ((0.0, 0.0), (1.0, 1.0)),                                  'at least 3'),
]


@pytest.mark.parametrize('name, polygon, message', BAD_WALLS, ids=[b[0] for b in BAD_WALLS])
def test_bad_wall_polygon_is_refused(model, name, polygon, message):
    bad = dataclasses.replace(model, wall=polygon)
    for build in (wall_region, FeasibleRegion):
        with pytest.raises(ScenarioError) as err:
            build(bad)
        assert 'model.wall_polygon' in str(err.value)
        assert message in str(err.value)


def test_wall_in_either_orientation_is_accepted(model, region):
    reverse = dataclasses.replace(model, wall=tuple(reversed(model.wall)))
    assert wall_region(reverse).equals(wall_region(model))
    flipped = FeasibleRegion(reverse)
    rng = np.random.default_rng(4)
    minx, miny, maxx, maxy = region.wall.bounds
    for x, y in rng.uniform([minx, miny], [maxx, maxy], size=(300, 2)):
        assert flipped.in_wall(x, y) == region.in_wall(x, y) == region.wall.covers(Point(x, y))


# --- C_cat ---------------------------------------------------------------------------------

def in_c_cat_polar(model, x, y, w):
    """Exact membership in C_cat by polar coordinates about the end of link 0: a target at
    distance r = 2 l cos(dq2 / 2) fixes dq2, its angle phi = q0 + dq1 + dq2 / 2 fixes dq1."""
    bx, by = model.base_point(w)
    px, py = bx + model.l * math.cos(model.q0), by + model.l * math.sin(model.q0)
    r = math.hypot(x - px, y - py)
    if r > 2 * model.l:
        return False
    dq2 = 2 * math.acos(min(1.0, r / (2 * model.l)))
    phi = math.atan2(y - py, x - px)
    dq1 = (phi - model.q0 - 0.5 * dq2 + math.pi) % (2 * math.pi) - math.pi
    return 0.0 <= dq2 <= model.q_max and 0.0 <= dq1 <= model.q_max


# The polygon's vertices lie on the curved image of the square's edges; its chords cut off
# a sagitta of at most R (dtheta)^2 / 8 = 0.2 m x (q_max / 63)^2 / 8 = 7e-6 m.
SAGITTA = 1e-5


@pytest.mark.parametrize('w', [0.0, -0.02, -0.06])
def test_image_of_the_bend_square_lies_in_catheter_region(model, w):
    poly = catheter_region(model, w)
    assert poly.is_valid and poly.geom_type == 'Polygon'
    rng = np.random.default_rng(17)
    qm = model.q_max
    inner = rng.uniform(0.02, qm - 0.02, size=(500, 2))
    for b1, b2 in inner:
        q1 = model.q0 + b1
        assert poly.covers(Point(tip_position(model, q1, q1 + b2, w)))
    # The image of the square's boundary is the polygon's boundary (to the sagitta)
    s = rng.uniform(0.0, qm, size=50)
    edge = np.vstack([np.column_stack([s, 0 * s]), np.column_stack([0 * s + qm, s]),
                      np.column_stack([s, 0 * s + qm]), np.column_stack([0 * s, s])])
    for b1, b2 in edge:
        q1 = model.q0 + b1
        p = Point(tip_position(model, q1, q1 + b2, w))
        assert poly.exterior.distance(p) <= SAGITTA
    # Bends just outside the square map outside the region
    # ((0.02, -0.05) is the mirror of (-0.03, 0.05): a clockwise elbow is no way in)
    for b1, b2 in [(-0.05, 0.5), (qm + 0.05, 0.5), (0.5, qm + 0.05), (0.02, -0.05)]:
        q1 = model.q0 + b1
        assert not poly.covers(Point(tip_position(model, q1, q1 + b2, w)))


def test_catheter_region_moves_with_w_along_q0(model):
    c0 = np.array(model.c0)
    base = np.array(catheter_region(model, 0.0).exterior.coords)
    for w in (-0.06, -0.01, 0.013):
        moved = np.array(catheter_region(model, w).exterior.coords)
        np.testing.assert_allclose(moved, base + w * c0, rtol=0.0, atol=1e-15)


@pytest.mark.parametrize('w', [0.0, -0.02])
def test_catheter_region_agrees_with_polar_membership(model, w):
    poly = catheter_region(model, w)
    rng = np.random.default_rng(8)
    minx, miny, maxx, maxy = poly.bounds
    for x, y in rng.uniform([minx, miny], [maxx, maxy], size=(1000, 2)):
        p = Point(x, y)
        if poly.covers(p) != in_c_cat_polar(model, x, y, w):
            assert poly.exterior.distance(p) <= SAGITTA


# --- C_join membership: cheap (errata 21) vs shapely ------------------------------------

# Disagreement is allowed only next to C_join's boundary: contains_target decides by the
# exact curved edges of C_cat (IK bends in [0, q_max]); contains_target_exact by the
# polygonal approximation of those curves (64 vertices a side: sagitta < 1e-5 m).
BOUNDARY_BAND = 1e-4


@pytest.mark.parametrize('w', [0.0, -0.02])
def test_cheap_membership_agrees_with_shapely(region, w):
    minx, miny, maxx, maxy = region.wall.bounds
    rng = np.random.default_rng(2024 + int(-1000 * w))
    pts = rng.uniform([minx, miny], [maxx, maxy], size=(3000, 2))
    cheap = np.array([region.contains_target(x, y, w) for x, y in pts])
    exact = np.array([region.contains_target_exact(x, y, w) for x, y in pts])
    assert 100 < cheap.sum() < 2900          # both classes are well represented
    boundary = region.at(w).boundary
    far = [i for i in np.nonzero(cheap != exact)[0]
           if boundary.distance(Point(*pts[i])) > BOUNDARY_BAND]
    assert far == [], [(tuple(pts[i]), cheap[i], exact[i]) for i in far]


def test_join_is_catheter_region_intersected_with_wall(region, model):
    for w in (0.0, -0.03):
        expect = catheter_region(model, w).intersection(wall_region(model))
        assert region.at(w).symmetric_difference(expect).area < 1e-12


# --- Delta_w: Algorithm 4 (corrected) vs brentq --------------------------------------------

def _axis_targets(region):
    """Points of the centre line at w, moved by s along the base axis: the exact answer is
    Delta_w = -s (the centre line at w + s passes through them)."""
    c0 = np.array(region.c0)
    out = []
    for w in (0.0, -0.03):
        for x in (0.09, 0.12, 0.15, 0.18):
            p = np.array([x, region.centre_y(x, w)])
            for s in (-0.01, -0.003, -0.001, -2e-4, 5e-4, 0.002, 0.005, 0.01):
                out.append((w, s, *(p + s * c0)))
    return out


def test_delta_w_brentq_is_exact_on_axis_targets(region):
    for w, s, x, y in _axis_targets(region):
        np.testing.assert_allclose(delta_w_brentq(region, x, y, w).value, -s, atol=1e-10)


def test_delta_w_bisection_and_brentq_agree_tightly(region):
    got, ref = [], []
    for w, s, x, y in _axis_targets(region):
        bis = delta_w_bisection(region, x, y, w, tolerance=1e-9, max_iterations=100)
        assert abs(bis.residual) < 1e-9 and bis.iterations < 100
        got.append(bis.value)
        ref.append(delta_w_brentq(region, x, y, w).value)
    np.testing.assert_allclose(got, ref, rtol=0.0, atol=1e-6)


def _de_ds(region, x, y, w, s):
    """de/ds of e(s) = C(x + s c0x, w) - (y + s c0y)."""
    c0x, c0y = region.c0
    return region.centre_slope(x + s * c0x, w) * c0x - c0y


def test_delta_w_default_tolerance_within_residual_bound(region):
    """With tolerance 1e-4 the bisection stops with |e_y| < 1e-4; by the mean value
    theorem |Delta_w,bis - Delta_w| = |e_y| / |e'(xi)| for some xi between the two, so
    the bound uses the smallest |de/ds| on that interval."""
    checked = 0
    for w, s, x, y in _axis_targets(region):
        bis = delta_w_bisection(region, x, y, w)
        root = delta_w_brentq(region, x, y, w)
        assert abs(bis.residual) < 1e-4
        lo, hi = sorted((bis.value, root.value))
        slope = min(abs(_de_ds(region, x, y, w, s_)) for s_ in np.linspace(lo, hi, 21))
        bound = (abs(bis.residual) + abs(root.residual)) / slope
        assert abs(bis.value - root.value) <= bound * (1 + 1e-9) + 1e-15
        checked += bis.value != root.value
    assert checked > 10


@pytest.fixture(scope='module')
def r4a_trace():
    return run(load_scenario([R4A])).trace


def _r4a_inputs(trace):
    """The base controller's inputs at tick k: x* of tick k - 1 and the measured w of k."""
    return [(trace.target[k - 1], trace.w[k], trace.delta_w[k]) for k in range(1, len(trace.t))]


# errata "Reproduction status": Delta_w iterations 0-1 at tolerance 1e-4, <= 4 at 1e-5.
# This implementation counts every e_y evaluation, including the one that meets the
# tolerance; at 1e-5 it needs 5 on 1792 of 12500 ticks (reported), hence the 5.
ITERATIONS = [
    # tolerance,  allowed iteration counts
    (1e-4,        {0, 1}),
    (1e-5,        {0, 1, 2, 3, 4, 5}),
]


@pytest.mark.parametrize('tolerance, allowed', ITERATIONS)
def test_bisection_iterations_on_r4a_targets(region, r4a_trace, tolerance, allowed):
    counts = Counter()
    for (x, y), w, dw in _r4a_inputs(r4a_trace):
        result = delta_w_bisection(region, x, y, w, tolerance=tolerance)
        counts[result.iterations] += 1
        if tolerance == 1e-4:          # the scenario's own setting: same value as the run
            assert result.value == dw
    assert set(counts) <= allowed, counts
    assert sum(counts.values()) == len(r4a_trace.t) - 1


# --- Centre line ----------------------------------------------------------------------------

def test_centre_line_coefficients_match_reference(region):
    """scenarios.md: a0..a4 = 206.159, -147.323, 35.1493, -3.56864, 0.398345 (x^4 first)."""
    coef = region.centre.convert().coef[::-1]
    np.testing.assert_allclose(coef, [206.159, -147.323, 35.1493, -3.56864, 0.398345],
                               rtol=1e-3)


def test_centre_line_runs_through_the_middle_of_c_join(region):
    """The fit of the 200 cut midpoints (Eq. 4-10) runs through the middle of C_join(0).

    Near the narrow left tip of C_join (a corner: cuts there are < 4 mm tall) a quartic
    cannot follow the midpoints and leaves the region (by up to 4.3 mm at the first cut),
    so the inside / near-middle claims are made over the middle 80 % of the x extent."""
    join = region.join0
    minx, _, maxx, _ = join.bounds
    xs = np.linspace(minx, maxx, 202)[1:-1]
    rel, absolute = [], []
    for x in xs:
        cut = join.intersection(LineString([(x, 0.0), (x, 1.0)]))
        lo, hi = cut.bounds[1], cut.bounds[3]
        mid = 0.5 * (lo + hi)
        absolute.append(region.centre_y(x, 0.0) - mid)
        rel.append(absolute[-1] / (hi - lo))
    rel, absolute = np.abs(rel), np.abs(absolute)
    middle = slice(len(xs) // 10, -len(xs) // 10)
    assert rel[middle].max() < 0.10          # measured 0.068: inside with 40 % margin
    assert np.sqrt(np.mean(absolute ** 2)) < 1.5e-3     # measured 0.98 mm over all cuts
    # Where the deployment starts, x*(0): the line is within 5 % of the middle
    x, y = target_tip(region.model, -0.1, 0.05, 0.0)
    cut = join.intersection(LineString([(x, 0.0), (x, 1.0)]))
    lo, hi = cut.bounds[1], cut.bounds[3]
    assert abs(region.centre_y(x, 0.0) - 0.5 * (lo + hi)) < 0.05 * (hi - lo)


def test_centre_line_moves_with_w(region):
    c0x, c0y = region.c0
    for w in (-0.05, 0.01):
        for x in (0.08, 0.14, 0.2):
            np.testing.assert_allclose(region.centre_y(x + w * c0x, w),
                                       region.centre_y(x, 0.0) + w * c0y, atol=1e-13)


# --- beta* and the speed really needed ------------------------------------------------------

def test_beta_star_and_the_speed_needed(model, region):
    """Eq. 4-34: beta* = r_t |n_perp_y| / cos q0 = 0.0057794826 for r_t = 0.05/12; with the
    centre line's slope at x*(0) (errata 18) the base needs 0.00499 m/s: beta* is 16 %
    more than that (which is why beta*/2 breaks)."""
    r_t = 0.05 / 12
    b = beta_star(model, r_t)
    np.testing.assert_allclose(b, 0.0057794826, rtol=1e-8)
    x, _ = target_tip(model, -0.1, 0.05, 0.0)
    needed = base_speed_needed(model, r_t, region.centre_slope(x, 0.0))
    np.testing.assert_allclose(needed, 0.00499, atol=1e-5)
    np.testing.assert_allclose(b / needed - 1.0, 0.16, atol=0.005)
    # A locally horizontal centre line needs r_t n_perp_y / sin q0 (= beta* at pi/4)
    np.testing.assert_allclose(base_speed_needed(model, r_t, 0.0),
                               r_t * abs(model.n_perp[1]) / math.sin(model.q0), rtol=1e-12)


def test_centre_line_fit_is_numpys_least_squares_in_plain_floats(region):
    """least_squares_polynomial / monomial_coefficients (CPU-independent: no LAPACK, no
    vectorised numpy) give Polynomial.fit's and convert()'s numbers to ~1e-12, and the
    region's Horner coefficients are exactly monomial_coefficients of its fit."""
    from numpy.polynomial import Polynomial
    from coil_deploy.core.control.constraints import (least_squares_polynomial,
                                                      monomial_coefficients)
    xs = np.linspace(0.08, 0.21, 120)
    ys = 3.0 * xs ** 4 - xs + 0.01 * np.sin(40.0 * xs)
    mine, ref = least_squares_polynomial(xs, ys, 4), Polynomial.fit(xs, ys, 4)
    np.testing.assert_allclose(mine.coef, ref.coef, rtol=0, atol=1e-12)
    assert tuple(mine.domain) == tuple(ref.domain)
    np.testing.assert_allclose(monomial_coefficients(mine), ref.convert().coef,
                               rtol=1e-9, atol=1e-12)
    assert region._coef == monomial_coefficients(region.centre)[::-1]
    with pytest.raises(AssertionError):        # the comparison can fail: a degree lower
        np.testing.assert_allclose(least_squares_polynomial(xs, ys, 3).coef[:4],
                                   ref.coef[:4], rtol=0, atol=1e-12)


def test_feasible_region_keeps_one_region_per_model(model):
    """feasible_region: the same object for an equal model (and cuts), numbers bitwise a
    fresh FeasibleRegion's; another model, other cuts or a -0.0 for 0.0 is another."""
    import pickle
    from coil_deploy.core.control.constraints import feasible_region
    a = feasible_region(model, 200)
    assert feasible_region(dataclasses.replace(model), 200) is a
    fresh = FeasibleRegion(model, 200)
    assert pickle.dumps((a._coef, a._wall_edges, a.centre.coef.tolist(),
                         a._cat0_x.tolist(), a._cat0_y.tolist())) == \
        pickle.dumps((fresh._coef, fresh._wall_edges, fresh.centre.coef.tolist(),
                      fresh._cat0_x.tolist(), fresh._cat0_y.tolist()))
    assert feasible_region(model, 100) is not a
    other = dataclasses.replace(model, k_e=model.k_e * 1.5)
    assert feasible_region(other, 200) is not a
    if model.y0 == 0.0:
        assert feasible_region(dataclasses.replace(model, y0=-0.0), 200) is not a
