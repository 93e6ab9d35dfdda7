"""The in-process lockstep loop, fused: simulation.py's scheduler with its bookkeeping
worked out once per control tick instead of once per step and input (issue 14 item 5).

The same step objects are called in the same order with the same inputs, so every number
and every message is bitwise the reference's (test/test_fused_loop.py compares the two on
every scenario). What is saved is the generic part: each step's ``requirements(k)`` and
the per-input ``_reading`` look-up. Here the lockstep contract of core/loop/schedule.py is
evaluated once per tick (the stamps of the newest FBG and fluoroscopy samples, whether the
nodes had sensors at k and at k - P) and each step's input dict is built from it directly,
as its ``requirements`` state it (steps.py):

========== ======================================================================
operator   STATUS of k - P
growth     INJECTION, STATUS of k - P
joint      FBG, FLUORO of k (with sensors); GROWTH, STATUS of k - P
base       FLUORO of k (with sensors); STATUS of k - P; TIP_TARGET of k - P (sensors then)
supervisor FBG, FLUORO of k (with sensors); GROWTH, TORQUE, WDOT, INJECTION of k - P;
           FORCE_ESTIMATE of k - P (sensors then) as |F_e,est|
========== ======================================================================

All nodes must share the plant's schedule (they do unless a scenario gives one node other
sensor rates or latencies); otherwise simulation.run takes its reference scheduler.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

from coil_deploy.core.loop.nodes import NodeSet, Outcome, Sink, Trace
from coil_deploy.core.loop.steps import (BREAK, CONTACT_FORCE, DELTA_W, DIAGNOSTICS, FBG,
                                         FLUORO, FORCE_ESTIMATE, GROWTH, INJECTION,
                                         JOINT_TARGETS, STATUS, TIP_POSITION, TIP_TARGET,
                                         TORQUE, WDOT)

NAN2 = (math.nan, math.nan)


def shared_schedule(nodes: NodeSet) -> bool:
    """Whether every step runs on the plant's schedule (the fused loop's premise)."""
    steps = (nodes.operator_step, nodes.growth_step, nodes.joint_step, nodes.base_step,
             nodes.supervisor_step)
    return all(s.schedule == nodes.schedule for s in steps)


@dataclass
class LoopState:
    """The loop's locals at the top of a control tick: where a run handed over by the
    compiled tick (compiled.py) goes on."""

    trace: Trace
    published_now: list                     # what the plant published since tick k - P
    fbg_samples: dict                       # stamp tick -> values
    fluoro_samples: dict
    bends: Any                              # the newest FBG sample (None: none yet)
    f_e: float
    tip: tuple
    published: dict                         # the outputs of k - P
    prev_broken: bool
    prev_sensed: bool
    t0: float                               # perf_counter at the run's start


def run_nodes(nodes: NodeSet, sink: Sink | None = None,
              progress: Callable[[float], None] | None = None,
              state: LoopState | None = None) -> Outcome:
    """simulation.run_nodes, fused: the same outcome and messages, bit for bit.
    ``state``: go on from there (the nodes hold the state of that tick)."""
    plant, sup = nodes.plant, nodes.supervisor
    op_step, growth_step, joint_step, base_step, sup_step, plant_step = (
        nodes.operator_step, nodes.growth_step, nodes.joint_step, nodes.base_step,
        nodes.supervisor_step, nodes.plant_step)
    sched = nodes.schedule
    fbg_tick, fluoro_tick = sched.fbg_tick, sched.fluoro_tick
    P, h = nodes.period, nodes.h
    emit = sink.emit if sink is not None else None
    if state is None:
        state = LoopState(trace=Trace(), published_now=[], fbg_samples={}, fluoro_samples={},
                          bends=None, f_e=0.0, tip=NAN2, published={}, prev_broken=False,
                          prev_sensed=False, t0=time.perf_counter())
        if emit:
            emit(BREAK, 0, False)
        state.published_now = plant_step.publish()
    trace = state.trace
    tr_t, tr_fe, tr_fest, tr_w, tr_wdot, tr_dw, tr_tip, tr_target, tr_bends, tr_bt, \
        tr_tc = (trace.t.append, trace.f_e.append, trace.f_est.append, trace.w.append,
                 trace.wdot.append, trace.delta_w.append, trace.tip.append,
                 trace.target.append, trace.bends.append, trace.bend_targets.append,
                 trace.t_c.append)
    growth_state = plant.growth.state
    sample = sup_step.sample
    fbg_samples, fluoro_samples = state.fbg_samples, state.fluoro_samples
    bends, f_e, tip = state.bends, state.f_e, state.tip
    published = state.published             # the outputs of k - P
    prev_broken = state.prev_broken
    prev_sensed = state.prev_sensed         # the nodes had both sensors at k - P
    t0 = state.t0
    published_now = state.published_now
    while True:
        # What the plant published since the last control tick (as simulation.py)
        for k_pub, topic, stamp, payload in published_now:
            if topic == FBG:
                fbg_samples[stamp] = bends = payload
                sample(topic, stamp * h, payload, -(-k_pub // P) * P * h)
            elif topic == FLUORO:
                fluoro_samples[stamp] = payload
                sample(topic, stamp * h, payload, -(-k_pub // P) * P * h)
            elif topic == CONTACT_FORCE:
                f_e = payload[0]
            elif topic == TIP_POSITION:
                tip = payload
            if emit:
                emit(topic, stamp, payload)
        k = plant.tick
        # Schedule.sensors_at(k) and the stamps the nodes read at k, once
        kf, ko = fbg_tick(k), fluoro_tick(k)
        sensed = k >= 0 and kf is not None and ko is not None
        if sensed:
            fbg_in, w_in = fbg_samples[kf], fluoro_samples[ko][0]
        if k <= 0:                                  # Schedule.previous(k) is None
            op_in: dict[str, Any] = {}
            growth_in: dict[str, Any] = {}
            joint_in: dict[str, Any] = {FBG: fbg_in, FLUORO: w_in} if sensed else {}
            base_in: dict[str, Any] = {FLUORO: w_in} if sensed else {}
            sup_in: dict[str, Any] = {FBG: fbg_in, FLUORO: w_in} if sensed else {}
        else:
            get = published.get
            growth = get(GROWTH)
            t_c = None if growth is None else growth[0]
            op_in = {STATUS: prev_broken}
            growth_in = {INJECTION: get(INJECTION), STATUS: prev_broken}
            joint_in = {FBG: fbg_in, FLUORO: w_in} if sensed else {}
            joint_in[GROWTH] = t_c
            joint_in[STATUS] = prev_broken
            base_in = {FLUORO: w_in, STATUS: prev_broken} if sensed else \
                {STATUS: prev_broken}
            if prev_sensed:
                base_in[TIP_TARGET] = get(TIP_TARGET)
            sup_in = {FBG: fbg_in, FLUORO: w_in} if sensed else {}
            if not sup_step.silent:                    # after a lost node: sensors only
                sup_in[GROWTH] = t_c
                sup_in[TORQUE] = get(TORQUE)
                sup_in[WDOT] = get(WDOT)
                sup_in[INJECTION] = get(INJECTION)
                if prev_sensed:
                    sup_in[FORCE_ESTIMATE] = _force_magnitude(get(FORCE_ESTIMATE))
        outs = (op_step.step(k, op_in), growth_step.step(k, growth_in),
                joint_step.step(k, joint_in), base_step.step(k, base_in))
        if emit:
            for out in outs:
                for topic, payload in out.items():
                    if topic != DIAGNOSTICS:        # graph-only (as simulation.py)
                        emit(topic, k, payload)
        outputs = {**outs[0], **outs[1], **outs[2], **outs[3]}
        outputs.pop(DIAGNOSTICS, None)
        verdict = sup_step.step(k, sup_in)
        broken_now = verdict[STATUS][0]
        if emit:
            for topic, payload in verdict.items():
                emit(topic, k, payload)
        # Trace for the summary (as simulation.py)
        tr_t(k * h)
        tr_fe(f_e)
        force = outputs.get(FORCE_ESTIMATE)
        tr_fest(force[0] if force is not None else 0.0)
        tr_w(plant.w)
        wdot = outputs[WDOT]
        tr_wdot(wdot)
        tr_dw(outputs.get(DELTA_W, math.nan))
        tr_tip(tip)
        tr_target(outputs.get(TIP_TARGET, NAN2))
        tr_bends(bends if bends else NAN2)
        tr_bt(outputs.get(JOINT_TARGETS, NAN2))
        tr_tc(growth_state.t_c)
        published_now = plant_step.step(k, {TORQUE: outputs[TORQUE], WDOT: wdot,
                                            INJECTION: outputs[INJECTION],
                                            STATUS: broken_now})
        published, prev_broken, prev_sensed = outputs, broken_now, sensed
        if progress and k % (50 * P) == 0:
            progress(k / max(1, plant_step.end_tick))
        if plant_step.ended:
            break
    wall = time.perf_counter() - t0
    st = sup.state
    return Outcome(completed=plant_step.break_tick is None,
                   break_time=st.time if st.broken else None, break_reason=st.reason,
                   ticks=plant.tick, wall_time=wall, trace=trace)


def _force_magnitude(payload) -> float | None:
    """-|F_e,est| of the wrench, as simulation._reading decodes /contact/force_estimate."""
    if payload is None:
        return None
    f, ux, uy = payload
    return -math.hypot(-f * ux, -f * uy)
