"""The fused in-process loop (core/loop/fused.py) is bitwise the reference scheduler.

simulation.run takes the fused loop; simulation.run(reference=True) the generic scheduler
that looks each step's requirements up one by one. Both runs of a scenario must give the
same messages (the wire bytes the bag would carry, in the same order), the same trace (as
pickled floats: NaN and -0.0 included) and the same outcome. The scenarios cover the
paths the loop branches on: start-up without sensors, growth and base motion, FBG noise,
an FBG dropout, a break, geometric growth and a plant mismatch. The last tests show the
comparison is not blind: a loop that reads a sensor sample one control tick stale fails
it.
"""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import pytest

from coil_deploy.bag.writer import TYPESTORE, SimulationSink
from coil_deploy.contract.topics import BY_NAME
from coil_deploy.core.growth.source import growth_profiles, profile_for_node
from coil_deploy.core.loop import fused, simulation
from coil_deploy.core.params.table import load_scenario, scenario_for_node

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
ALL = '/**:\n  ros__parameters:\n'

# name: (scenario file, overlay); short runs that still reach every path named
CASES = {
    'r4a_growth_base_noise': ('r4a_deployment.yaml', ALL +
                              '    scenario: {duration: 6.0}\n'
                              '    operator: {injection_start: 1.0, injection_stop: 4.0}\n'
                              '    base: {start_time: 1.0}\n'
                              '    sensors: {fbg_noise: 0.0005, fluoro_noise: 0.00001, '
                              'seed: 7}\n'),
    'r4a_fbg_dropout': ('r4a_deployment.yaml', ALL +
                        '    scenario: {duration: 3.0}\n'
                        '    faults: {fbg_dropout_start: 1.0, fbg_dropout_duration: 0.05}\n'),
    'r3a': ('r3a_force_regulation.yaml', ALL + '    scenario: {duration: 2.0}\n'),
    'r3b_break': ('r3b_thesis_ch3_literal.yaml', ''),
    'r4c_geometric': ('r4c_geometric_growth.yaml', ALL + '    scenario: {duration: 2.0}\n'),
    'r4c_mismatch': ('r4c_mismatch_plant_cylinder.yaml',
                     ALL + '    scenario: {duration: 2.0}\n'),
}


class MemoryBag:
    """The BagWriter calls SimulationSink makes, kept in memory: (topic, log ns, bytes)."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, int, bytes]] = []

    def write(self, topic: str, log_ns: int, data: bytes) -> None:
        self.messages.append((topic, log_ns, bytes(data)))

    def write_msg(self, topic: str, log_ns: int, msg) -> None:
        self.write(topic, log_ns, bytes(TYPESTORE.serialize_cdr(msg, BY_NAME[topic].type)))


def load(tmp_path, name):
    base, overlay = CASES[name]
    files = [CONFIG / base]
    if overlay:
        files.append(tmp_path / f'{name}.yaml')
        files[-1].write_text(overlay)
    return load_scenario(files)


def profiles(scenario):
    """The growth profiles as app/simulate.py passes them (estimator, plant, base)."""
    estimator, plant = growth_profiles(scenario)
    base = profile_for_node(scenario_for_node(scenario, 'base_controller'), 'base_controller')
    return estimator, plant, base


def record(scenario, loop) -> dict:
    """Everything a run gives: messages, trace, outcome (less its wall time)."""
    bag = MemoryBag()
    v = scenario.values
    outcome = loop(SimulationSink(bag, v['sim.time_step'], v['model.base_angle']))
    trace = {f: getattr(outcome.trace, f) for f in outcome.trace.__dataclass_fields__}
    return {'messages': bag.messages, 'trace': pickle.dumps(trace, protocol=4),
            'outcome': (outcome.completed, outcome.break_time, outcome.break_reason,
                        outcome.ticks)}


def reference(scenario) -> dict:
    return record(scenario, lambda sink: simulation.run(scenario, sink, None,
                                                        *profiles(scenario), reference=True))


def differences(a: dict, b: dict) -> list[str]:
    """What differs between two records (empty: bitwise the same)."""
    out = [key for key in ('trace', 'outcome') if a[key] != b[key]]
    ma, mb = a['messages'], b['messages']
    if len(ma) != len(mb):
        out.append(f'message count {len(ma)} != {len(mb)}')
    for i, (x, y) in enumerate(zip(ma, mb)):
        if x != y:
            out.append(f'message {i}: {x[0]} at {x[1]} ns != {y[0]} at {y[1]} ns')
            break
    return out


@pytest.mark.parametrize('name', list(CASES))
def test_fused_loop_equals_the_reference_scheduler(tmp_path, name):
    scenario = load(tmp_path, name)
    nodes = simulation.NodeSet(scenario, *profiles(scenario))
    assert fused.shared_schedule(nodes), 'the fused loop would not be taken'
    want = reference(scenario)
    got = record(scenario, lambda sink: simulation.run(scenario, sink, None,
                                                       *profiles(scenario)))
    assert not differences(want, got), differences(want, got)
    assert len(got['messages']) > 100
    if name == 'r3b_break':
        assert not got['outcome'][0], 'the break case did not break'


def test_fused_loop_equals_the_reference_without_a_sink(tmp_path):
    """The study path (no messages): the same trace and outcome."""
    scenario = load(tmp_path, 'r4a_growth_base_noise')
    a = simulation.run(scenario, reference=True)
    b = simulation.run(scenario)
    assert pickle.dumps(a.trace, protocol=4) == pickle.dumps(b.trace, protocol=4)
    assert (a.completed, a.break_time, a.break_reason, a.ticks) == \
        (b.completed, b.break_time, b.break_reason, b.ticks)


def test_a_loop_reading_a_stale_sample_fails_the_comparison(tmp_path):
    """The comparison can fail: the fused loop on a schedule whose FBG samples are read
    one control tick late (the steps keep theirs) differs from the reference."""
    scenario = load(tmp_path, 'r3a')
    want = reference(scenario)
    nodes = simulation.NodeSet(scenario)
    s = nodes.schedule
    nodes.schedule = dataclasses.replace(
        s, fbg=dataclasses.replace(s.fbg, latency=s.fbg.latency + s.period))
    got = record(scenario, lambda sink: fused.run_nodes(nodes, sink))
    assert differences(want, got)


def test_nodes_on_other_schedules_take_the_reference_scheduler(tmp_path):
    """A node with its own sensor latency: the fused loop's premise fails, so
    simulation.run takes the reference scheduler."""
    scenario = load_scenario([CONFIG / 'r3a_force_regulation.yaml'])
    nodes = simulation.NodeSet(scenario)
    assert fused.shared_schedule(nodes)
    s = nodes.joint_step.schedule
    nodes.joint_step.schedule = dataclasses.replace(
        s, fluoro=dataclasses.replace(s.fluoro, latency=s.fluoro.latency + 1))
    assert not fused.shared_schedule(nodes)
