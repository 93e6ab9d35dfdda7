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
from typing import Any, Callable, Protocol

from coil_deploy.core.control.base import base_controller_from_values
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.growth.rate import CoilGrowth, InjectionSchedule, growth_from_values
from coil_deploy.core.control.joint import JointController
from coil_deploy.core.model.catheter import Model, model_from_values
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import (BREAK, CONTACT_FORCE, TIP_POSITION, PlantStep, BaseStep, FBG, FLUORO, GROWTH, GrowthStep, INJECTION,
                                         JointStep, OperatorStep, SupervisorStep, STATUS,
                                         TIP_TARGET, DIAGNOSTICS,
                                         FORCE_ESTIMATE, JOINT_TARGETS, TORQUE, WDOT,
                                         DELTA_W)
from coil_deploy.core.growth.source import max_growth_rate
from coil_deploy.core.params.table import NODE_NAMES, Scenario, scenario_for_node
from coil_deploy.core.params.views import params
from coil_deploy.core.plant.physics import Plant, plant_from_values
from coil_deploy.core.safety.supervisor import supervisor_from_values


class Sink(Protocol):
    """Receives every sample the graph would publish (topic, tick, payload): the payloads
    of core/loop/steps.py, encoded by bag/encoders.py."""

    def emit(self, topic: str, tick: int, payload: Any) -> None: ...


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
        views = {n: scenario_for_node(scenario, n) for n in NODE_NAMES}
        typed = {n: params(v) for n, v in views.items()}
        pp, pj, pb, ps = (typed[n] for n in ('plant_simulator', 'joint_controller',
                                             'base_controller', 'safety_supervisor'))
        self.values = views['plant_simulator']
        self.models: dict[str, Model] = {n: model_from_values(v) for n, v in views.items()}
        pv = views['plant_simulator']
        self.h = pp.sim.time_step
        self.period = int(round(1.0 / (pp.control.rate * self.h)))
        self.duration_ticks = int(round(pp.scenario.duration / self.h))
        self.post_break_ticks = int(round(pp.sim.post_break_duration / self.h))
        self.plant: Plant = plant_from_values(
            pv, self.models['plant_simulator'],
            growth_from_values(pv, plant_profile or growth_profile))
        gv = views['growth_estimator']
        self.estimator: CoilGrowth = growth_from_values(gv, growth_profile)
        self.schedule_op = InjectionSchedule.from_values(views['operator_console'])
        self.joint = JointController(self.models['joint_controller'], pj.force.target)
        bv = views['base_controller']
        self.region_base = FeasibleRegion(self.models['base_controller'],
                                          pb.base.centre_line_cuts)
        # beta* from the base controller's own view of the growth (as its node does)
        max_rate = max_growth_rate(bv, base_profile or growth_profile)
        self.base = base_controller_from_values(bv, self.models['base_controller'],
                                                self.region_base, max_rate)
        sv = views['safety_supervisor']
        self.region_sup = FeasibleRegion(self.models['safety_supervisor'],
                                         ps.base.centre_line_cuts)
        self.supervisor = supervisor_from_values(sv, self.models['safety_supervisor'],
                                                 self.region_sup)
        self.views = views
        # The control nodes' step objects, each built from its own node's view, as the
        # nodes build them (ros/nodes/*.py)
        sched = {n: Schedule.from_values(views[n]) for n in views}
        self.schedule = sched['plant_simulator']
        self.operator_step = OperatorStep(sched['operator_console'], self.schedule_op)
        self.growth_step = GrowthStep(sched['growth_estimator'], self.estimator)
        self.joint_step = JointStep(sched['joint_controller'], self.models['joint_controller'],
                                    self.joint, pj.growth.initial_helix_length)
        self.base_step = BaseStep(sched['base_controller'], self.region_base, self.base)
        self.plant_step = PlantStep(sched['plant_simulator'], self.plant, self.region_base,
                                    self.duration_ticks, self.post_break_ticks)
        self.supervisor_step = SupervisorStep(sched['safety_supervisor'], self.supervisor,
                                              ps.growth.initial_helix_length)


def run(scenario: Scenario, sink: Sink | None = None,
        progress: Callable[[float], None] | None = None,
        growth_profile: Callable[[float], float] | None = None,
        plant_profile: Callable[[float], float] | None = None,
        base_profile: Callable[[float], float] | None = None) -> Outcome:
    """Run the scenario to its end (or a break plus ``sim.post_break_duration``).

    The profiles are sin(phi)(s) of geometric growth for the estimator, the plant and the
    base controller (each node's own view; None: constant growth)."""
    nodes = NodeSet(scenario, growth_profile, plant_profile, base_profile)
    plant, sup, sup_step = nodes.plant, nodes.supervisor, nodes.supervisor_step
    plant_step = nodes.plant_step
    steps = (nodes.operator_step, nodes.growth_step, nodes.joint_step, nodes.base_step)
    P, h = nodes.period, nodes.h
    emit = sink.emit if sink is not None else None
    trace = Trace()

    sensors: dict[str, dict[int, Any]] = {FBG: {}, FLUORO: {}}     # stamp tick -> values
    last: dict[str, Any] = {FBG: None, FLUORO: None}
    f_e, tip = 0.0, (math.nan, math.nan)
    # The previous control tick's outputs of every node (what a node reads at tick k)
    published: dict[str, Any] = {}
    prev_broken = False
    t0 = time.perf_counter()
    if emit:
        emit(BREAK, 0, False)
    published_now = plant_step.publish()            # tick 0
    while True:
        # What the plant published since the last control tick: the supervisor checks
        # every sample on arrival (its node does the same); a break decided then is
        # stamped with the next control tick, whose verdict carries it.
        for k_pub, topic, stamp, payload in published_now:
            if topic in sensors:
                sensors[topic][stamp] = payload
                last[topic] = payload
                sup_step.sample(topic, stamp * h, payload, -(-k_pub // P) * P * h)
            elif topic == CONTACT_FORCE:
                f_e = payload[0]
            elif topic == TIP_POSITION:
                tip = payload
            if emit:
                emit(topic, stamp, payload)
        k = plant.tick
        t = k * h
        # Every control node computes tick k from the inputs it requires (steps.py)
        outputs: dict[str, Any] = {}
        for step in steps:
            out = step.step(k, {topic: _reading(topic, tick, sensors, published,
                                                prev_broken)
                                for topic, tick in step.requirements(k)})
            if emit:
                for topic, payload in out.items():
                    # node diagnostics are graph-only (the in-process bag carries the
                    # supervisor's, as it always has)
                    if topic != DIAGNOSTICS:
                        emit(topic, k, payload)
            outputs.update((topic, payload) for topic, payload in out.items()
                           if topic != DIAGNOSTICS)
        # The supervisor on the sensors of k and the node outputs of k - P
        verdict = sup_step.step(k, {topic: _reading(topic, tick, sensors, published,
                                                    prev_broken)
                                    for topic, tick in sup_step.requirements(k)})
        broken_now = verdict[STATUS][0]
        bends = last[FBG]
        if emit:
            for topic, payload in verdict.items():
                emit(topic, k, payload)
        # Trace for the summary
        commanded = FORCE_ESTIMATE in outputs        # the joint controller had sensors
        trace.t.append(t)
        trace.f_e.append(f_e)
        trace.f_est.append(outputs[FORCE_ESTIMATE][0] if commanded else 0.0)
        trace.w.append(plant.w)
        trace.wdot.append(outputs[WDOT])
        trace.delta_w.append(outputs.get(DELTA_W, math.nan))
        trace.tip.append(tip)
        trace.target.append(outputs.get(TIP_TARGET, (math.nan, math.nan)))
        trace.bends.append(bends if bends else (math.nan, math.nan))
        trace.bend_targets.append(outputs.get(JOINT_TARGETS, (math.nan, math.nan)))
        trace.t_c.append(plant.growth.state.t_c)
        # The plant applies the commands and the verdict of tick k, integrates to k + P
        published_now = plant_step.step(k, {TORQUE: outputs[TORQUE], WDOT: outputs[WDOT],
                                            INJECTION: outputs[INJECTION],
                                            STATUS: broken_now})
        published, prev_broken = outputs, broken_now
        if progress and k % (50 * P) == 0:
            progress(k / max(1, plant_step.end_tick))
        if plant_step.ended:
            break
    k = plant.tick
    wall = time.perf_counter() - t0
    st = sup.state
    return Outcome(completed=plant_step.break_tick is None, break_time=st.time if st.broken else None,
                   break_reason=st.reason, ticks=k, wall_time=wall, trace=trace)


def _reading(topic: str, tick: int, sensors: dict, published: dict, broken: bool) -> Any:
    """What a node reads of ``topic`` at stamp ``tick``: a sensor sample, the verdict, or
    the previous control tick's output (as its carrier in ros/ decodes it)."""
    if topic in sensors:
        values = sensors[topic][tick]
        return values if topic == FBG else values[0]
    if topic == STATUS:
        return broken
    payload = published.get(topic)
    if payload is None:
        return None
    if topic == FORCE_ESTIMATE:       # |F_e,est| of the wrench, as the supervisor decodes it
        f, ux, uy = payload
        return -math.hypot(-f * ux, -f * uy)
    return payload[0] if topic == GROWTH else payload
