"""Constraint-preservation base-velocity controller (Eqs. 4-11..4-24, corrected).

Moves the catheter base along q0 so that the centre line of C_join(w) follows the moving
target x*: wdot = -beta tanh(4 Delta_w / eps) (Eq. 4-22); zero before the start time,
when disabled, and after a break.
"""

from __future__ import annotations

import math
from typing import NamedTuple
from typing import Any, Mapping

from coil_deploy.core.control.constraints import (FeasibleRegion, base_velocity, beta_star,
                                          delta_w_bisection, delta_w_brentq)
from coil_deploy.core.model.catheter import Model
from coil_deploy.core.model.kinematics import exact_key
from coil_deploy.core.params.views import params


class BaseCommand(NamedTuple):
    wdot: float          # base velocity (m/s)
    delta_w: float       # Delta_w = w - w* (m); NaN before a target is known
    iterations: int


class BaseController:
    def __init__(self, model: Model, region: FeasibleRegion, beta: float, epsilon: float,
                 start_time: float, enabled: bool, method: str = 'bisection',
                 tolerance: float = 1e-4) -> None:
        self.model, self.region = model, region
        self.beta, self.epsilon = beta, epsilon
        self.start_time, self.enabled = start_time, enabled
        self.method, self.tolerance = method, tolerance
        self._last: tuple = (None, None)     # (key, Delta_w) of the last call: it repeats
                                             # while the target and the base stand still

    def delta_w(self, x: float, y: float, w: float):
        key = exact_key(x, y, w)
        if key == self._last[0]:
            return self._last[1]
        if self.method == 'brentq':
            dw = delta_w_brentq(self.region, x, y, w)
        else:
            dw = delta_w_bisection(self.region, x, y, w, self.tolerance)
        self._last = (key, dw)
        return dw

    def update(self, t: float, w: float, target: tuple[float, float] | None,
               broken: bool) -> BaseCommand:
        if target is None:
            return BaseCommand(0.0, math.nan, 0)
        dw = self.delta_w(target[0], target[1], w)
        active = self.enabled and not broken and t >= self.start_time - 1e-12
        wdot = base_velocity(dw.value, self.beta, self.epsilon) if active else 0.0
        return BaseCommand(wdot, dw.value, dw.iterations)


def resolve_beta(values: Mapping[str, Any], model: Model, max_rate: float) -> float:
    """base.beta, or base.beta_scale x beta* (Eq. 4-34) when base.beta is 0."""
    p = params(values)
    if p.base.beta > 0.0:
        return p.base.beta
    return p.base.beta_scale * beta_star(model, max_rate)


def base_controller_from_values(values: Mapping[str, Any], model: Model,
                                region: FeasibleRegion, max_rate: float) -> BaseController:
    p = params(values)
    return BaseController(model, region, resolve_beta(values, model, max_rate),
                          p.base.epsilon, p.base.start_time,
                          p.base.enabled, p.base.delta_w_method,
                          p.base.delta_w_tolerance)
