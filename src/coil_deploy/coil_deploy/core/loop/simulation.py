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
from typing import Any, Callable

from coil_deploy.core.loop import compiled, fused
from coil_deploy.core.loop.nodes import NodeSet, Outcome, Sink, Trace
from coil_deploy.core.loop.steps import (BREAK, CONTACT_FORCE, DELTA_W, DIAGNOSTICS, FBG,
                                         FLUORO, FORCE_ESTIMATE, GROWTH, INJECTION,
                                         JOINT_TARGETS, STATUS, TIP_POSITION, TIP_TARGET,
                                         TORQUE, WDOT)
from coil_deploy.core.params.table import Scenario

__all__ = ['NodeSet', 'Outcome', 'Sink', 'Trace', 'run', 'run_nodes']


def run(scenario: Scenario, sink: Sink | None = None,
        progress: Callable[[float], None] | None = None,
        growth_profile: Callable[[float], float] | None = None,
        plant_profile: Callable[[float], float] | None = None,
        base_profile: Callable[[float], float] | None = None,
        reference: bool = False, compiled_tick: bool = True) -> Outcome:
    """Run the scenario to its end (or a break plus ``sim.post_break_duration``).

    The profiles are sin(phi)(s) of geometric growth for the estimator, the plant and the
    base controller (each node's own view; None: constant growth). The loop is the fused
    one of core/loop/fused.py (bitwise the same, faster); ``reference``: this module's
    generic scheduler, which it is tested against. Without a sink the ticks are
    compiled where compiled.unsupported allows (bitwise the same again; ``compiled_tick``
    False: the fused Python loop)."""
    nodes = NodeSet(scenario, growth_profile, plant_profile, base_profile)
    if reference or not fused.shared_schedule(nodes):
        return run_nodes(nodes, sink, progress)
    if sink is None and compiled_tick and compiled.unsupported(nodes) is None:
        return compiled.run_nodes(nodes, progress)
    return fused.run_nodes(nodes, sink, progress)


def run_nodes(nodes: NodeSet, sink: Sink | None = None,
              progress: Callable[[float], None] | None = None) -> Outcome:
    """The reference scheduler: each step's requirements(k) looked up one by one."""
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
