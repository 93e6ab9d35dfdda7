"""The step objects of the control nodes: each node's logic once, for every driver.

A step declares what it needs for control tick k (``requirements(k)``: input topic and
the stamp tick of the sample it must hold) and computes that tick (``step(k, inputs)``:
the inputs it asked for, decoded; returns {output topic: payload}). It holds its own
explicit state, reads no clock and knows nothing of rclpy: core/loop/simulation.py
schedules the steps in the lockstep order in one process (its fused loop, fused.py, builds
the inputs these requirements name once per tick), the rclpy nodes (ros/) carry their
messages; both therefore compute the same numbers (the lockstep contract).

Lockstep data flow at control tick k (P physics ticks per control tick): the plant's
newest sensor samples published by k, the other nodes' outputs of k - P (initial values
at k = 0), the supervisor's verdict of k - P (no break at k = 0).

Realtime drivers call ``step_newest`` with the newest inputs and k the tick of the
sample being answered (joint, base) or of the wall time (timer nodes); it is ``step`` for
every step but the supervisor's, whose rules need the time the sample was taken.
A step may also name inputs it ``held``: taken when they arrived, else the newest.

Payloads (what the per-topic encoders of bag/encoders.py turn into messages):

=============================== ===============================================
/catheter/tendon_torque_cmd     (tau1, tau2) N m
/controller/tip_target          (x*, y*) m
/controller/joint_targets       (dq1*, dq2*) rad
/contact/force_estimate         (F_e,est, ux, uy)
/catheter/base_velocity_cmd     wdot m/s
/constraints/centre_line_error  Delta_w m
/constraints/feasible_region    polygon points [(x, y), ...] of C_join
/coil/injection_rate_cmd        tau_in m/s
/coil/growth                    (t_c, m_c, r_t, r_m)
/visualization/markers          ('target', (x*, y*))
/diagnostics                    [status entries] (wire.status_entry)
/safety/status                  (broken, reason)
/safety/break                   True (once, when the break is issued)
=============================== ===============================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from coil_deploy.contract.wire import status_entry, supervisor_status
from coil_deploy.core.control.base import BaseController
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.control.joint import JointController
from coil_deploy.core.growth.rate import CoilGrowth, InjectionSchedule
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.model.catheter import Model
from coil_deploy.core.plant.physics import Plant
from coil_deploy.core.safety.supervisor import Supervisor, SupervisorInputs

FBG = '/fbg/joint_states'
FLUORO = '/fluoro/base_displacement'
STATUS = '/safety/status'
BREAK = '/safety/break'
CLOCK = '/clock'
CONTACT_FORCE = '/plant/contact_force'
TIP_POSITION = '/plant/tip_position'
GROWTH = '/coil/growth'
INJECTION = '/coil/injection_rate_cmd'
TORQUE = '/catheter/tendon_torque_cmd'
TIP_TARGET = '/controller/tip_target'
JOINT_TARGETS = '/controller/joint_targets'
FORCE_ESTIMATE = '/contact/force_estimate'
WDOT = '/catheter/base_velocity_cmd'
DELTA_W = '/constraints/centre_line_error'
REGION = '/constraints/feasible_region'
MARKERS = '/visualization/markers'
DIAGNOSTICS = '/diagnostics'

isfinite, PI = math.isfinite, math.pi

REGION_PERIOD_S = 0.1        # C_join polygon and markers: 10 Hz (they change slowly)
DIAGNOSTICS_PERIOD_S = 1.0   # each node's periodic status


def every(period_s: float, schedule: Schedule) -> int:
    """How many control ticks make ``period_s`` (at least one)."""
    return max(1, int(round(period_s / (schedule.period * schedule.h))))


def finite(*values: float) -> bool:
    for v in values:            # (a loop: all() over a generator costs more per tick)
        if not isfinite(v):
            return False
    return True


# A controller never computes from a sample that cannot be a measurement (the supervisor
# breaks on it, core/safety/sensor_checks.py): it holds the last plausible one instead,
# so its outputs stay finite and bounded. The limits are physical, not tuning: a relative
# bend beyond pi, a base displacement beyond the 1 m the scenario range allows.
def plausible_bends(bends) -> bool:
    if len(bends) != 2:
        return False
    b1, b2 = bends
    return isfinite(b1) and abs(b1) <= PI and isfinite(b2) and abs(b2) <= PI


def plausible_w(w: float) -> bool:
    return isfinite(w) and abs(w) <= 1.0


class Plausible:
    """The last plausible value of one input, and what was refused last."""

    def __init__(self, check: Callable[[Any], bool]) -> None:
        self.check, self.value, self.refused = check, None, None

    def __call__(self, value):
        if self.check(value):
            self.value, self.refused = value, None
            return value
        self.refused = value
        return self.value


@dataclass
class Step:
    """Base of the control steps: the schedule and the verdict input they all share."""

    schedule: Schedule

    name = ''

    def __post_init__(self) -> None:
        self.diag_every = every(DIAGNOSTICS_PERIOD_S, self.schedule)

    def previous(self, k: int) -> int | None:
        return self.schedule.previous(k)

    def status_need(self, k: int) -> list[tuple[str, int]]:
        prev = self.previous(k)
        return [] if prev is None else [(STATUS, prev)]

    @staticmethod
    def broken(inputs: Mapping[str, Any]) -> bool:
        """The verdict of the tick before (none at the first tick: no break)."""
        return bool(inputs.get(STATUS, False))

    def requirements(self, k: int) -> list[tuple[str, int]]:
        raise NotImplementedError

    def held(self, k: int) -> list[tuple[str, int]]:
        """Inputs passed when present at that tick, else the newest (none by default)."""
        return []

    def step(self, k: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def step_newest(self, k: int, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """Realtime: tick k on the newest inputs, the answered sample taken at ``t`` s."""
        return self.step(k, inputs)

    def diagnostics(self, level: int, message: str, values=()) -> list:
        return [status_entry(self.name, level, message, values)]


class OperatorStep(Step):
    """The operator's injection schedule (Algorithm 1 inputs): tau_in on [start, stop),
    zero from the moment the operator learns of a break (the operator takes over)."""

    name = 'operator_console'

    def __init__(self, schedule: Schedule, injection: InjectionSchedule) -> None:
        super().__init__(schedule)
        self.injection = injection

    def requirements(self, k: int) -> list[tuple[str, int]]:
        return self.status_need(k)

    def step(self, k: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
        return {INJECTION: 0.0 if self.broken(inputs) else self.injection.rate_at(k)}


class GrowthStep(Step):
    """Coil growth t_c, m_c from the injection rate (Eqs. 2-34, 2-35, A-5); it integrates
    the interval since the tick it computed last with the rate commanded then."""

    name = 'growth_estimator'

    def __init__(self, schedule: Schedule, growth: CoilGrowth) -> None:
        super().__init__(schedule)
        self.growth = growth
        self.last_tick: int | None = None

    def requirements(self, k: int) -> list[tuple[str, int]]:
        prev = self.previous(k)
        return [] if prev is None else [(INJECTION, prev), (STATUS, prev)]

    def step(self, k: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
        if self.last_tick is not None and k > self.last_tick:   # [last, k) (Eq. 2-34)
            self.growth.set_rate(0.0 if self.broken(inputs) else inputs.get(INJECTION) or 0.0)
            self.growth.advance((k - self.last_tick) * self.schedule.h)
        self.last_tick = k
        s = self.growth.state
        out: dict[str, Any] = {GROWTH: (s.t_c, s.m_c, s.r_t, s.r_m)}
        if (k // self.schedule.period) % self.diag_every == 0:
            out[DIAGNOSTICS] = self.diagnostics(0, 'ok', [
                ('t_c_m', f'{s.t_c:.6f}'), ('injected_m', f'{s.injected:.6f}')])
        return out


class JointStep(Step):
    """Augmented energy-shaping joint control (Eq. 3-18, corrected) on the FBG bends and
    the measured w, with the growth estimator's t_c of the tick before. Before the first
    sensor samples (and while none is plausible) the torque is held (zero at start)."""

    name = 'joint_controller'

    def __init__(self, schedule: Schedule, model: Model, controller: JointController,
                 t_c0: float) -> None:
        super().__init__(schedule)
        self.model, self.controller, self.t_c0 = model, controller, t_c0
        self.marker_every = every(REGION_PERIOD_S, schedule)
        self.last_tau = (0.0, 0.0)
        self.good_bends, self.good_w = Plausible(plausible_bends), Plausible(plausible_w)
        self.last_level = 0

    def requirements(self, k: int) -> list[tuple[str, int]]:
        s, prev = self.schedule, self.previous(k)
        need = [(FBG, s.fbg_tick(k)), (FLUORO, s.fluoro_tick(k))] if s.sensors_at(k) else []
        if prev is not None:
            need += [(GROWTH, prev), (STATUS, prev)]
        return need

    def step(self, k: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
        bends, w = inputs.get(FBG), inputs.get(FLUORO)
        if bends is None or w is None:
            return {TORQUE: self.last_tau}                  # no sensors yet: hold
        t_c = inputs.get(GROWTH)
        t_c = self.t_c0 if t_c is None else t_c
        broken = self.broken(inputs)
        m = self.model
        bends, w = self.good_bends(bends), self.good_w(w)
        if bends is None or w is None:                      # nothing plausible yet: hold
            return {TORQUE: self.last_tau}
        q1 = m.q0 + bends[0]
        jc = self.controller.update(q1, q1 + bends[1], w, t_c, broken)
        if finite(*jc.tau):
            self.last_tau = jc.tau
            level, text = 0, 'ok'
        else:
            level, text = 2, f'non-finite torque {jc.tau} refused; holding {self.last_tau}'
        refused = self.good_bends.refused or self.good_w.refused
        if refused is not None:
            level, text = 2, (f'implausible sensor sample {refused} ignored: the last '
                              'plausible one held')
        if jc.ik is not None and not jc.ik.reachable:
            level, text = 2, (f'target unreachable by {jc.ik.distance * 1e3:.2f} mm: '
                              'nearest reachable configuration used')
        out: dict[str, Any] = {
            TORQUE: self.last_tau, TIP_TARGET: jc.target,
            JOINT_TARGETS: (jc.q_star[0] - m.q0, jc.q_star[1] - jc.q_star[0]),
            FORCE_ESTIMATE: (jc.force_estimate, *jc.force_direction)}
        n = k // self.schedule.period
        if n % self.marker_every == 0:
            out[MARKERS] = ('target', jc.target)
        if n % self.diag_every == 0 or level != self.last_level:
            self.last_level = level
            out[DIAGNOSTICS] = self.diagnostics(level, text, [
                ('force_estimate_N', f'{jc.force_estimate:.6f}'),
                ('targets_frozen', 'true' if broken else 'false')])
        self.last_command = jc
        return out


class BaseStep(Step):
    """Constraint preservation (Eq. 4-22, corrected): the base velocity from the measured
    w and the joint controller's tip target of the tick before; zero on a break."""

    name = 'base_controller'

    def __init__(self, schedule: Schedule, region: FeasibleRegion,
                 controller: BaseController) -> None:
        super().__init__(schedule)
        self.region, self.controller = region, controller
        self.region_every = every(REGION_PERIOD_S, schedule)
        self.last_wdot = 0.0
        self.good_w = Plausible(plausible_w)

    def requirements(self, k: int) -> list[tuple[str, int]]:
        s, prev = self.schedule, self.previous(k)
        need = [(FLUORO, s.fluoro_tick(k))] if s.sensors_at(k) else []
        if prev is not None:
            need.append((STATUS, prev))
            if s.sensors_at(prev):              # the joint controller published x* then
                need.append((TIP_TARGET, prev))
        return need

    def step(self, k: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
        w, target = inputs.get(FLUORO), inputs.get(TIP_TARGET)
        if w is None:
            return {WDOT: 0.0}                  # no sensors yet: stand still
        broken = self.broken(inputs)
        w = self.good_w(w)
        if target is not None and not finite(*target):
            target = None                       # a non-finite target is no target
        if w is None:                           # nothing plausible yet: stand still
            return {WDOT: 0.0}
        bc = self.controller.update(k * self.schedule.h, w, target, broken)
        wdot = bc.wdot if finite(bc.wdot) else self.last_wdot
        if not broken and finite(bc.wdot):
            self.last_wdot = wdot
        out: dict[str, Any] = {WDOT: 0.0 if broken else wdot}
        if finite(bc.delta_w):
            out[DELTA_W] = bc.delta_w
        n = k // self.schedule.period
        if n % self.region_every == 0:
            out[REGION] = self.region.points_at(w)
        if n % self.diag_every == 0:
            out[DIAGNOSTICS] = self.diagnostics(
                0 if finite(bc.wdot) else 2, 'ok' if finite(bc.wdot) else
                'non-finite wdot refused', [('delta_w_m', f'{bc.delta_w:.6g}'),
                                            ('wdot_m_s', f'{wdot:.6g}')])
        self.last_command = bc
        return out


class SupervisorStep(Step):
    """The safety supervisor's verdict of each control tick (Eq. 4-24 and the rules of
    core/safety/supervisor.py) on the sensors of the tick and the other nodes' outputs of
    the tick before; every sensor sample is also checked on arrival (``sample``).

    A node found lost (``lost``, decided by its carrier with core/safety/liveness.py) is
    a break; from then on the step needs the sensors only and holds that node's newest
    output (inputs it no longer requires may still be passed: the newest known values).
    """

    name = 'safety_supervisor'
    # the inputs' names in its verdicts (a lost node: 'heartbeat_lost: no wdot ...')
    NAMES = {FBG: 'fbg', FLUORO: 'fluoro', GROWTH: 'growth', TORQUE: 'torque', WDOT: 'wdot',
             INJECTION: 'injection', FORCE_ESTIMATE: 'force_estimate'}
    OUTPUTS = (GROWTH, TORQUE, WDOT, INJECTION, FORCE_ESTIMATE)    # the nodes' it reads

    def __init__(self, schedule: Schedule, supervisor: Supervisor, t_c0: float) -> None:
        super().__init__(schedule)
        self.supervisor, self.t_c0 = supervisor, t_c0
        self.silent: list[str] = []          # the lost nodes' outputs (their names)
        self.lost_reason = ''
        self.announced = False               # the break has gone out on /safety/break
        self.last_inputs: SupervisorInputs | None = None
        self.count = 0                       # realtime: verdicts given (its periodic ones)

    def requirements(self, k: int) -> list[tuple[str, int]]:
        s, prev = self.schedule, self.previous(k)
        need = [(FBG, s.fbg_tick(k)), (FLUORO, s.fluoro_tick(k))] if s.sensors_at(k) else []
        if prev is not None and not self.silent:      # after a lost node: sensors only
            need += [(GROWTH, prev), (TORQUE, prev), (WDOT, prev), (INJECTION, prev)]
            if s.sensors_at(prev):
                need.append((FORCE_ESTIMATE, prev))
        return need

    def held(self, k: int) -> list[tuple[str, int]]:
        """The outputs of tick k - P, or a lost node's newest ones."""
        prev = self.previous(k)
        return [] if prev is None else [(topic, prev) for topic in self.OUTPUTS]

    def sample(self, topic: str, stamp: float, values, t: float,
               wall: float | None = None) -> bool:
        """Check one sensor sample on arrival (whoever sent it); ``t``: the time a break
        decided now is stamped with. Returns whether this sample broke."""
        was = self.supervisor.state.broken
        self.supervisor.sensor_sample(topic, stamp, values, t, wall)
        return self.supervisor.state.broken and not was

    def inputs_at(self, t: float, inputs: Mapping[str, Any], commanded: bool = True
                  ) -> SupervisorInputs:
        """The rule inputs from the step inputs (a lost node's newest output, else the
        initial values: t_c0, no force, no commands)."""
        t_c = inputs.get(GROWTH)
        force = inputs.get(FORCE_ESTIMATE) if commanded else None
        tau = inputs.get(TORQUE)
        return SupervisorInputs(
            t=t, bends=inputs[FBG], w=inputs[FLUORO], t_c=self.t_c0 if t_c is None else t_c,
            force_estimate=0.0 if force is None else force,
            commands=(tuple(tau) if tau is not None else ()) + (
                inputs.get(WDOT) if inputs.get(WDOT) is not None else 0.0,
                inputs.get(INJECTION) if inputs.get(INJECTION) is not None else 0.0))

    def step(self, k: int, inputs: Mapping[str, Any]) -> dict[str, Any]:
        s = self.schedule
        if inputs.get(FBG) is not None and inputs.get(FLUORO) is not None:
            prev = self.previous(k)
            t = k * s.h
            if prev is None:
                inp = SupervisorInputs(t=t, bends=inputs[FBG], w=inputs[FLUORO],
                                       t_c=self.t_c0, force_estimate=0.0, commands=())
            else:
                inp = self.inputs_at(t, inputs, s.sensors_at(prev))
            self.last_inputs = inp
            self.supervisor.stale(t, t)              # sim time: the newest sample's stamp
            state = self.supervisor.update(inp)
            if self.silent and not state.broken:
                state = self.supervisor.force_break(t, self.lost_reason)
        else:
            state = self.supervisor.state
        return self.verdict(k, state)

    def step_newest(self, k: int, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """Realtime: the rules on the newest inputs, ``t`` the newest FBG sample's stamp
        (the storage watch differentiates the bends over it; arrivals are irregular);
        staleness is judged on wall time by the carrier (Supervisor.stale)."""
        if inputs.get(FBG) is None or inputs.get(FLUORO) is None:
            return {}
        self.last_inputs = self.inputs_at(t, inputs)
        return self.verdict_now(self.supervisor.update(self.last_inputs))

    def verdict_now(self, state=None) -> dict[str, Any]:
        """Realtime: a verdict now (``state``: the supervisor's present one by default)."""
        self.count += 1
        return self.verdict(self.count * self.schedule.period,
                            self.supervisor.state if state is None else state)

    def verdict(self, k: int, state) -> dict[str, Any]:
        """/safety/status every tick; /safety/break and the reason on /diagnostics once
        when the break is issued; /diagnostics every second."""
        out: dict[str, Any] = {STATUS: (state.broken, state.reason)}
        first = state.broken and not self.announced
        if first:
            self.announced = True
            out[BREAK] = True
        if (k // self.schedule.period) % self.diag_every == 0 or first:
            out[DIAGNOSTICS] = [supervisor_status(state.broken, state.reason)]
        return out

    def lost(self, names: list[str], reason: str) -> None:
        """Nodes found lost: break with ``reason``; later ticks go on from the sensors."""
        self.silent = sorted(set(self.silent) | set(names))
        self.lost_reason = reason

    def reset(self, now: float) -> tuple[bool, str]:
        """/safety/reset: clear the break only when no rule fails (says which one does)."""
        if not self.supervisor.state.broken:
            return True, 'no break to clear'
        if self.last_inputs is None:
            return False, 'break kept: no sensor data yet'
        ok, text = self.supervisor.reset(self.last_inputs, now)
        if ok:
            self.announced = False
        return ok, text


class PlantStep:
    """The patient and the robot (core/plant/physics.py) as the lockstep contract runs
    them: at control tick k the plant applies the commands and the verdict stamped k (a
    break stops injection and base motion at once, and the run ends
    ``post_break_ticks`` later), then integrates to the next control tick, publishing each
    sensor sample when its latency has passed and, at every control tick, the truth, the
    markers (every 100 ms) and /clock.

    ``publish()`` and ``step()`` return what was published, as
    (publication tick, topic, stamp tick, payload): sensor samples are stamped with the
    tick they were taken at."""

    name = 'plant_simulator'

    def __init__(self, schedule: Schedule, plant: Plant, region: FeasibleRegion,
                 end_tick: int, post_break_ticks: int) -> None:
        self.schedule, self.plant, self.region = schedule, plant, region
        self.end_tick, self.post_break_ticks = end_tick, post_break_ticks
        self.marker_every = every(REGION_PERIOD_S, schedule) * schedule.period
        self.break_tick: int | None = None
        self.ended = False                  # the run's last control tick was applied

    def requirements(self, k: int) -> list[tuple[str, int]]:
        return [(TORQUE, k), (WDOT, k), (INJECTION, k), (STATUS, k)]

    def publish(self) -> list[tuple[int, str, int, Any]]:
        """What the plant publishes at its current tick."""
        p, k = self.plant, self.plant.tick
        out = []
        sensed = p.sense()
        if 'fbg' in sensed:             # (none in an FBG dropout: the schedule skips them)
            out.append((k, FBG, sensed['fbg'].tick, sensed['fbg'].values))
        if 'fluoro' in sensed:
            out.append((k, FLUORO, sensed['fluoro'].tick, sensed['fluoro'].values))
        if k % self.schedule.period == 0:
            truth = p.truth()
            out += [(k, CLOCK, k, None), (k, CONTACT_FORCE, k, (truth['F_e'], *truth['u'])),
                    (k, TIP_POSITION, k, truth['tip'])]
            if k % self.marker_every == 0:
                out.append((k, MARKERS, k, ('scene', {'plant': p, 'region': self.region,
                                                      'w': p.w})))
        return out

    def stop(self, k: int) -> bool:
        """The break (or the dead-man switch): injection and base motion stop now, the run
        ends post_break_ticks later. Returns whether it stopped only now."""
        if self.plant.stopped:
            return False
        self.plant.stop()
        self.break_tick = k
        self.end_tick = min(self.end_tick, k + self.post_break_ticks)
        return True

    def apply(self, k: int, inputs: Mapping[str, Any]) -> None:
        """The commands (held where None) and the verdict of tick k."""
        self.plant.command(tau=inputs.get(TORQUE), wdot=inputs.get(WDOT),
                           injection=inputs.get(INJECTION))
        if inputs.get(STATUS):
            self.stop(k)

    def finished(self) -> bool:
        return self.plant.tick >= self.end_tick

    def advance(self, n: int) -> list[tuple[int, str, int, Any]]:
        """Integrate n ticks (RK4, Eq. 2-28) and publish what is due then."""
        self.plant.advance(n)
        if not self.plant.finite():
            raise FloatingPointError('plant state became non-finite at t = '
                                     f'{self.plant.tick * self.schedule.h:.4f} s')
        return self.publish()

    def step(self, k: int, inputs: Mapping[str, Any]) -> list[tuple[int, str, int, Any]]:
        """Apply tick k's commands and integrate to the next control tick (nothing once
        the run has ended)."""
        self.apply(k, inputs)
        out: list[tuple[int, str, int, Any]] = []
        if self.finished():
            self.ended = True
            return out
        P = self.schedule.period
        while True:
            out += self.advance(self.plant.next_event(P))
            if self.plant.tick % P == 0:
                return out
