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

import pytest

from coil_deploy.bag.writer import TYPESTORE, SimulationSink
from coil_deploy.contract.topics import BY_NAME
from coil_deploy.core.loop import fused, simulation
from coil_deploy.core.params.table import load_scenario

from loop_cases import CASES, CONFIG, load, profiles

class MemoryBag:
    """The BagWriter calls SimulationSink makes, kept in memory: (topic, log ns, bytes)."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, int, bytes]] = []

    def write(self, topic: str, log_ns: int, data: bytes) -> None:
        self.messages.append((topic, log_ns, bytes(data)))

    def write_msg(self, topic: str, log_ns: int, msg) -> None:
        self.write(topic, log_ns, bytes(TYPESTORE.serialize_cdr(msg, BY_NAME[topic].type)))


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
    """The study path (no messages): the same trace and outcome (the fused Python loop;
    its compiled ticks against it: test_compiled_loop.py)."""
    scenario = load(tmp_path, 'r4a_growth_base_noise')
    a = simulation.run(scenario, reference=True)
    b = simulation.run(scenario, compiled_tick=False)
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
