"""Constraint geometry of Chapter 4 (Eqs. 4-4..4-10, 4-15..4-24, corrected).

C_cat: the tip positions the catheter reaches with counter-clockwise bends in
[0, q_max]^2 (Eq. 4-6, errata 15); C_wall: the convex aneurysm polygon; C_join their
intersection, computed exactly with shapely (errata 16 replaces Algorithm 3); the centre
line: a 4th-order polynomial through the middle of C_join(w = 0) (Eq. 4-10), moved with
w; Delta_w: how far the base must move so that the centre line contains x* (Eqs. 4-15..
4-20, errata 19), by the corrected Algorithm 4 and by brentq.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from typing import NamedTuple

import numpy as np
import shapely
from numpy.polynomial import Polynomial
from shapely.geometry import LineString, Point, Polygon

from coil_deploy.core.model.kinematics import inverse_kinematics
from coil_deploy.core.model.catheter import Model
from coil_deploy.core.errors import ScenarioError
from coil_deploy.core.params.wall import wall_polygon


POINTS_CACHE = 256      # C_join vertex lists kept by FeasibleRegion.points_at


def wall_region(model: Model) -> Polygon:
    """C_wall of the model as a shapely polygon (checked: simple and convex)."""
    return wall_polygon(model.wall)


def catheter_region(model: Model, w: float = 0.0, samples: int = 64) -> Polygon:
    """C_cat(w): image of the bend square [0, q_max]^2 under the tip map (Eq. 4-6, errata 15).

    The boundary of the image is the image of the square's boundary, walked
    counter-clockwise in (dq1, dq2): dq2 = 0, dq1 = q_max, dq2 = q_max, dq1 = 0. The map
    is one-to-one on the square (det J = l^2 sin dq2 >= 0), so the polygon is simple.
    """
    qm = model.q_max
    s = np.linspace(0.0, qm, samples)
    edges = [np.column_stack([s, np.zeros_like(s)]),
             np.column_stack([np.full_like(s, qm), s]),
             np.column_stack([s[::-1], np.full_like(s, qm)]),
             np.column_stack([np.zeros_like(s), s[::-1]])]
    bends = np.vstack([e[:-1] for e in edges])
    q1 = model.q0 + bends[:, 0]
    q2 = q1 + bends[:, 1]
    bx, by = model.base_point(w)
    l = model.l
    c0, s0 = math.cos(model.q0), math.sin(model.q0)
    # math.cos/sin (libm) per vertex, not np.cos/np.sin: numpy's vectorised sin/cos take
    # other code paths on other CPUs (AVX-512) and differ in the last bits, and the golden
    # bags recorded on one machine then failed the byte-for-byte replay on another
    x = np.array([bx + l * (c0 + math.cos(a) + math.cos(b)) for a, b in zip(q1, q2)])
    y = np.array([by + l * (s0 + math.sin(a) + math.sin(b)) for a, b in zip(q1, q2)])
    poly = Polygon(np.column_stack([x, y]))
    return poly if poly.is_valid else poly.buffer(0)


class FeasibleRegion:
    """C_join(w) = C_cat(w) intersected with C_wall, and its centre line (Eq. 4-10)."""

    def __init__(self, model: Model, cuts: int = 200) -> None:
        self.model = model
        self.wall = wall_region(model)
        self.cat0 = catheter_region(model, 0.0)
        self.join0 = self.cat0.intersection(self.wall)
        if self.join0.is_empty:
            raise ScenarioError('C_join is empty at w = 0: the catheter cannot reach into '
                                'the wall polygon (check model.base_position, '
                                'model.wall_polygon, model.max_bend)')
        self.centre = fit_centre_line(self.join0, cuts)
        self._coef = monomial_coefficients(self.centre)[::-1]                  # Horner
        self._wall_edges = _edges(model.wall)
        self.c0 = (math.cos(model.q0), math.sin(model.q0))
        # affinity.translate computes x' = 1 x + 0 y + x_off, y' = 0 x + 1 y + y_off; the
        # part without the offset does not depend on w (same operations, same order)
        xy = shapely.get_coordinates(self.cat0)
        self._cat0_x = 1.0 * xy[:, 0] + 0.0 * xy[:, 1]
        self._cat0_y = 0.0 * xy[:, 0] + 1.0 * xy[:, 1]
        self._points: dict[tuple[float, float], list[tuple[float, float]]] = {}

    def at(self, w: float) -> Polygon:
        """C_join(w): C_cat moved by w along q0, intersected with C_wall (Eq. 4-9, errata 16)."""
        xoff, yoff = w * self.c0[0], w * self.c0[1]
        if self.cat0.is_empty:
            cat = self.cat0
        else:       # = affinity.translate(self.cat0, xoff, yoff), without its set-up
            cat = shapely.transform(self.cat0, lambda _: np.stack(
                [self._cat0_x + xoff, self._cat0_y + yoff]).T)
        return cat.intersection(self.wall)

    def points_at(self, w: float) -> list[tuple[float, float]]:
        """The vertices of C_join(w) (what /constraints/feasible_region carries); kept for
        the w of recent calls (w repeats while the base stands still)."""
        key = (w, math.copysign(1.0, w))
        points = self._points.get(key)
        if points is None:
            points = polygon_points(self.at(w))
            if len(self._points) >= POINTS_CACHE:
                del self._points[next(iter(self._points))]      # the oldest
            self._points[key] = points
        return list(points)

    def centre_y(self, x: float, w: float) -> float:
        """C(x, w) = P(x - w_x) + w_y with (w_x, w_y) = w (cos q0, sin q0) (Eq. 4-10)."""
        xi = x - w * self.c0[0]
        acc = 0.0
        for c in self._coef:
            acc = acc * xi + c
        return acc + w * self.c0[1]

    def centre_slope(self, x: float, w: float) -> float:
        return float(self.centre.deriv()(x - w * self.c0[0]))

    def contains_target(self, x: float, y: float, w: float) -> bool:
        """x* in C_join(w), cheap form (errata 21): x* in C_wall and IK bends in [0, q_max]."""
        return in_convex(self._wall_edges, x, y) and inverse_kinematics(
            self.model, x, y, w).in_range

    def contains_target_exact(self, x: float, y: float, w: float) -> bool:
        """Same test by shapely membership (slow; used to check the cheap one)."""
        return self.at(w).covers(Point(x, y))

    def in_wall(self, x: float, y: float) -> bool:
        return in_convex(self._wall_edges, x, y)


REGIONS_KEPT = 8        # FeasibleRegions kept by feasible_region
_regions: dict[bytes, FeasibleRegion] = {}


def feasible_region(model: Model, cuts: int = 200) -> FeasibleRegion:
    """FeasibleRegion(model, cuts), kept for the models of recent calls. It is a pure
    function of them and holds no state but a cache of pure results, so one object serves
    every caller with the same model: the in-process run builds two per run (base
    controller, supervisor) and a study thousands with the same controller models, at
    17 ms each (the centre-line fit's 200 cuts). Keyed by the pickled model, so -0.0 and
    0.0 are different models."""
    key = pickle.dumps((dataclasses.astuple(model), cuts), protocol=4)
    region = _regions.get(key)
    if region is None:
        region = FeasibleRegion(model, cuts)
        if len(_regions) >= REGIONS_KEPT:
            del _regions[next(iter(_regions))]          # the oldest
        _regions[key] = region
    return region


def polygon_points(poly) -> list[tuple[float, float]]:
    """Exterior ring of a shapely polygon (largest part of a multipolygon), unclosed."""
    if poly.is_empty:
        return []
    if poly.geom_type != 'Polygon':
        poly = max(poly.geoms, key=lambda g: g.area)
    return [(x, y) for x, y in shapely.get_coordinates(poly.exterior)[:-1].tolist()]


def fit_centre_line(region: Polygon, cuts: int = 200) -> Polynomial:
    """4th-order least-squares fit to the midpoints of vertical cuts (Eq. 4-10).

    Cuts span the open interval of the region's x extent (the end cuts touch it in a
    single point); numpy.polynomial stands in for MATLAB's fit(x, y, 'poly4').
    """
    minx, miny, maxx, maxy = region.bounds
    xs = np.linspace(minx, maxx, cuts + 2)[1:-1]
    mids_x, mids_y = [], []
    for x in xs:
        cut = region.intersection(LineString([(x, miny - 1.0), (x, maxy + 1.0)]))
        if cut.is_empty:
            continue
        ys = np.asarray(cut.bounds)[[1, 3]]
        mids_x.append(x)
        mids_y.append(0.5 * (ys[0] + ys[1]))
    if len(mids_x) < 5:
        raise ScenarioError('C_join is too small to fit a centre line')
    return least_squares_polynomial(mids_x, mids_y, 4)


def least_squares_polynomial(xs, ys, degree: int) -> Polynomial:
    """The least-squares polynomial of ``degree`` through (xs, ys), as Polynomial.fit gives
    it (x mapped from the data's range onto [-1, 1]), computed in plain Python floats:
    exactly rounded sums (math.fsum) and Gaussian elimination on the normal equations.
    Polynomial.fit solves with LAPACK, whose kernels (OpenBLAS picks them by CPU) round
    differently from one machine to the next; this gives the same bits on every machine,
    and agrees with it to ~1e-12 here (the mapped basis keeps the 5 x 5 system well
    conditioned)."""
    xs, ys = [float(x) for x in xs], [float(y) for y in ys]
    lo, hi = min(xs), max(xs)
    off, scl = -(hi + lo) / (hi - lo), 2.0 / (hi - lo)     # numpy's mapparms to [-1, 1]
    ts = [off + scl * x for x in xs]
    n = degree + 1
    powers = [[t ** j for j in range(2 * n - 1)] for t in ts]
    a = [[math.fsum(p[j + k] for p in powers) for k in range(n)] for j in range(n)]
    b = [math.fsum(y * p[j] for y, p in zip(ys, powers)) for j in range(n)]
    for col in range(n):                                   # partial pivoting
        pivot = max(range(col, n), key=lambda r: abs(a[r][col]))
        a[col], a[pivot], b[col], b[pivot] = a[pivot], a[col], b[pivot], b[col]
        for r in range(col + 1, n):
            f = a[r][col] / a[col][col]
            a[r] = [arc - f * acc for arc, acc in zip(a[r], a[col])]
            b[r] -= f * b[col]
    c = [0.0] * n
    for r in range(n - 1, -1, -1):
        c[r] = (b[r] - math.fsum(a[r][k] * c[k] for k in range(r + 1, n))) / a[r][r]
    return Polynomial(c, domain=[lo, hi], window=[-1.0, 1.0])


def monomial_coefficients(p: Polynomial) -> tuple[float, ...]:
    """p's coefficients in powers of x (x^0 first), expanded from its mapped basis
    (t = off + scl x) in plain Python (Polynomial.convert convolves with numpy, whose dot
    product also rounds by CPU)."""
    off, scl = (float(v) for v in p.mapparms())
    c = [float(v) for v in p.coef]
    out = []
    for m in range(len(c)):
        out.append(math.fsum(c[i] * math.comb(i, m) * off ** (i - m) * scl ** m
                             for i in range(m, len(c))))
    return tuple(out)


def _edges(points) -> tuple:
    pts = list(points)
    area2 = sum(pts[i][0] * pts[(i + 1) % len(pts)][1] - pts[(i + 1) % len(pts)][0] *
                pts[i][1] for i in range(len(pts)))
    orient = 1.0 if area2 > 0 else -1.0
    return tuple((pts[i][0], pts[i][1], pts[(i + 1) % len(pts)][0] - pts[i][0],
                  pts[(i + 1) % len(pts)][1] - pts[i][1], orient) for i in range(len(pts)))


def in_convex(edges, x: float, y: float) -> bool:
    """Point in a convex polygon (boundary counts as inside)."""
    for ax, ay, ex, ey, orient in edges:
        if orient * (ex * (y - ay) - ey * (x - ax)) < 0.0:
            return False
    return True


class DeltaW(NamedTuple):
    """Delta_w = w - w* and how it was found."""

    value: float
    iterations: int
    residual: float


def delta_w_bisection(region: FeasibleRegion, x: float, y: float, w: float,
                      tolerance: float = 1e-4, max_iterations: int = 60) -> DeltaW:
    """Corrected Algorithm 4 (Eqs. 4-15..4-20, errata 19).

    dy0 = C(x*, w) - y*; Delta_w0 = dy0 (cos q0, sin q0); x_w = x* + alpha Delta_w0;
    e_y = C(x_w, w) - y_w (signed); alpha <- alpha + step sign(e_y) sign(dy0), step halves;
    Delta_w = alpha dy0. Covers alpha in (0, 2) only, as the thesis's learning rule does.
    """
    c0x, c0y = region.c0
    dy0 = region.centre_y(x, w) - y                                     # Eq. 4-16
    if abs(dy0) < tolerance:
        return DeltaW(0.0, 0, dy0)
    def error(alpha: float) -> float:
        xw, yw = x + alpha * dy0 * c0x, y + alpha * dy0 * c0y           # Eq. 4-17
        return region.centre_y(xw, w) - yw                              # Eq. 4-15

    alpha, step, n = 1.0, 0.5, 0
    e_y = error(alpha)
    while abs(e_y) >= tolerance and n < max_iterations:
        n += 1
        alpha += step * math.copysign(1.0, e_y) * math.copysign(1.0, dy0)   # Eq. 4-18
        step *= 0.5
        e_y = error(alpha)
    return DeltaW(alpha * dy0, n, e_y)                                  # Eq. 4-20


def delta_w_brentq(region: FeasibleRegion, x: float, y: float, w: float,
                   tolerance: float = 1e-12) -> DeltaW:
    """Delta_w as the root s of e(s) = C(x* + s c0_x, w) - (y* + s c0_y) (errata 19).

    The curve at w - s passes through x* exactly when x* + s c0 lies on the curve at w, so
    Delta_w = s. The bracket starts at the bisection's (0, 2 dy0) and widens if needed.
    """
    from scipy.optimize import brentq       # here: importing it costs every process 0.4 s
    c0x, c0y = region.c0

    def e(s: float) -> float:
        return region.centre_y(x + s * c0x, w) - (y + s * c0y)

    e0 = e(0.0)
    if e0 == 0.0:
        return DeltaW(0.0, 0, 0.0)
    hi = 2.0 * e0 if abs(e0) > 1e-9 else math.copysign(1e-6, e0)
    tries = 0
    while e(hi) * e0 > 0.0:
        hi *= 2.0
        tries += 1
        if tries > 40:
            raise ValueError('Delta_w: the centre line does not cross the base axis '
                             f'through x* = ({x:.6g}, {y:.6g})')
    root, info = brentq(e, 0.0, hi, xtol=tolerance, full_output=True)
    return DeltaW(root, info.iterations, e(root))


def base_velocity(delta_w: float, beta: float, epsilon: float) -> float:
    """wdot = -beta tanh(4 Delta_w / eps) (Eq. 4-22)."""
    return -beta * math.tanh(4.0 * delta_w / epsilon)


def beta_star(model: Model, max_rate: float) -> float:
    """beta* = max r_t |n_perp_y| / cos q0 (Eq. 4-34 as tabulated, errata 18)."""
    return max_rate * abs(model.n_perp[1]) / math.cos(model.q0)


def base_speed_needed(model: Model, rate: float, slope: float) -> float:
    """|wdot*| keeping x* on the centre line: (ydot* - C' xdot*) / (sin q0 - C' cos q0),
    with (xdot*, ydot*) = -r_t n_perp (Eq. 4-12, errata 17, 18)."""
    npx, npy = model.n_perp
    xd, yd = -rate * npx, -rate * npy
    return abs((yd - slope * xd) / (math.sin(model.q0) - slope * math.cos(model.q0)))
