"""The node set of the in-process loop (one core per node, each built from its node's view
of the scenario, as the nodes build theirs) and what a run returns (trace, outcome).

Shared by the two drivers of core/loop: simulation.py's reference scheduler and the
fused loop of fused.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from coil_deploy.core.control.base import base_controller_from_values
from coil_deploy.core.control.constraints import feasible_region
from coil_deploy.core.control.joint import JointController
from coil_deploy.core.growth.rate import CoilGrowth, InjectionSchedule, growth_from_values
from coil_deploy.core.growth.source import max_growth_rate
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import (BaseStep, GrowthStep, JointStep, OperatorStep,
                                         PlantStep, SupervisorStep)
from coil_deploy.core.model.catheter import Model, model_from_values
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
        self.region_base = feasible_region(self.models['base_controller'],
                                          pb.base.centre_line_cuts)
        # beta* from the base controller's own view of the growth (as its node does)
        max_rate = max_growth_rate(bv, base_profile or growth_profile)
        self.base = base_controller_from_values(bv, self.models['base_controller'],
                                                self.region_base, max_rate)
        sv = views['safety_supervisor']
        self.region_sup = feasible_region(self.models['safety_supervisor'],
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
