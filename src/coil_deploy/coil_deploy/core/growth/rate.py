"""Coil growth (Eqs. 2-34, 2-35, 4-3, A-5) and the operator's injection schedule.

The operator pushes coil through the lumen at tau_in (m/s). The coil's helix length t_c
grows at r_t = sin(phi) tau_in (Eq. A-5) and its mass at r_m = rho_c tau_in (Eq. 2-35).
The constant mode of Table 4-1 takes sin(phi) as one number (``growth.rate_ratio``);
the geometric mode (Algorithm 2) makes it a function of the injected length. Both are
integrated with the same zero-order hold: a rate commanded at t holds until the next
command.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Any
from coil_deploy.core.params.views import params


@dataclass(frozen=True)
class InjectionSchedule:
    """tau_in = rate on [start, stop), 0 elsewhere; evaluated on integer ticks."""

    rate: float
    start_tick: int
    stop_tick: int

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'InjectionSchedule':
        p = params(values)
        h = p.sim.time_step
        return cls(rate=p.operator.injection_rate,
                   start_tick=int(round(p.operator.injection_start / h)),
                   stop_tick=int(round(p.operator.injection_stop / h)))

    def rate_at(self, tick: int) -> float:
        return self.rate if self.start_tick <= tick < self.stop_tick else 0.0


@dataclass
class GrowthState:
    """t_c, m_c and the injected length s (m) with the current rates."""

    t_c: float
    m_c: float
    injected: float = 0.0
    r_t: float = 0.0
    r_m: float = 0.0


class CoilGrowth:
    """Integrates t_c, m_c from the injection rate (Eq. 2-34); used by plant and estimator.

    ``ratio(s)`` gives sin(phi) at injected length s: a constant for Table 4-1, the
    Algorithm 2 profile for geometric growth.
    """

    def __init__(self, t_c0: float, m_c0: float, rho_c: float,
                 ratio: Callable[[float], float]) -> None:
        self.state = GrowthState(t_c=t_c0, m_c=m_c0)
        self.rho_c = rho_c
        self.ratio = ratio

    def set_rate(self, tau_in: float) -> None:
        """Rates for injection rate tau_in (Eqs. A-5, 2-35); held until the next call."""
        st = self.state
        st.r_t = self.ratio(st.injected) * tau_in
        st.r_m = self.rho_c * tau_in
        self._tau_in = tau_in

    def advance(self, dt: float) -> None:
        """Integrate over dt with the held rates (Eq. 2-34, forward Euler is exact for
        constant rates)."""
        st = self.state
        st.t_c += st.r_t * dt
        st.m_c += st.r_m * dt
        st.injected += getattr(self, '_tau_in', 0.0) * dt


def constant_ratio(value: float) -> Callable[[float], float]:
    """sin(phi) independent of the injected length (Table 4-1); ``.constant`` holds it
    (the compiled tick of core/loop/compiled.py integrates only this case)."""
    ratio = lambda s: value     # noqa: E731
    ratio.constant = value
    return ratio


def growth_from_values(values: Mapping[str, Any],
                       profile: Callable[[float], float] | None = None) -> CoilGrowth:
    """The growth model a scenario describes; ``profile`` is the geometric sin(phi)(s)."""
    p = params(values)
    if p.growth.source == 'geometric':
        if profile is None:
            raise ValueError('geometric growth needs the Algorithm 2 profile')
        ratio = profile
    else:
        ratio = constant_ratio(p.growth.rate_ratio)
    return CoilGrowth(p.growth.initial_helix_length, p.growth.initial_mass,
                      p.growth.mass_per_length, ratio)
