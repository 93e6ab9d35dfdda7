"""The control nodes' step objects (core/loop/steps.py), without DDS.

What the graph's nodes and the in-process scheduler both run: the lockstep requirements
of a tick, and what each step does with its inputs (held, refused, broken)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from coil_deploy.core.loop.simulation import NodeSet
from coil_deploy.core.loop.steps import (BREAK, DELTA_W, DIAGNOSTICS, FBG, FLUORO,
                                         FORCE_ESTIMATE, GROWTH, INJECTION, MARKERS, REGION,
                                         STATUS, TIP_TARGET, TORQUE, WDOT)
from coil_deploy.core.params.table import load_scenario

ROOT = Path(__file__).resolve().parents[1]
R4A = ROOT / 'config' / 'r4a_deployment.yaml'


@pytest.fixture()
def nodes() -> NodeSet:
    return NodeSet(load_scenario([R4A]))


def test_requirements_of_the_first_ticks(nodes):
    P = nodes.period
    s = nodes.schedule
    assert nodes.operator_step.requirements(0) == []
    assert nodes.operator_step.requirements(P) == [(STATUS, 0)]
    assert nodes.growth_step.requirements(P) == [(INJECTION, 0), (STATUS, 0)]
    joint = dict(nodes.joint_step.requirements(5 * P))
    assert joint == {FBG: s.fbg_tick(5 * P), FLUORO: s.fluoro_tick(5 * P), GROWTH: 4 * P,
                     STATUS: 4 * P}
    base = dict(nodes.base_step.requirements(5 * P))
    assert base[FLUORO] == s.fluoro_tick(5 * P) and base[TIP_TARGET] == 4 * P


def test_operator_follows_the_schedule_and_stops_on_a_break(nodes):
    op = nodes.operator_step
    k = op.injection.start_tick
    assert op.step(k, {STATUS: False})[INJECTION] == op.injection.rate
    assert op.step(k, {STATUS: True})[INJECTION] == 0.0
    assert op.step(k - 1, {STATUS: False})[INJECTION] == 0.0


def test_growth_integrates_the_interval_since_its_last_tick(nodes):
    g, P, h = nodes.growth_step, nodes.period, nodes.h
    first = g.step(0, {})
    t_c0 = first[GROWTH][0]
    assert DIAGNOSTICS in first                              # its periodic status
    rate = 1e-3
    t_c1 = g.step(P, {INJECTION: rate, STATUS: False})[GROWTH][0]
    assert t_c1 > t_c0
    t_c2 = g.step(2 * P, {INJECTION: rate, STATUS: True})[GROWTH][0]   # broken: no coil
    assert t_c2 == t_c1
    assert math.isclose(g.growth.state.injected, rate * P * h, rel_tol=1e-12)


def test_joint_holds_the_torque_without_sensors_and_refuses_implausible_samples(nodes):
    j, P = nodes.joint_step, nodes.period
    assert j.step(0, {}) == {TORQUE: (0.0, 0.0)}
    good = j.step(P, {FBG: (0.3, 0.2), FLUORO: 0.0, GROWTH: j.t_c0, STATUS: False})
    assert set(good) >= {TORQUE, TIP_TARGET} and all(map(math.isfinite, good[TORQUE]))
    bad = j.step(2 * P, {FBG: (math.nan, 0.2), FLUORO: 0.0, GROWTH: j.t_c0, STATUS: False})
    assert bad[TORQUE] == good[TORQUE]                       # the plausible sample held
    level, _, text = bad[DIAGNOSTICS][0][:3]
    assert level == 2 and 'implausible' in text


def test_joint_publishes_target_markers_every_100_ms(nodes):
    j, P = nodes.joint_step, nodes.period
    ticks = [k for k in range(0, 200 * P, P)
             if MARKERS in j.step(k, {FBG: (0.3, 0.2), FLUORO: 0.0, GROWTH: j.t_c0})]
    period = round(0.1 / (P * nodes.h)) * P
    assert ticks == list(range(0, 200 * P, period))


def test_base_stands_still_without_sensors_and_on_a_break(nodes):
    b, P = nodes.base_step, nodes.period
    assert b.step(0, {}) == {WDOT: 0.0}
    target = nodes.joint_step.step(0, {FBG: (0.3, 0.2), FLUORO: 0.0})[TIP_TARGET]
    start = b.controller.start_time
    k = int(round((start + 1.0) / nodes.h)) // P * P           # after base.start_time
    assert b.step(k - int(round(1.5 / nodes.h)), {FLUORO: 0.003, TIP_TARGET: target,
                                                 STATUS: False})[WDOT] == 0.0
    moving = b.step(k, {FLUORO: 0.003, TIP_TARGET: target, STATUS: False})
    assert moving[WDOT] != 0.0 and math.isfinite(moving[DELTA_W])
    assert b.step(k + P, {FLUORO: 0.003, TIP_TARGET: target, STATUS: True})[WDOT] == 0.0
    assert b.step(0, {FLUORO: 0.0})[REGION]                   # C_join's vertices


def test_supervisor_holds_a_lost_nodes_newest_output_and_needs_the_sensors_only(nodes):
    sup, P = nodes.supervisor_step, nodes.period
    k = 5 * P
    required = dict(sup.requirements(k))
    assert required[TORQUE] == 4 * P and required[WDOT] == 4 * P
    # every output of the tick before is passed when present, else the newest
    assert dict(sup.held(k)) == {GROWTH: 4 * P, TORQUE: 4 * P, WDOT: 4 * P,
                                 INJECTION: 4 * P, FORCE_ESTIMATE: 4 * P}
    assert sup.held(0) == []
    sup.lost(['wdot'], 'heartbeat_lost: no wdot')
    assert set(dict(sup.requirements(k))) == {FBG, FLUORO} & set(required)
    assert dict(sup.held(k))[WDOT] == 4 * P


def test_supervisor_realtime_verdicts_use_the_samples_time_and_count_their_own_ticks(nodes):
    sup = nodes.supervisor_step
    assert sup.step_newest(0, 1.0, {FBG: (0.1, 0.1)}) == {}          # no w yet: no verdict
    inputs = {FBG: (0.1, 0.1), FLUORO: 0.0}
    first = sup.step_newest(0, 12.5, inputs)
    assert first == {STATUS: (False, '')}
    assert sup.last_inputs.t == 12.5 and sup.count == 1
    # the periodic status every diag_every-th verdict, whatever the driver's k
    given = [DIAGNOSTICS in sup.step_newest(99, 12.5 + 0.002 * i, inputs)
             for i in range(1, 2 * sup.diag_every)]
    assert [i + 2 for i, d in enumerate(given) if d] == [sup.diag_every, 2 * sup.diag_every]
    assert sup.count == 2 * sup.diag_every
    # a verdict outside a sample (a break decided by a watch) counts as one too
    sup.supervisor.force_break(12.503, 'sensor_stale: test')
    now = sup.verdict_now()
    assert now[STATUS] == (True, 'sensor_stale: test') and now[BREAK] is True
    assert sup.count == 2 * sup.diag_every + 1
