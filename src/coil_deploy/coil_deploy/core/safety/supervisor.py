"""Safety rules: each break condition as a pure function returning a reason or None.

The supervisor issues the break (Eq. 4-24 and the rules below); on a break coil injection
and base motion stop and the joint targets freeze. Rules take plain numbers so that the
node, the in-process simulation and the replay tests evaluate them identically. Reasons
start with a stable code word (``target_outside_c_join:`` ...) that tests and tools match.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple
from typing import Iterable, Sequence

from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.control.joint import target_tip
from coil_deploy.core.model.kinematics import (IKResult, exact_key, inverse_kinematics,
                                               tip_position)
from coil_deploy.core.model.catheter import Model
from coil_deploy.core.params.views import params
from coil_deploy.core.safety.sensor_checks import SensorStream, StreamLimits, limits_from_values
from coil_deploy.core.safety.storage import StorageMonitor, storage_options


def non_finite(named_values: Iterable[tuple[str, Sequence[float] | float]]) -> str | None:
    """First input carrying NaN or Inf."""
    for name, value in named_values:
        vals = value if isinstance(value, (list, tuple)) else (value,)
        for v in vals:
            if not math.isfinite(v):
                return f'non_finite_input: {name} carries {v}'
    return None


def target_unreachable(model: Model, x: float, y: float, w: float,
                       ik: IKResult | None = None) -> str | None:
    """The IK of x* has no solution (Eq. 3-12 arccos argument outside [-1, 1])."""
    ik = ik or inverse_kinematics(model, x, y, w)
    if ik.reachable:
        return None
    return (f'target_unreachable: x* = ({x:.5f}, {y:.5f}) m lies {ik.distance * 1e3:.2f} mm '
            f'beyond the catheter reach at w = {w:.5f} m (IK arccos argument '
            f'{ik.cos_argument:.4f})')


def target_outside_region(region: FeasibleRegion, x: float, y: float, w: float,
                          ik: IKResult | None = None) -> str | None:
    """x* has left C_join(w) (Eq. 4-24): the cheap test of errata 21."""
    ik = ik or inverse_kinematics(region.model, x, y, w)
    if ik.in_range and region.in_wall(x, y):
        return None
    if not region.in_wall(x, y):
        where = 'outside C_wall'
    elif not ik.reachable:
        where = f'beyond the catheter reach by {ik.distance * 1e3:.2f} mm'
    else:
        where = 'outside C_cat (bends)'
    return (f'target_outside_c_join: x* = ({x:.5f}, {y:.5f}) m left C_join at w = {w:.5f} m '
            f'({where}; IK bends {ik.q1 - region.model.q0:.4f}, {ik.q2 - ik.q1:.4f} rad, '
            f'q_max {region.model.q_max:.4f})')


def force_beyond_margin(force_estimate: float, f_max: float, margin: float) -> str | None:
    """|F_e,est| > margin |F_e,max|."""
    if abs(force_estimate) > margin * abs(f_max):
        return (f'force_limit: estimated |F_e| = {abs(force_estimate):.4f} N exceeds '
                f'{margin:.2f} x |F_e,max| = {margin * abs(f_max):.4f} N')
    return None


def bends_out_of_range(dq1: float, dq2: float, q_max: float, tolerance: float) -> str | None:
    """Measured bends outside [0, q_max] by more than ``tolerance``."""
    for name, b in (('dq1', dq1), ('dq2', dq2)):
        if b < -tolerance or b > q_max + tolerance:
            return (f'bend_limit: measured {name} = {b:.4f} rad outside [0, {q_max:.4f}] '
                    f'(tolerance {tolerance:.3f})')
    return None


def tip_outside_wall(region: FeasibleRegion, x: float, y: float) -> str | None:
    """The measured tip left C_wall (kick-out or wall collision)."""
    if region.in_wall(x, y):
        return None
    return f'tip_outside_wall: tip at ({x:.5f}, {y:.5f}) m is outside C_wall'


def command_out_of_range(commands: Sequence[float], max_torque: float, max_speed: float,
                         max_injection: float) -> str | None:
    """Commands (tau1, tau2, wdot, injection) outside their limits; fewer entries before
    the first command of a node."""
    names = ('tau1', 'tau2', 'wdot', 'injection')
    if len(commands) == 2:          # no torque yet: (wdot, injection)
        names = names[2:]
    elif len(commands) != 4:
        return None
    for name, c in zip(names, commands):
        if name.startswith('tau') and abs(c) > max_torque:
            return (f'command_out_of_range: {name} = {c:.4g} N m exceeds |tau| <= '
                    f'{max_torque:.4g} N m')
        if name == 'wdot' and abs(c) > max_speed:
            return (f'command_out_of_range: wdot = {c:.4g} m/s exceeds |wdot| <= '
                    f'{max_speed:.4g} m/s')
        if name == 'injection' and not 0.0 <= c <= max_injection:
            return (f'command_out_of_range: injection rate {c:.4g} m/s outside '
                    f'[0, {max_injection:.4g}] m/s')
    return None


def _all_finite(values: Sequence[float]) -> bool:
    for v in values:            # (a loop: all() over a generator costs more per tick)
        if not math.isfinite(v):
            return False
    return True


def _commands_in_range(commands: Sequence[float], max_torque: float, max_speed: float,
                       max_injection: float) -> bool:
    """True where command_out_of_range certainly finds nothing (its comparisons); False:
    ask it."""
    if len(commands) == 4:
        tau1, tau2, wdot, injection = commands
        return (not abs(tau1) > max_torque and not abs(tau2) > max_torque
                and not abs(wdot) > max_speed and 0.0 <= injection <= max_injection)
    return False


@dataclass(frozen=True)
class Limits:
    """The supervisor's thresholds beyond the ones of Eq. 4-24 (validated parameters)."""

    max_torque: float = math.inf
    max_base_speed: float = math.inf
    max_injection_rate: float = math.inf
    storage_rise: float = math.inf          # inf: no storage watch
    storage_target_tolerance: float = 0.0
    storage_options: tuple[tuple[str, float], ...] = ()   # storage.storage_options
    fbg: StreamLimits | None = None         # None: samples are not checked one by one
    fluoro: StreamLimits | None = None


class SupervisorInputs(NamedTuple):
    """What the supervisor sees at one control tick."""

    t: float
    bends: tuple[float, float]      # measured dq1, dq2 (FBG)
    w: float                        # measured base displacement
    t_c: float                      # coil helix length (growth estimator)
    force_estimate: float           # controller's F_e,est (previous tick), 0 before any
    commands: tuple[float, ...] = ()   # last torque / wdot / injection commands


@dataclass
class SupervisorState:
    broken: bool = False
    reason: str = ''
    time: float = math.nan
    target_was_feasible: bool = False


class Supervisor:
    """Evaluates every rule each control tick; the first failing rule issues the break."""

    def __init__(self, model: Model, region: FeasibleRegion, f_star: float, f_max: float,
                 margin: float = 0.9, bend_tolerance: float = 0.05,
                 break_on_unreachable: bool = True, enforce_region: bool = True,
                 limits: Limits = Limits()) -> None:
        self.model, self.region = model, region
        self.f_star, self.f_max = f_star, f_max
        self.margin, self.bend_tolerance = margin, bend_tolerance
        self.break_on_unreachable = break_on_unreachable
        self.enforce_region = enforce_region
        self.limits = limits
        self.streams = {topic: SensorStream(lim) for topic, lim in (
            ('/fbg/joint_states', limits.fbg), ('/fluoro/base_displacement', limits.fluoro))
            if lim is not None}
        self.storage = (StorageMonitor(model, limits.storage_rise,
                                       limits.storage_target_tolerance,
                                       **dict(limits.storage_options))
                        if math.isfinite(limits.storage_rise) else None)
        self.state = SupervisorState()
        self._target: tuple = (None, None)   # (key, (x*, IK)): x* and its IK depend on
                                             # (t_c, w) only, which repeat at rest

    def check(self, inp: SupervisorInputs) -> str | None:
        """The reason to break now, or None. Pure apart from reading the parameters.

        The rules in order; each one's passing case is tested inline (the same
        comparisons as the rule functions above) and the rule function words the reason."""
        m = self.model
        isfinite = math.isfinite
        b1, b2 = inp.bends[0], inp.bends[1]
        w, t_c, fe, commands = inp.w, inp.t_c, inp.force_estimate, inp.commands
        if not (isfinite(b1) and isfinite(b2) and isfinite(w) and isfinite(t_c)
                and isfinite(fe) and _all_finite(commands)):
            return non_finite((('/fbg/joint_states', inp.bends),
                               ('/fluoro/base_displacement', w), ('/coil/growth', t_c),
                               ('/contact/force_estimate', fe),
                               ('commands', tuple(commands))))
        # The supervisor recomputes x* itself (Eq. 3-9): it does not trust the controller.
        key = exact_key(t_c, w)
        if key == self._target[0]:
            x, y, ik = self._target[1]
        else:
            x, y = target_tip(m, self.f_star, t_c, w)
            ik = inverse_kinematics(m, x, y, w)
            self._target = (key, (x, y, ik))
        # A target that was never feasible is 'unreachable' (R3-B); one that was feasible
        # and moved out has 'left C_join' (Eq. 4-24), even where it also leaves the reach.
        if not ik.reachable and not self.state.target_was_feasible:
            if self.break_on_unreachable:
                return target_unreachable(m, x, y, w, ik)
        elif self.enforce_region:
            if not (ik.in_range and self.region.in_wall(x, y)):
                return target_outside_region(self.region, x, y, w, ik)
            self.state.target_was_feasible = True
        if abs(fe) > self.margin * abs(self.f_max):
            return force_beyond_margin(fe, self.f_max, self.margin)
        lim = self.limits
        if not _commands_in_range(commands, lim.max_torque, lim.max_base_speed,
                                  lim.max_injection_rate):
            reason = command_out_of_range(commands, lim.max_torque, lim.max_base_speed,
                                          lim.max_injection_rate)
            if reason:
                return reason
        tol = self.bend_tolerance
        if b1 < -tol or b1 > m.q_max + tol or b2 < -tol or b2 > m.q_max + tol:
            return bends_out_of_range(b1, b2, m.q_max, tol)
        q1 = m.q0 + b1
        tx, ty = tip_position(m, q1, q1 + b2, w)
        if not self.region.in_wall(tx, ty):
            return tip_outside_wall(self.region, tx, ty)
        if self.storage is not None and ik.in_range and len(commands) == 4:
            # errata 13: V must not rise while q* (the supervisor's own IK of x*) is fixed
            # and the loop is closed (a torque command has been given)
            return self.storage.update(inp.t, (q1, q1 + b2), (ik.q1, ik.q2), t_c, w)
        return None

    def update(self, inp: SupervisorInputs) -> SupervisorState:
        """Latch the first break; later ticks keep it (a reset is the operator's call)."""
        if not self.state.broken:
            reason = self.check(inp)
            if reason:
                self.state.broken, self.state.reason, self.state.time = True, reason, inp.t
        return self.state

    def sensor_sample(self, topic: str, stamp: float, values: Sequence[float], t: float,
                      arrival: float | None = None) -> SupervisorState:
        """Check one sensor sample on arrival (whoever published it); an implausible one
        breaks at time ``t`` (the newest control time known)."""
        stream = self.streams.get(topic)
        if stream is not None:
            reason = stream.sample(stamp, values, arrival)
            if reason:
                self.force_break(t, reason)
        return self.state

    def stale(self, now: float, t: float, clock: str = 'sim time') -> SupervisorState:
        """Break when a sensor stream has been silent longer than its timeout at ``now``
        (the clock of the arrivals)."""
        reason = self.stale_reason(now, clock)
        if reason:
            self.force_break(t, reason)
        return self.state

    def stale_reason(self, now: float, clock: str = 'sim time') -> str | None:
        for stream in self.streams.values():
            reason = stream.stale(now, clock)
            if reason:
                return reason
        return None

    def force_break(self, t: float, reason: str) -> SupervisorState:
        """A break decided outside the rules of ``check`` (a lost node: the node's
        watchdog, which knows wall time); latched like any other."""
        if not self.state.broken:
            self.state.broken, self.state.reason, self.state.time = True, reason, t
        return self.state

    def reset(self, inp: SupervisorInputs, now: float | None = None) -> tuple[bool, str]:
        """Clear the break only when no rule fails now (``now``: also no stream stale at
        that time, on the arrivals' clock); otherwise say which one does."""
        reason = self.check(inp) or (self.stale_reason(now) if now is not None else None)
        if reason:
            return False, f'break kept: {reason}'
        self.state = SupervisorState(target_was_feasible=self.state.target_was_feasible)
        if self.storage is not None:
            self.storage.reset()
        return True, 'break cleared: every condition is clear'


def supervisor_from_values(values, model: Model, region: FeasibleRegion,
                           realtime: bool = False) -> Supervisor:
    """The supervisor of a parameter view (the node's and the in-process simulation's)."""
    v = params(values)                    # typed (core/params/views.py)
    watch = v.supervisor.storage_watch
    storage = watch == 'always' or (watch == 'lockstep' and not realtime)
    limits = Limits(max_torque=v.supervisor.max_torque,
                    max_base_speed=v.supervisor.max_base_speed,
                    max_injection_rate=v.supervisor.max_injection_rate,
                    storage_rise=v.supervisor.storage_rise if storage else math.inf,
                    storage_target_tolerance=v.supervisor.storage_target_tolerance,
                    storage_options=storage_options(v, realtime),
                    fbg=limits_from_values(v, '/fbg/joint_states'),
                    fluoro=limits_from_values(v, '/fluoro/base_displacement'))
    return Supervisor(model, region, v.force.target, v.force.max,
                      v.supervisor.force_margin, v.supervisor.bend_tolerance,
                      v.supervisor.break_on_unreachable,
                      v.supervisor.enforce_target_limits, limits)
