"""In-process closed loop: plant, operator, growth estimator, both controllers, supervisor.

The data flow per control tick k (every P = 1 / (rate h) physics ticks) is the lockstep
contract of the node graph, so that both give the same numbers:

* the plant publishes the sensor samples due at k (taken at k - latency) and its truth;
* every node computes at k from the plant's sensors of tick k and from the other nodes'
  outputs of the previous control tick k - P (initial values at k = 0); this
  one-period delay on node-to-node edges lets all nodes run in parallel in the graph;
* the plant applies the commands stamped k (torque, wdot, injection) and the
  supervisor's status of k (a break stops injection and base motion at once), then
  integrates P ticks.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol

from coil_deploy.core.base_controller import BaseCommand, base_controller_from_values
from coil_deploy.core.constraints import FeasibleRegion
from coil_deploy.core.growth import CoilGrowth, InjectionSchedule, growth_from_values
from coil_deploy.core.joint_controller import JointCommand, JointController
from coil_deploy.core.model import Model, model_from_values
from coil_deploy.core.params import Scenario, scenario_for_node
from coil_deploy.core.plant import Plant, plant_from_values
from coil_deploy.core.supervisor import SupervisorInputs, supervisor_from_values


class Sink(Protocol):
    """Receives every sample the graph would publish (topic key, tick, payload)."""

    def emit(self, key: str, tick: int, payload: Any) -> None: ...


REGION_PERIOD_S = 0.1      # C_join polygon and markers: 10 Hz (they change slowly)
DIAGNOSTICS_PERIOD_S = 1.0


@dataclass
class Trace:
    """Time series kept for the summary (one entry per control tick)."""

    t: list = field(default_factory=list)
    f_e: list = field(default_factory=list)
    f_est: list = field(default_factory=list)
    w: list = field(default_factory=list)
    wdot: list = field(default_factory=list)
    delta_w: list = field(default_factory=list)
    tip: list = field(default_factory=list)
    target: list = field(default_factory=list)
    bends: list = field(default_factory=list)
    bend_targets: list = field(default_factory=list)
    t_c: list = field(default_factory=list)
    sigma_min: list = field(default_factory=list)


@dataclass
class Outcome:
    completed: bool
    break_time: float | None
    break_reason: str
    ticks: int
    wall_time: float
    trace: Trace


class NodeSet:
    """The five node cores and the operator, built from one scenario (one per node view)."""

    def __init__(self, scenario: Scenario, growth_profile: Callable[[float], float] | None = None,
                 plant_profile: Callable[[float], float] | None = None,
                 base_profile: Callable[[float], float] | None = None) -> None:
        views = {n: scenario_for_node(scenario, n) for n in (
            'plant_simulator', 'joint_controller', 'base_controller', 'growth_estimator',
            'safety_supervisor', 'operator_console')}
        self.values = views['plant_simulator']
        self.models: dict[str, Model] = {n: model_from_values(v) for n, v in views.items()}
        pv = views['plant_simulator']
        self.h = pv['sim.time_step']
        self.period = int(round(1.0 / (pv['control.rate'] * self.h)))
        self.duration_ticks = int(round(pv['scenario.duration'] / self.h))
        self.post_break_ticks = int(round(pv['sim.post_break_duration'] / self.h))
        self.plant: Plant = plant_from_values(
            pv, self.models['plant_simulator'],
            growth_from_values(pv, plant_profile or growth_profile))
        gv = views['growth_estimator']
        self.estimator: CoilGrowth = growth_from_values(gv, growth_profile)
        self.schedule = InjectionSchedule.from_values(views['operator_console'])
        jv = views['joint_controller']
        self.joint = JointController(self.models['joint_controller'], jv['force.target'])
        bv = views['base_controller']
        self.region_base = FeasibleRegion(self.models['base_controller'],
                                          bv['base.centre_line_cuts'])
        # beta* from the base controller's own view of the growth (as its node does)
        max_rate = max_growth_rate(bv, base_profile or growth_profile)
        self.base = base_controller_from_values(bv, self.models['base_controller'],
                                                self.region_base, max_rate)
        sv = views['safety_supervisor']
        self.region_sup = FeasibleRegion(self.models['safety_supervisor'],
                                         sv['base.centre_line_cuts'])
        self.supervisor = supervisor_from_values(sv, self.models['safety_supervisor'],
                                                 self.region_sup)
        self.views = views


def max_growth_rate(values: Mapping[str, Any], profile: Callable[[float], float] | None
                    ) -> float:
    """max_t r_t for beta* (Eq. 4-34): the injection rate times the largest sin(phi)."""
    tau = values['operator.injection_rate']
    if values['growth.source'] == 'geometric' and profile is not None:
        return tau * float(getattr(profile, 'max_ratio', 1.0))
    return tau * values['growth.rate_ratio']


def run(scenario: Scenario, sink: Sink | None = None,
        progress: Callable[[float], None] | None = None,
        growth_profile: Callable[[float], float] | None = None,
        plant_profile: Callable[[float], float] | None = None,
        base_profile: Callable[[float], float] | None = None) -> Outcome:
    """Run the scenario to its end (or a break plus ``sim.post_break_duration``).

    The profiles are sin(phi)(s) of geometric growth for the estimator, the plant and the
    base controller (each node's own view; None: constant growth)."""
    nodes = NodeSet(scenario, growth_profile, plant_profile, base_profile)
    plant, est, joint, base, sup = (nodes.plant, nodes.estimator, nodes.joint, nodes.base,
                                    nodes.supervisor)
    model = nodes.models['joint_controller']
    P, h = nodes.period, nodes.h
    emit = sink.emit if sink is not None else None
    trace = Trace()
    region_every = max(1, int(round(REGION_PERIOD_S / (P * h)))) * P
    diag_every = max(1, int(round(DIAGNOSTICS_PERIOD_S / (P * h)))) * P

    last_fbg = last_fluoro = None
    # Previous control tick's node outputs (initial values before the first tick)
    prev_growth = (est.state.t_c, est.state.m_c, 0.0, 0.0)
    prev_joint: JointCommand | None = None
    prev_injection = 0.0
    prev_broken = False
    prev_commands: tuple[float, ...] = ()
    end_tick = nodes.duration_ticks
    break_tick = None
    t0 = time.perf_counter()
    if emit:
        emit('break', 0, False)
    k = 0
    while True:
        sensed = plant.sense()
        # The supervisor checks every sample on arrival (its node does the same); a break
        # decided here is stamped with the next control tick, whose verdict carries it.
        t_next = -(-k // P) * P * h
        if 'fbg' in sensed:
            last_fbg = sensed['fbg']
            sup.sensor_sample('/fbg/joint_states', last_fbg.tick * h, last_fbg.values, t_next)
            if emit:
                emit('fbg', last_fbg.tick, last_fbg.values)
        if 'fluoro' in sensed:
            last_fluoro = sensed['fluoro']
            sup.sensor_sample('/fluoro/base_displacement', last_fluoro.tick * h,
                              last_fluoro.values, t_next)
            if emit:
                emit('fluoro', last_fluoro.tick, last_fluoro.values)
        if k % P == 0:
            t = k * h
            truth = plant.truth()
            if emit:
                emit('clock', k, None)
                emit('truth', k, truth)
            # Operator console: the schedule, nothing once it has seen the break
            injection = 0.0 if prev_broken else nodes.schedule.rate_at(k)
            # Growth estimator: integrate the previous interval's injection (Eq. 2-34)
            if k > 0:
                est.set_rate(0.0 if prev_broken else prev_injection)
                est.advance(P * h)
            gs = est.state
            growth = (gs.t_c, gs.m_c, gs.r_t, gs.r_m)
            # Sensors as the controllers see them (None until the first sample arrives)
            bends = last_fbg.values if last_fbg else None
            w_meas = last_fluoro.values[0] if last_fluoro else None
            t_c_ctrl = prev_growth[0]
            sensors = bends is not None and w_meas is not None
            if sensors:
                q1 = model.q0 + bends[0]
                jc = joint.update(q1, q1 + bends[1], w_meas, t_c_ctrl, prev_broken)
                bc = base.update(t, w_meas, prev_joint.target if prev_joint else None,
                                 prev_broken)
                sin = SupervisorInputs(t=t, bends=bends, w=w_meas, t_c=t_c_ctrl,
                                       force_estimate=prev_joint.force_estimate
                                       if prev_joint else 0.0, commands=prev_commands)
                sup.stale(t, t)                  # sim time: the newest sample's stamp
                status = sup.update(sin)
            else:
                jc, bc, status = prev_joint, BaseCommand(0.0, math.nan, 0), sup.state
            broken_now = status.broken
            if emit:
                emit('injection', k, injection)
                emit('growth', k, growth)
                if sensors:
                    emit('joint', k, jc)
                else:
                    emit('torque', k, plant.tau)      # no sample yet: hold (zero) torque
                emit('base', k, bc)
                emit('status', k, status)
                if broken_now and not prev_broken:
                    emit('break', k, True)
                if k % region_every == 0:
                    emit('markers', k, {'plant': plant, 'region': nodes.region_base,
                                        'w': plant.w})
                    if sensors:
                        emit('region', k, (nodes.region_base, w_meas))
                        emit('target_markers', k, jc.target)
                if k % diag_every == 0 or (broken_now and not prev_broken):
                    emit('diagnostics', k, status)
            # Trace for the summary
            trace.t.append(t)
            trace.f_e.append(truth['F_e'])
            trace.f_est.append(jc.force_estimate if jc else 0.0)
            trace.w.append(plant.w)
            trace.wdot.append(bc.wdot)
            trace.delta_w.append(bc.delta_w)
            trace.tip.append(truth['tip'])
            trace.target.append(jc.target if jc else (math.nan, math.nan))
            trace.bends.append(bends if bends else (math.nan, math.nan))
            trace.bend_targets.append((jc.q_star[0] - model.q0, jc.q_star[1] - jc.q_star[0])
                                      if jc else (math.nan, math.nan))
            trace.t_c.append(plant.growth.state.t_c)
            # Plant applies the commands of tick k and the status of tick k
            if jc is not None:
                plant.command(tau=jc.tau)
            plant.command(wdot=bc.wdot, injection=injection)
            if broken_now and not plant.stopped:
                plant.stop()
                break_tick = k
                end_tick = min(end_tick, k + nodes.post_break_ticks)
            prev_growth, prev_joint, prev_injection = growth, jc, injection
            prev_broken = broken_now
            prev_commands = (tuple(jc.tau) if jc else ()) + (bc.wdot, injection)
            if progress and k % (50 * P) == 0:
                progress(k / max(1, end_tick))
            if k >= end_tick:
                break
        n = plant.next_event(P)
        plant.advance(n)
        k += n
        if not plant.finite():
            raise FloatingPointError(f'plant state became non-finite at t = {k * h:.4f} s')
    wall = time.perf_counter() - t0
    st = sup.state
    return Outcome(completed=break_tick is None, break_time=st.time if st.broken else None,
                   break_reason=st.reason, ticks=k, wall_time=wall, trace=trace)
