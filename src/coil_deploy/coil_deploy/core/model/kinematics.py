"""Forward and inverse kinematics of the PRB 2R catheter (Eqs. 3-2, 3-12, 4-1, corrected).

Angles q1, q2 are absolute link angles (counter-clockwise from the x axis); the FBG
sensors measure the relative bends dq1 = q1 - q0 and dq2 = q2 - q1.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from coil_deploy.core.model.catheter import Model


def tip_position(model: Model, q1: float, q2: float, w: float) -> tuple[float, float]:
    """Tip t = h(q) = b + l (c0 + c1 + c2), b = (x0, y0) + w c0 (Eqs. 3-2, 4-1)."""
    lw = model.l + w
    return (model.x0 + lw * model.cos_q0 + model.l * (math.cos(q1) + math.cos(q2)),
            model.y0 + lw * model.sin_q0 + model.l * (math.sin(q1) + math.sin(q2)))


def link_points(model: Model, q1: float, q2: float, w: float) -> list[tuple[float, float]]:
    """Base, the two joints and the tip: the catheter as a line strip."""
    b = model.base_point(w)
    l = model.l
    p1 = (b[0] + l * math.cos(model.q0), b[1] + l * math.sin(model.q0))
    p2 = (p1[0] + l * math.cos(q1), p1[1] + l * math.sin(q1))
    p3 = (p2[0] + l * math.cos(q2), p2[1] + l * math.sin(q2))
    return [b, p1, p2, p3]


def jacobian(model: Model, q1: float, q2: float) -> tuple[tuple[float, float],
                                                          tuple[float, float]]:
    """J = dh/dq = l [[-sin q1, -sin q2], [cos q1, cos q2]] (Eq. 3-17)."""
    l = model.l
    return ((-l * math.sin(q1), -l * math.sin(q2)), (l * math.cos(q1), l * math.cos(q2)))


def smallest_singular_value(model: Model, q1: float, q2: float) -> float:
    """Smallest singular value of J: l sqrt(1 - |cos(q2 - q1)|) (closed form for 2x2 J)."""
    return model.l * math.sqrt(max(0.0, 1.0 - abs(math.cos(q2 - q1))))


class IKResult(NamedTuple):
    """Inverse kinematics of a tip target.

    ``reachable`` is False when the arccos argument of Eq. 3-12 is outside [-1, 1] (the
    target is farther than 2 l from the end of link 0, or closer than 0) or the bends
    leave [0, q_max] for a counter-clockwise bend; q1, q2 are then the nearest reachable
    configuration (straight second joint towards the target), never used silently: the
    supervisor breaks on ``reachable`` False. ``distance`` is how far (m) the target lies
    beyond the reach circle (0 when reachable). (A NamedTuple: built every control tick.)
    """

    q1: float
    q2: float
    reachable: bool
    in_range: bool
    cos_argument: float
    distance: float

    @property
    def bends(self) -> tuple[float, float]:
        return self.q1, self.q2


def inverse_kinematics(model: Model, x: float, y: float, w: float) -> IKResult:
    """Joint angles that put the tip at (x, y) for base displacement w (Eq. 3-12, errata 10).

    dx = x* - x0 - (l + w) cos q0, dy = y* - y0 - (l + w) sin q0,
    cos(dq) = (dx^2 + dy^2) / (2 l^2) - 1; a counter-clockwise bend (d <= 0) takes
    dq = +arccos(.), clockwise dq = -arccos(.); q1 = atan2(dy, dx) - dq / 2, q2 = q1 + dq.
    """
    c0, s0 = model.cos_q0, model.sin_q0
    l = model.l
    dx = x - model.x0 - (l + w) * c0
    dy = y - model.y0 - (l + w) * s0
    arg = (dx * dx + dy * dy) / (2.0 * l * l) - 1.0                    # Eq. 3-12
    d = (x - model.x0) * s0 - (y - model.y0) * c0                      # Eq. 4-5
    reach = math.hypot(dx, dy)
    distance = max(0.0, reach - 2.0 * l)
    reachable = -1.0 <= arg <= 1.0
    dq = math.acos(min(1.0, max(-1.0, arg)))                           # clipped only for
    if d > 0.0:                                                        # the fallback
        dq = -dq
    q1 = math.atan2(dy, dx) - 0.5 * dq
    q2 = q1 + dq
    b1 = q1 - model.q0
    if b1 > math.pi or b1 <= -math.pi:
        b1 = _wrap(b1)
    b2 = q2 - q1
    # arccos near 1 turns rounding of a few ulp in its argument into ~1e-8 rad of bend
    # (sqrt(2 * 1e-16)); a straight joint must count as in range.
    tol = 1e-7
    in_range = -tol <= b1 <= model.q_max + tol and -tol <= b2 <= model.q_max + tol
    return IKResult(q1=model.q0 + b1, q2=model.q0 + b1 + b2, reachable=reachable,
                    in_range=reachable and in_range, cos_argument=arg, distance=distance)


def exact_key(*values: float) -> tuple:
    """A key equal for two argument lists only when their floats are the same bits:
    equal floats differ in bits only as 0.0 and -0.0, so zeros carry their sign (a NaN
    equals only itself, the same object: the same bits). For caches of pure results."""
    for v in values:
        if v == 0.0:            # (rare: without zeros the key is the values themselves)
            return values + tuple(math.copysign(1.0, v) for v in values if v == 0.0)
    return values


def _wrap(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))
