"""The compiled control tick (core/loop/compiled.py, tick_kernel.c) is bitwise the fused
Python loop (issue 14 item 5).

Every scenario of config/ and every case of test_fused_loop.py (noise, an FBG dropout, a
break, geometric growth, a plant mismatch) runs both ways without a sink: the trace (every float by its
bits: NaN and -0.0 included), the outcome and the state every node object holds at the
end (the plant, its generator, the controllers, the supervisor with its sensor checks and
storage watch) must be the same. A run that breaks is handed to the Python loop at the
break tick (the rare paths have one implementation); that handover is checked too, and
that the comparison sees a change of one ulp in one model constant.
"""

from __future__ import annotations

import ctypes
import dataclasses
import glob
import json
import math
import os
import random
import shutil
import struct
import subprocess
import sys
from collections import deque
from pathlib import Path

import pytest

from coil_deploy.core.loop import compiled, fused, simulation
from coil_deploy.core.params.table import load_scenario

from loop_cases import CASES, load, profiles

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted(p.name for p in (ROOT / 'config').glob('*.yaml'))


@pytest.fixture(autouse=True)
def kernel_built():
    if compiled.load() is None:
        pytest.fail(f'compiled tick unavailable: {compiled.why_not}')


def bits(x):
    """x with every float replaced by its 8 bytes (containers kept in order)."""
    if isinstance(x, float):
        return struct.pack('<d', x)
    if isinstance(x, dict):
        return tuple((bits(k), bits(v)) for k, v in x.items())
    if isinstance(x, (tuple, list, deque)):
        return tuple(bits(v) for v in x)
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return bits(dataclasses.astuple(x))
    return x


def node_state(nodes) -> dict:
    """What every node object holds (all that a later tick or a caller may read)."""
    p, sup, st = nodes.plant, nodes.supervisor, nodes.supervisor.storage
    js, bs, ss = nodes.joint_step, nodes.base_step, nodes.supervisor_step
    out = {
        'plant': (p.x, p.w, p.tick, p.tau, p.wdot, p.injection, p.stopped,
                  list(p._pending['fbg']), list(p._pending['fluoro']), p._rng.getstate()),
        'plant_growth': (p.growth.state, getattr(p.growth, '_tau_in', None)),
        'plant_step': (nodes.plant_step.ended, nodes.plant_step.break_tick,
                       nodes.plant_step.end_tick),
        'estimator': (nodes.estimator.state, getattr(nodes.estimator, '_tau_in', None),
                      nodes.growth_step.last_tick),
        'joint': (js.last_tau, js.good_bends.value, js.good_bends.refused, js.good_w.value,
                  js.good_w.refused, js.last_level, getattr(js, 'last_command', None),
                  nodes.joint.frozen),
        'base': (bs.last_wdot, bs.good_w.value, bs.good_w.refused,
                 getattr(bs, 'last_command', None)),
        'supervisor': (sup.state, ss.last_inputs, ss.announced, ss.silent),
        'streams': [(s.stamp, s.values, s.arrival, s.recent) for s in sup.streams.values()],
    }
    if st is not None:
        out['storage'] = (st.samples, st._t, st._q1, st._q2, st.grad_w, st.q_ref, st.prev,
                          st.value, st.rise, st.limit, st.t_start, st.v_min, st.injected,
                          st.s_max, st._prev_tm, st._weights)
    return out


def run_both(scenario, progress=False):
    """(fused record, compiled record): outcome, trace bits, node state bits, progress.
    Both start from the same growth profiles: their warn-once flag reset (and put back)."""
    records = []
    grown = profiles(scenario)
    flags = [(p, p._warned) for p in grown if hasattr(p, '_warned')]    # source.GrowthRatio
    for tick in (False, True):
        calls: list[float] = []
        for profile, _ in flags:
            profile._warned = False
        nodes = simulation.NodeSet(scenario, *grown)
        assert fused.shared_schedule(nodes)
        if tick:
            assert compiled.unsupported(nodes) is None, compiled.unsupported(nodes)
            outcome = compiled.run_nodes(nodes, calls.append if progress else None)
        else:
            outcome = fused.run_nodes(nodes, None, calls.append if progress else None)
        trace = {f: getattr(outcome.trace, f) for f in outcome.trace.__dataclass_fields__}
        records.append({'outcome': (outcome.completed, outcome.break_time,
                                    outcome.break_reason, outcome.ticks),
                        'trace': bits(trace), 'state': bits(node_state(nodes)),
                        'progress': calls, 'rows': len(outcome.trace.t)})
    for profile, warned in flags:
        profile._warned = warned
    return records


def differences(a: dict, b: dict) -> list[str]:
    out = []
    for key in ('outcome', 'progress'):
        if a[key] != b[key]:
            out.append(f'{key}: {a[key]} != {b[key]}')
    for field, (x, y) in zip(dict(a['trace']), zip(a['trace'], b['trace'])):
        if x != y:
            out.append(f'trace.{x[0]} differs')
    for (name, x), (_, y) in zip(a['state'], b['state']):
        if x != y:
            out.append(f'state {name} differs')
    return out


def scenario_file(tmp_path, name: str, overlay: str = ''):
    files = [ROOT / 'config' / name]
    if overlay:
        files.append(tmp_path / 'overlay.yaml')
        files[-1].write_text(overlay)
    return load_scenario(files)


@pytest.mark.parametrize('name', SCENARIOS)
def test_every_scenario_is_bitwise_the_fused_loop(tmp_path, name):
    scenario = scenario_file(tmp_path, name)
    nodes = simulation.NodeSet(scenario, *profiles(scenario))
    assert compiled.unsupported(nodes) is None, compiled.unsupported(nodes)
    want, got = run_both(scenario)
    assert not differences(want, got), differences(want, got)
    assert got['rows'] > 100
    # the run was compiled up to its end, or up to its break
    if want['outcome'][0]:
        assert compiled.last.tick is None, compiled.last.fault
    else:
        assert compiled.last.fault == 'break or failing rule'
        assert compiled.last.tick is not None


@pytest.mark.parametrize('name', list(CASES))
def test_the_fused_loop_cases_are_bitwise_the_same(tmp_path, name):
    """Noise on both sensors, an FBG dropout, a break, geometric growth, a plant on
    another mesh (as test_fused_loop.py), with progress reports."""
    want, got = run_both(load(tmp_path, name), progress=True)
    assert not differences(want, got), differences(want, got)
    assert got['progress'], 'no progress was reported'


# Paths the reference scenarios do not take: sensor latency (the plant's queues of taken
# samples), sensors slower than the control rate (held samples: the storage watch's "same
# sample" path), another control period, a plant mismatch, the base controller off.
ALL_NODES = '/**:\n  ros__parameters:\n'
VARIANTS = {
    'latency': ALL_NODES + '    scenario: {duration: 8.0}\n'
                           '    sensors: {fbg_latency: 0.005, fluoro_latency: 0.003, '
                           'fbg_noise: 0.0003, seed: 3}\n',
    'slow_sensors': ALL_NODES + '    scenario: {duration: 8.0}\n'
                                '    sensors: {fbg_rate: 250.0, fluoro_rate: 100.0}\n',
    'control_200hz': ALL_NODES + '    scenario: {duration: 8.0}\n    control: {rate: 200.0}\n',
    'mismatch_base_off': ALL_NODES + '    scenario: {duration: 8.0}\n'
                                     '    base: {enabled: false}\n'
                                     'plant_simulator:\n  ros__parameters:\n'
                                     '    model: {wall_stiffness: 8.1, coil_stiffness: 6.6}\n',
}


@pytest.mark.parametrize('name', list(VARIANTS))
def test_schedule_and_model_variants_are_bitwise_the_same(tmp_path, name):
    scenario = scenario_file(tmp_path, 'r4a_deployment.yaml', VARIANTS[name])
    want, got = run_both(scenario, progress=True)
    assert not differences(want, got), differences(want, got)
    assert got['rows'] > 100


def test_a_break_hands_the_run_to_the_python_loop_at_its_tick(tmp_path):
    """R3-B breaks (target unreachable): the kernel hands over at the break tick, and the
    Python loop's outcome is the one of a run that never compiled a tick."""
    scenario = load(tmp_path, 'r3b_break')
    want, got = run_both(scenario)
    assert not differences(want, got), differences(want, got)
    assert not got['outcome'][0] and got['outcome'][2].startswith('target_unreachable')
    h = simulation.NodeSet(scenario).h
    assert compiled.last.tick * h == pytest.approx(got['outcome'][1], abs=1e-9)


def test_a_storage_rise_break_is_handed_over_too(tmp_path):
    """A stiffer patient (k_e, k_c x1.2) with the storage watch's allowances off breaks on
    a storage rise (a rule deep in the supervisor, test_storage_rule.py): handed over at
    its tick, bitwise again."""
    scenario = scenario_file(
        tmp_path, 'r4a_deployment.yaml',
        '/**:\n  ros__parameters:\n    scenario: {duration: 3.0}\n'
        'plant_simulator:\n  ros__parameters:\n'
        '    model: {wall_stiffness: 10.8, coil_stiffness: 7.2}\n'
        'safety_supervisor:\n  ros__parameters:\n    supervisor: {storage_model_mismatch: '
        '0.0, storage_fbg_noise: 0.0, storage_window: 0.0}\n')
    want, got = run_both(scenario)
    assert not differences(want, got), differences(want, got)
    assert got['outcome'][2].startswith('storage_rise'), got['outcome']
    assert compiled.last.fault == 'break or failing rule'


def test_the_comparison_sees_one_ulp(tmp_path, monkeypatch):
    """The comparison can fail: the kernel with the joint controller's k_s one ulp off
    differs from the fused loop in the trace and in the node state."""
    scenario = load(tmp_path, 'r3a')
    pack = compiled._pack

    def off_by_one_ulp(nodes, published_now):
        s = pack(nodes, published_now)
        s.jm.k_s = math.nextafter(s.jm.k_s, math.inf)
        return s

    monkeypatch.setattr(compiled, '_pack', off_by_one_ulp)
    want, got = run_both(scenario)
    found = differences(want, got)
    assert any(d.startswith('trace.') for d in found), found
    assert any(d.startswith('state') for d in found), found


def test_geometric_growth_past_its_profile_hands_over_for_the_warning(tmp_path, caplog,
                                                                      monkeypatch):
    """GrowthRatio warns once when the injected length passes the profile's end (the
    scenario check keeps that to rounding): the kernel hands that tick to Python, which
    logs it. Here the (cached, shared) profile is made to end at 0.05 m of the 0.0575 m
    injected, for this test only."""
    import logging
    scenario = scenario_file(tmp_path, 'r4c_geometric_growth.yaml',
                             ALL_NODES + '    scenario: {duration: 12.0}\n'
                             '    operator: {injection_start: 0.5, injection_stop: 12.0}\n')
    for profile in profiles(scenario):
        if hasattr(profile, 'coil_length'):
            monkeypatch.setattr(profile, 'coil_length', 0.05)
    with caplog.at_level(logging.WARNING):
        want, got = run_both(scenario)
    assert not differences(want, got), differences(want, got)
    assert compiled.last.fault == 'Python logs', compiled.last.fault
    warned = [r for r in caplog.records if 'exceeds the' in r.getMessage()]
    assert len(warned) == 2, [r.getMessage() for r in warned]      # once in each run


def test_simulation_run_takes_the_kernel_only_without_a_sink(tmp_path):
    """simulation.run: no sink, the kernel; compiled_tick=False or a sink, the fused loop;
    a sin(phi) profile of another kind: unsupported, named."""
    scenario = load(tmp_path, 'r3a')
    compiled.last.tick, compiled.last.fault = -1, 'unset'
    simulation.run(scenario, compiled_tick=False)
    assert compiled.last.tick == -1, 'compiled_tick=False took the kernel'
    simulation.run(scenario)
    assert compiled.last.tick is None and compiled.last.fault == ''
    nodes = simulation.NodeSet(scenario)
    nodes.plant.growth.ratio = lambda s: 0.4
    why = compiled.unsupported(nodes)
    assert why and 'sin(phi) profile' in why, why


def test_the_kernel_rounds_to_12_digits_as_python():
    """The storage watch's weight cache keys on round(dt, 12); the kernel's must be the
    same floats (a different key would change which weights are reused)."""
    lib = compiled.load()
    fn = lib.tick_round12
    fn.argtypes, fn.restype = [ctypes.c_double], ctypes.c_double
    rng = random.Random(14)
    values = [0.002, 0.001, 1e-9, 5e-13, -5e-13, 0.0, -0.0, 1.5e-12, 2.5e-12, 0.1 + 0.2,
              1e20, -3.0000000000005, math.inf, -math.inf]
    values += [rng.uniform(0, 0.01) for _ in range(20000)]
    values += [round(rng.uniform(0, 0.01), 13) + rng.choice((-1, 0, 1)) * 1e-19
               for _ in range(20000)]
    values += [k * 0.001 / 20 for k in range(1, 2000)]
    for x in values:
        want, got = round(x, 12), fn(x)
        assert struct.pack('<d', want) == struct.pack('<d', got), (x, want, got)
    assert math.isnan(fn(math.nan))


# The comparison under other CPythons (pyfloat.h differs by version: sum() is compensated
# from 3.12 on, hypot() uses fma()): interpreters that can import the core's dependencies,
# found as python3.12 / python3.13 on PATH or under ~/.pyenv, or named in
# COIL_DEPLOY_OTHER_PYTHONS (os.pathsep-separated; e.g. venvs with numpy, shapely, pyyaml,
# trimesh and pytest).
OTHER = r"""
import json, sys, tempfile, pathlib
sys.path[:0] = [sys.argv[1]]
import test_compiled_loop as t
tmp = pathlib.Path(tempfile.mkdtemp())
out = {}
for name in ('r4a_deployment.yaml', 'r3b_thesis_ch3_literal.yaml'):
    out[name] = t.differences(*t.run_both(t.scenario_file(tmp, name)))
for name in ('r4a_growth_base_noise', 'r4a_fbg_dropout'):
    out[name] = t.differences(*t.run_both(t.load(tmp, name), progress=True))
print(json.dumps({'python': sys.version.split()[0], 'differences': out}))
"""


def other_pythons() -> list[str]:
    named = [p for p in os.environ.get('COIL_DEPLOY_OTHER_PYTHONS', '').split(os.pathsep) if p]
    found = []
    for minor in (12, 13):
        found += [p for p in [shutil.which(f'python3.{minor}')] + sorted(glob.glob(
            os.path.expanduser(f'~/.pyenv/versions/3.{minor}*/bin/python3'))) if p]
    usable = []
    for exe in named + found:
        probe = subprocess.run([exe, '-c', 'import numpy, shapely, yaml, trimesh, pytest'],
                               capture_output=True)
        if probe.returncode == 0 and exe not in usable:
            usable.append(exe)
    return usable


def test_other_interpreters_compute_the_same_bits():
    pythons = other_pythons()
    if not pythons:
        pytest.skip('no other CPython with numpy, shapely, pyyaml, trimesh and pytest '
                    '(COIL_DEPLOY_OTHER_PYTHONS names some)')
    env = dict(os.environ, PYTHONPATH=str(ROOT / 'src' / 'coil_deploy'))
    for exe in pythons:
        proc = subprocess.run([exe, '-c', OTHER, str(ROOT / 'test')], capture_output=True,
                              text=True, env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        assert result['python'] != sys.version.split()[0]
        assert not any(result['differences'].values()), result


def test_coil_deploy_kernel_python_turns_the_compiled_tick_off(tmp_path):
    """COIL_DEPLOY_KERNEL=python: no kernel at all; the run takes the fused Python loop and
    says why (in a fresh process: the kernels are loaded once per process)."""
    code = ('from pathlib import Path\n'
            'from coil_deploy.core.loop import compiled, simulation\n'
            'from coil_deploy.core.params.table import load_scenario\n'
            f'sc = load_scenario([Path({str(ROOT / "config" / "r3a_force_regulation.yaml")!r})'
            f', Path({str(tmp_path / "short.yaml")!r})])\n'
            'nodes = simulation.NodeSet(sc)\n'
            'print(compiled.load() is None, repr(compiled.unsupported(nodes)))\n'
            'print(simulation.run(sc).completed, compiled.last.fault == "")\n')
    (tmp_path / 'short.yaml').write_text(ALL_NODES + '    scenario: {duration: 0.5}\n')
    env = dict(os.environ, COIL_DEPLOY_KERNEL='python')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    first, second = proc.stdout.strip().splitlines()
    assert first.startswith('True') and 'COIL_DEPLOY_KERNEL=python' in first, first
    assert second == 'True True', second        # completed; compiled.last never set
