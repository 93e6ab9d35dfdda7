"""The compiled control tick (issue 14 item 5): the fused loop's tick in C, for in-process
runs without a sink (studies, ``make bench``).

tick_kernel.c computes the five node steps and the plant of each control tick with the
Python formulas in the Python order (so the numbers are bitwise the Python path's:
test/test_compiled_loop.py compares the two on every scenario). It compiles the common
path only: a tick on which anything else happens (a break, a failing rule or sensor
check, an implausible sample, a case where Python would raise) is undone and handed
back. This module then writes the kernel's state into the Python objects (``_unpack``)
and fused.run_nodes computes that tick and the rest of the run, so every rare path has
its one implementation, the Python one.

The state layout is declared once, in tick_state.h; ``_structures`` reads it into ctypes.
Supported: what ``unsupported`` does not name (it says why a run takes the Python loop).
"""

from __future__ import annotations

import ctypes
import gc
import math
import re
import subprocess
import sys
import time
from collections import deque
from pathlib import Path
from typing import Callable

import numpy as np

from coil_deploy.core.control.base import BaseCommand
from coil_deploy.core.control.joint import JointCommand
from coil_deploy.core.growth import source
from coil_deploy.core.loop import fused
from coil_deploy.core.loop.fused import NAN2, LoopState
from coil_deploy.core.loop.nodes import NodeSet, Outcome, Trace
from coil_deploy.core.loop.steps import (CONTACT_FORCE, DELTA_W, FBG, FLUORO, FORCE_ESTIMATE,
                                         GROWTH, INJECTION, JOINT_TARGETS, TIP_POSITION,
                                         TIP_TARGET, TORQUE, WDOT)
from coil_deploy.core.model.kinematics import IKResult
from coil_deploy.core.plant import kernel
from coil_deploy.core.plant.physics import Sample
from coil_deploy.core.safety.supervisor import SupervisorInputs

HERE = Path(__file__).parent
HEADER, PYFLOAT, SOURCE = HERE / 'tick_state.h', HERE / 'pyfloat.h', HERE / 'tick_kernel.c'
PLANT_SOURCE = HERE.parent / 'plant' / 'plant_kernel.c'
PYTHONS = (10, 11, 12, 13)      # the CPython minors pyfloat.h reproduces (3.x)

RUN_PAUSED, RUN_ENDED, RUN_HANDED_BACK = 0, 1, 2
FAULTS = ('none', 'break or failing rule', 'Python raises', 'capacity', 'implausible sample',
          'missing input', 'Python logs')
TOPICS = (FBG, FLUORO, CONTACT_FORCE, TIP_POSITION)      # tick_kernel.c T_FBG ...
TRACE_COLUMNS = 16
PROGRESS_TICKS = 50             # fused.py calls progress every 50 control ticks

why_not = ''                    # why the kernel is not available ('' once it loaded)
_lib = None
_tried = False


# ---- the state layout, read from tick_state.h ----
def _defines(text: str) -> dict[str, int]:
    """The header's numeric #defines (capacities)."""
    return {name: int(value) for name, value in
            re.findall(r'^#define\s+(\w+)\s+(\d+)', text, flags=re.M)}


def _structures(text: str) -> dict[str, type]:
    """ctypes structures of the header's typedef structs (double, int64_t and earlier
    structs, fixed arrays whose sizes are numbers or its #defines)."""
    defines = _defines(text)
    text = re.sub(r'/\*.*?\*/', '', text, flags=re.S)
    types: dict[str, type] = {'double': ctypes.c_double, 'int64_t': ctypes.c_int64}
    for body, name in re.findall(r'typedef struct\s*\{(.*?)\}\s*(\w+);', text, flags=re.S):
        fields = []
        for decl in filter(None, (d.strip() for d in body.split(';'))):
            ctype, rest = decl.split(None, 1)
            for item in rest.split(','):
                m = re.fullmatch(r'\s*(\w+)((?:\[\w+\])*)\s*', item)
                if m is None or ctype not in types:
                    raise ValueError(f'tick_state.h: cannot read {decl!r}')
                t = types[ctype]
                for dim in reversed(re.findall(r'\[(\w+)\]', m.group(2))):
                    t = t * (defines[dim] if dim in defines else int(dim))
                fields.append((m.group(1), t))
        types[name] = type(name, (ctypes.Structure,), {'_fields_': fields})
    return types


TickState: type = ctypes.Structure      # the layout, read by load()
CAPACITY: dict[str, int] = {}           # tick_state.h's #defines, read by load()


def load():
    """The kernel library, or None (see ``why_not``): built with the plant kernel's
    flags (core/plant/kernel.py) on first use."""
    global _lib, _tried, why_not, TickState
    if _tried:
        return _lib
    _tried = True
    if kernel.load() is None:
        why_not = f'no compiled plant kernel ({kernel.why_not})'
        return None
    if sys.version_info[0] != 3 or sys.version_info[1] not in PYTHONS:
        why_not = f'CPython 3.{sys.version_info[1]}: pyfloat.h reproduces 3.10 to 3.13 only'
        return None
    try:
        header = HEADER.read_text()
        TickState = _structures(header)['TickState']
        CAPACITY.update(_defines(header))
        lib = kernel.build('tick_kernel', [PLANT_SOURCE, SOURCE], [HEADER, PYFLOAT])
    except (OSError, ValueError, subprocess.SubprocessError) as exc:
        why_not = f'build failed: {exc}'
        return None
    lib.tick_state_size.restype = ctypes.c_int64
    if lib.tick_state_size() != ctypes.sizeof(TickState):
        why_not = 'tick_state.h read wrongly (sizes differ)'
        return None
    dp = ctypes.POINTER(ctypes.c_double)
    lib.run_ticks.argtypes = [ctypes.POINTER(TickState), ctypes.POINTER(TickState), dp,
                              ctypes.c_int64, dp, ctypes.c_int64]
    lib.run_ticks.restype = ctypes.c_int
    _lib = lib
    return lib


def _mirrored() -> list[tuple[object, str, object]]:
    """The Python code the kernel mirrors, as imported: (module or class, name, object) of
    every function and class of its modules, and of every attribute of those classes."""
    from coil_deploy.core.control import base, constraints, joint
    from coil_deploy.core.growth import rate, source
    from coil_deploy.core.loop import steps
    from coil_deploy.core.model import dynamics, kinematics
    from coil_deploy.core.plant import physics
    from coil_deploy.core.safety import sensor_checks, storage, supervisor
    code = []
    for module in (base, constraints, joint, rate, source, steps, dynamics, kinematics,
                   physics, sensor_checks, storage, supervisor, fused):
        for name, obj in vars(module).items():
            if callable(obj) and getattr(obj, '__module__', None) == module.__name__:
                code.append((module, name, obj))
                for attr, value in vars(obj).items() if isinstance(obj, type) else ():
                    code.append((obj, attr, value))
    return code


MIRRORED = _mirrored()


def replaced() -> str | None:
    """Mirrored Python code replaced since import (a monkeypatch, a fault injected into a
    controller): the kernel would not compute what that code now does."""
    for owner, name, obj in MIRRORED:
        if vars(owner).get(name) is not obj:
            where = getattr(owner, '__qualname__', None) or owner.__name__
            return f'{where}.{name} was replaced (the kernel mirrors the original)'
    return None


def unsupported(nodes: NodeSet) -> str | None:
    """Why this run cannot take the compiled tick (None: it can)."""
    if load() is None:
        return why_not
    changed = replaced()
    if changed:
        return changed
    for obj in (nodes.joint, nodes.base, nodes.supervisor, nodes.supervisor.storage,
                nodes.plant, nodes.plant.growth, nodes.estimator, nodes.operator_step,
                nodes.growth_step, nodes.joint_step, nodes.base_step, nodes.supervisor_step,
                nodes.plant_step):
        if obj is None:
            continue
        patched = [n for n in vars(obj) if callable(getattr(type(obj), n, None))]
        if patched:
            return f'{type(obj).__name__}.{patched[0]} replaced on the instance'
    plant, sup, cap = nodes.plant, nodes.supervisor, CAPACITY
    if not fused.shared_schedule(nodes):
        return 'the nodes do not share the plant schedule'
    s = nodes.schedule
    for own, sched in ((plant.fbg, s.fbg), (plant.fluoro, s.fluoro)):
        if (own.period, own.latency, own.gap) != (sched.period, sched.latency, sched.gap):
            return 'the plant samples on another schedule than the nodes read'
        if own.latency // own.period + 2 > cap['PENDING']:
            return f"a sensor latency of more than {cap['PENDING'] - 2} sample periods"
    for growth in (plant.growth, nodes.estimator):
        ratio = growth.ratio
        if not (hasattr(ratio, 'constant') or (type(ratio) is source.GrowthRatio
                                               and ratio._n <= cap['MAX_TABLE'])):
            return f'a sin(phi) profile the kernel cannot read ({type(ratio).__name__})'
    if nodes.base.method != 'bisection':
        return f'base.delta_w_method {nodes.base.method}'
    if plant.tick != 0 or sup.state.broken or nodes.supervisor_step.silent:
        return 'not a fresh run'
    for region in (nodes.region_base, nodes.region_sup):
        if len(region._wall_edges) > cap['MAX_EDGES'] or len(region._coef) > cap['MAX_COEF']:
            return f"a wall polygon of more than {cap['MAX_EDGES']} edges"
    st = sup.storage
    if st is not None and (st.window > cap['MAX_WINDOW'] or len(st.kappas) > cap['MAX_KAPPA']):
        return f"a storage window of more than {cap['MAX_WINDOW']} samples"
    return None


# ---- Python objects -> kernel state ----
def _model(dst, m) -> None:
    for name in ('q0', 'x0', 'y0', 'l', 'm', 'k', 'd', 'g', 'k_c', 'd_c', 'dl0', 'k_e',
                 'delta_max', 'xe', 'ye', 'nx', 'ny', 'q_max', 'cos_q0', 'sin_q0', 'mgl'):
        setattr(dst, name, getattr(m, name))
    dst.k_s = m.k_s
    dst.npx, dst.npy = m.n_perp


def _region(dst, region) -> None:
    dst.n_edges = len(region._wall_edges)
    for i, edge in enumerate(region._wall_edges):
        dst.edges[i][:] = edge
    dst.n_coef = len(region._coef)
    dst.coef[:dst.n_coef] = region._coef
    dst.c0x, dst.c0y = region.c0


def _growth(dst, growth, table) -> None:
    g = growth.state
    dst.t_c, dst.m_c, dst.injected, dst.r_t, dst.r_m = g.t_c, g.m_c, g.injected, g.r_t, g.r_m
    dst.has_tau_in = hasattr(growth, '_tau_in')
    dst.tau_in = getattr(growth, '_tau_in', 0.0)
    dst.rho_c = growth.rho_c
    ratio = growth.ratio
    if hasattr(ratio, 'constant'):              # constant_ratio (Table 4-1)
        dst.ratio, dst.n_table = ratio.constant, 0
    else:                                       # source.GrowthRatio (Algorithm 2)
        dst.n_table = ratio._n
        table[:ratio._n] = ratio._sin_phi
        dst.delta_l, dst.boundary_slack = ratio._delta_l, source._BOUNDARY_SLACK
        dst.warn_above = ratio.coil_length * (1.0 + source._LENGTH_SLACK)  # as __call__
        dst.warned = ratio._warned


def _noise(nodes: NodeSet) -> tuple[list[float], list[float], tuple]:
    """The plant's sensor noise drawn ahead, in the order the plant draws it (every tick
    after 0 up to the end: FBG's two values, then fluoroscopy's), with the generator's
    state before (so that the draws taken can be replayed into it)."""
    plant = nodes.plant
    state = plant._rng.getstate()
    sigmas: list[float] = []
    sensors = [(sch, n) for sch, n in ((plant.fbg, 2), (plant.fluoro, 1)) if sch.noise > 0.0]
    for k in range(1, nodes.plant_step.end_tick + 1) if sensors else ():
        for sch, n in sensors:
            if sch.takes(k):
                sigmas += [sch.noise] * n
    gauss = plant._rng.gauss
    draws = [gauss(0.0, sigma) for sigma in sigmas]
    plant._rng.setstate(state)
    return draws, sigmas, state


def _pack(nodes: NodeSet, published_now: list) -> TickState:
    s = TickState()
    plant = nodes.plant
    jstep, bstep, sstep, sup = (nodes.joint_step, nodes.base_step, nodes.supervisor_step,
                                nodes.supervisor)
    s.python_minor = sys.version_info[1]
    s.P, s.h, s.end_tick = nodes.period, nodes.h, nodes.plant_step.end_tick
    # plant
    _model(s.pm, plant.model)
    s.kp[:] = list(plant._kernel_params)
    s.x[:] = plant.x
    s.w, s.wdot, s.injection, s.tick = plant.w, plant.wdot, plant.injection, plant.tick
    s.tau[:] = plant.tau
    _growth(s.pg, plant.growth, s.ratio_table[0])
    for dst, sch, pending in ((s.sensor[0], plant.fbg, plant._pending['fbg']),
                              (s.sensor[1], plant.fluoro, plant._pending['fluoro'])):
        dst.period, dst.latency = sch.period, sch.latency
        dst.gap0, dst.gap1 = sch.gap
        dst.noisy = sch.noise > 0.0
        for i, sample in enumerate(pending):
            dst.pend_tick[i] = sample.tick
            dst.pend_v[i][:len(sample.values)] = sample.values
        dst.pend_n = len(pending)
    for i, (k_pub, topic, stamp, payload) in enumerate(
            p for p in published_now if p[1] in TOPICS):
        s.pub_kpub[i], s.pub_topic[i], s.pub_stamp[i] = k_pub, TOPICS.index(topic), stamp
        s.pub_v[i][:len(payload)] = payload
        s.pub_n = i + 1
    s.f_e = 0.0
    s.tip[:] = NAN2
    # operator and growth estimator
    op = nodes.schedule_op
    s.op_rate, s.op_start, s.op_stop = op.rate, op.start_tick, op.stop_tick
    _growth(s.eg, nodes.estimator, s.ratio_table[1])
    # joint controller
    _model(s.jm, jstep.model)
    s.j_f_star, s.j_t_c0 = nodes.joint.f_star, jstep.t_c0
    s.j_last_tau[:] = jstep.last_tau
    s.j_last_level, s.j_diag_every = jstep.last_level, jstep.diag_every
    # base controller
    base = nodes.base
    _model(s.bm, base.model)
    _region(s.br, base.region)
    s.b_beta, s.b_epsilon, s.b_start_time = base.beta, base.epsilon, base.start_time
    s.b_tolerance, s.b_enabled, s.b_last_wdot = base.tolerance, base.enabled, bstep.last_wdot
    # supervisor
    _model(s.sm, sup.model)
    _region(s.sr, sup.region)
    s.s_f_star, s.s_f_max, s.s_margin = sup.f_star, sup.f_max, sup.margin
    s.s_bend_tolerance, s.s_t_c0 = sup.bend_tolerance, sstep.t_c0
    lim = sup.limits
    s.s_max_torque, s.s_max_speed = lim.max_torque, lim.max_base_speed
    s.s_max_injection = lim.max_injection_rate
    s.s_break_on_unreachable, s.s_enforce_region = (sup.break_on_unreachable,
                                                    sup.enforce_region)
    s.s_target_was_feasible = sup.state.target_was_feasible
    for i, topic in enumerate((FBG, FLUORO)):
        stream = sup.streams.get(topic)
        if stream is None:
            continue
        dst, lim = s.stream[i], stream.limits
        dst.on, dst.n_values, dst.max_copies = True, len(lim.names), lim.max_copies
        dst.bound, dst.max_jump = lim.bound, lim.max_jump
        dst.min_interval, dst.timeout = lim.min_interval, lim.timeout
    st = sup.storage
    if st is not None:
        dst = s.storage
        dst.on, dst.window, dst.n_kappa = True, st.window, len(st.kappas)
        dst.rise_limit, dst.target_tolerance = st.rise_limit, st.target_tolerance
        dst.noise, dst.mismatch, dst.delay, dst.dk = st.noise, st.mismatch, st.delay, st.dk
        dst.kappas[:len(st.kappas)] = st.kappas
        dst.half[:len(st.kappas)] = st._half
        dst.value, dst.rise, dst.limit = st.value, st.rise, st.limit
        dst.t_start, dst.injected, dst.s_max = st.t_start, st.injected, st.s_max
        dst.v_min[:len(st.v_min)] = st.v_min
    return s


# ---- kernel state -> Python objects ----
def _trace(rows: np.ndarray) -> Trace:
    """The Trace of the kernel's rows (TRACE_COLUMNS each: tick_kernel.c writes them).
    The cyclic GC is paused meanwhile: the 50,000 tuples of a 25 s run would set off
    collections of the whole heap (tuples of floats hold no cycles)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        cols = [rows[:, i].tolist() for i in range(TRACE_COLUMNS - 1)]
        flags = rows[:, TRACE_COLUMNS - 1].astype(np.int64)

        def pairs(col: int, bit: int) -> list:
            out = list(zip(cols[col], cols[col + 1]))
            for i in np.flatnonzero(flags & bit).tolist():      # fused.NAN2 there
                out[i] = NAN2
            return out

        tr = Trace()
        tr.t, tr.f_e, tr.f_est, tr.w, tr.wdot, tr.delta_w = cols[:6]
        tr.tip = list(zip(cols[6], cols[7]))
        tr.target, tr.bends, tr.bend_targets = pairs(8, 2), pairs(10, 4), pairs(12, 8)
        tr.t_c = cols[14]
        return tr
    finally:
        if enabled:
            gc.enable()


def _set_growth(growth, src) -> None:
    g = growth.state
    g.t_c, g.m_c, g.injected, g.r_t, g.r_m = src.t_c, src.m_c, src.injected, src.r_t, src.r_m
    if src.has_tau_in:
        growth._tau_in = src.tau_in


def _unpack(s: TickState, nodes: NodeSet, rows: np.ndarray, noise: tuple,
            t0: float) -> LoopState:
    """Write the kernel's state into the nodes' objects; the fused loop's locals."""
    plant, pstep = nodes.plant, nodes.plant_step
    jstep, bstep, sstep, sup = (nodes.joint_step, nodes.base_step, nodes.supervisor_step,
                                nodes.supervisor)
    # plant
    plant.x, plant.w, plant.tick = tuple(s.x), s.w, s.tick
    plant.tau, plant.wdot, plant.injection = tuple(s.tau), s.wdot, s.injection
    _set_growth(plant.growth, s.pg)
    for i, name, n in ((0, 'fbg', 2), (1, 'fluoro', 1)):
        src, queue = s.sensor[i], plant._pending[name]
        queue.clear()
        for j in range(src.pend_n):
            slot = (src.pend_head + j) % len(src.pend_tick)
            queue.append(Sample(src.pend_tick[slot], tuple(src.pend_v[slot][:n])))
    _draws, sigmas, rng_state = noise
    plant._rng.setstate(rng_state)
    gauss = plant._rng.gauss
    for sigma in sigmas[:s.noise_used]:
        gauss(0.0, sigma)                       # the draws the kernel took
    pstep.ended = bool(s.ended)
    # growth estimator
    _set_growth(nodes.estimator, s.eg)
    nodes.growth_step.last_tick = s.last_tick if s.has_last_tick else None
    # joint controller
    jstep.last_tau = tuple(s.j_last_tau)
    jstep.last_level = s.j_last_level
    if s.j_has_bends:
        jstep.good_bends.value, jstep.good_bends.refused = tuple(s.j_bends), None
    if s.j_has_w:
        jstep.good_w.value, jstep.good_w.refused = s.j_w, None
    if s.j_has_command:
        ik = s.jc_ik
        jstep.last_command = JointCommand(
            tau=tuple(s.jc_tau), target=tuple(s.jc_target), q_star=tuple(s.jc_q_star),
            force_estimate=s.jc_fe, force_direction=tuple(s.jc_u),
            ik=IKResult(ik[0], ik[1], bool(ik[2]), bool(ik[3]), ik[4], ik[5]))
    # base controller
    bstep.last_wdot = s.b_last_wdot
    if s.b_has_w:
        bstep.good_w.value, bstep.good_w.refused = s.b_w, None
    if s.b_has_command:
        bstep.last_command = BaseCommand(s.bc_wdot, s.bc_delta_w, s.bc_iterations)
    # supervisor
    sup.state.target_was_feasible = bool(s.s_target_was_feasible)
    for i, topic in enumerate((FBG, FLUORO)):
        stream = sup.streams.get(topic)
        if stream is None:
            continue
        src, n = s.stream[i], len(stream.limits.names)
        if src.has_stamp:
            stream.stamp, stream.values = src.stamp, tuple(src.values[:n])
        if src.has_arrival:
            stream.arrival = src.arrival
        stream.recent = {(src.rec_stamp[j], tuple(src.rec_v[j][:n])): src.rec_count[j]
                         for j in range(src.rec_n)}
    st = sup.storage
    if st is not None:
        src, n = s.storage, s.storage.smp_n
        cols = [list(getattr(src, f)[:n]) for f in ('smp_t', 'smp_q1', 'smp_q2', 'smp_tc',
                                                     'smp_w')]
        st.samples = deque(zip(*cols), maxlen=st.window)
        st._t, st._q1, st._q2 = (deque(c, maxlen=st.window) for c in cols[:3])
        st.grad_w = deque((src.gw_tm[j], (src.gw_g[j][0], src.gw_g[j][1]))
                          for j in range(src.gw_n))
        st.q_ref = tuple(src.q_ref) if src.has_q_ref else None
        st.prev = (src.prev_t, tuple(src.prev_q)) if src.has_prev else None
        st.value, st.rise, st.limit = src.value, src.rise, src.limit
        st.t_start, st.injected, st.s_max = src.t_start, src.injected, src.s_max
        st.v_min = list(src.v_min[:len(st.kappas)])
        st._prev_tm = src.prev_tm if src.has_prev_tm else None
        wc = s.weights
        st._weights = {(wc.key_n[j], wc.key_dt[j]): (
            list(wc.c[j][:wc.key_n[j]]), list(wc.d[j][:wc.key_n[j]]), wc.off[j],
            tuple(wc.sums[j])) for j in range(src.wc_n)}
    if s.li_has:
        sstep.last_inputs = SupervisorInputs(
            t=s.li_t, bends=tuple(s.li_bends), w=s.li_w, t_c=s.li_t_c,
            force_estimate=s.li_force, commands=tuple(s.li_commands[:s.li_n_commands]))
    # the fused loop's locals
    published_now = []
    for i in range(s.pub_n):
        topic = TOPICS[s.pub_topic[i]]
        n = {FBG: 2, FLUORO: 1, CONTACT_FORCE: 3, TIP_POSITION: 2}[topic]
        published_now.append((s.pub_kpub[i], topic, s.pub_stamp[i], tuple(s.pub_v[i][:n])))
    samples = []
    for i, n in ((0, 2), (1, 1)):
        count = min(s.ring_n[i], len(s.ring_stamp[i]))
        samples.append({s.ring_stamp[i][j]: tuple(s.ring_v[i][j][:n]) for j in range(count)})
    published: dict = {}
    if s.has_growth:
        published[GROWTH] = tuple(s.out_growth)
    if s.has_injection:
        published[INJECTION] = s.out_injection
    if s.has_torque:
        published[TORQUE] = tuple(s.out_torque)
    if s.has_tip_target:
        published[TIP_TARGET] = tuple(s.out_tip_target)
    if s.has_joint_targets:
        published[JOINT_TARGETS] = tuple(s.out_joint_targets)
    if s.has_force:
        published[FORCE_ESTIMATE] = tuple(s.out_force)
    if s.has_wdot:
        published[WDOT] = s.out_wdot
    if s.has_delta_w:
        published[DELTA_W] = s.out_delta_w
    return LoopState(trace=_trace(rows), published_now=published_now,
                     fbg_samples=samples[0], fluoro_samples=samples[1],
                     bends=tuple(s.bends) if s.has_bends else None, f_e=s.f_e,
                     tip=NAN2 if math.isnan(s.tip[0]) else tuple(s.tip),
                     published=published, prev_broken=False,
                     prev_sensed=bool(s.prev_sensed), t0=t0)


class Handover:
    """Where and why this process's last compiled run handed over (tick None: it ran
    compiled to its end); what tests and a curious user look at."""

    tick: int | None = None
    fault: str = ''


last = Handover()


def run_nodes(nodes: NodeSet, progress: Callable[[float], None] | None = None) -> Outcome:
    """fused.run_nodes without a sink, its ticks compiled: the same outcome and trace,
    bit for bit. The caller checks ``unsupported(nodes)`` first."""
    lib = load()
    t0 = time.perf_counter()
    published_now = nodes.plant_step.publish()          # tick 0, as fused.py
    s = _pack(nodes, published_now)
    snapshot = TickState()
    noise = _noise(nodes)
    draws = (ctypes.c_double * max(1, len(noise[0])))(*noise[0])
    P = nodes.period
    every = PROGRESS_TICKS * P
    s.progress_every = every if progress else 0
    cap = nodes.plant_step.end_tick // P + 2
    rows = np.zeros((cap, TRACE_COLUMNS))
    trace = rows.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    end = max(1, nodes.plant_step.end_tick)
    while True:
        code = lib.run_ticks(ctypes.byref(s), ctypes.byref(snapshot), draws, len(noise[0]),
                             trace, cap)
        if code != RUN_PAUSED:
            break
        progress(s.last_k / end)
    if code == RUN_ENDED and progress and s.last_k % every == 0:
        progress(s.last_k / end)
    state = _unpack(s, nodes, rows[:s.trace_n], noise, t0)
    last.tick, last.fault = (None, '') if code == RUN_ENDED else (s.tick, FAULTS[s.fault])
    if code == RUN_HANDED_BACK:
        return fused.run_nodes(nodes, None, progress, state)
    st = nodes.supervisor.state
    return Outcome(completed=nodes.plant_step.break_tick is None,
                   break_time=st.time if st.broken else None, break_reason=st.reason,
                   ticks=nodes.plant.tick, wall_time=time.perf_counter() - t0,
                   trace=state.trace)
