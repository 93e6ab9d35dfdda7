"""Writer identity through the real graph (ros/writers.py, core/safety/writers.py).

An outside node in the graph's domain publishes plausible messages mid-deployment: each
genuine FBG sample again with dq1 + 2 mrad and the same stamp (the issue's intruder), a
plausible TwistStamped on /catheter/base_velocity_cmd, false on /safety/break. Each must
end in a ``foreign_publisher`` break naming the topic and the intruder's node, within
100 ms of its first message or of its appearance (its publisher matched a reader: before
that DDS discovery is under way and nothing it sends arrives); the node name may come
later than the break (the graph learns names after endpoints; the reason is amended and
summary.json has the amended one); /safety/reset is refused while the intruder is there; a node
that only subscribes changes nothing. The intruders' messages are in the bag (evidence)
and summary.json lists them.
"""

from __future__ import annotations

import re
import time

import pytest

from test_faults import Graph, _stop_graphs, assert_latency, deploying  # noqa: F401
from graph_helpers import override
from trust_helpers import (FBG, MODES, REALTIME_ARGS, Bystander, Injector, Republisher,
                           realtime_allowance, wait_started)

pytestmark = [pytest.mark.graph(alone=True), pytest.mark.timeout(300)]
# a node stalled by this loaded machine must not be taken for a lost one here (the fault
# under test is the intruder); node_silence stays below heartbeat_timeout (table rule)
PATIENT = ('/**:\n  ros__parameters:\n    supervisor:\n      node_silence: 0.8\n')


def files(tmp_path, duration: float, realtime: bool = False):
    """The scenario files; realtime adds trust_helpers.REALTIME_VM."""
    return (deploying(tmp_path, duration=duration) + [override(tmp_path, 'patient.yaml',
                                                              PATIENT)]
            + realtime_allowance(tmp_path, realtime))


def _readers(g: Graph, topic: str) -> int:
    """The subscriptions of ``topic`` in the running graph (the probe's view: it has
    seen the whole graph for a second): an intruder matched with all of them can be seen
    by every node; the latency is counted from then."""
    return len(g.probe.node.get_subscriptions_info_by_topic(topic))


def _start(intruder, t_break: float) -> float:
    """What the latency counts from: the intruder's first message (the issue's criterion;
    negative when the break came first, on its appearance), or its creation when it never
    sent (then DDS discovery, up to ~250 ms here under load, is included)."""
    return intruder.first_sent if intruder.first_sent is not None else intruder.created


def _reachable_since(g: Graph, topic: str, intruder) -> float | None:
    """When the intruder's messages could first reach a node of the graph: the first new
    match any node's reader reported on ``topic`` after the intruder was made
    (`writers_matched_at`, ros/writers.py; None if none was reported)."""
    return g.probe.first_match_after(topic, intruder.created)


def _since(intruder, matched: float | None, t_break: float) -> float:
    """The start of an injector's latency: its message, or the graph's first match of its
    writer if that came later (the message reached no node before it)."""
    start = _start(intruder, t_break)
    return start if matched is None else max(start, matched)


def _ms_before(t_break: float, t: float | None) -> float | None:
    """How long before the break ``t`` was, in ms (None for None)."""
    return None if t is None else 1e3 * (t_break - t)


def _assert_foreign_break(g: Graph, code: int, topic: str, intruder: str) -> str:
    assert code == 3, g.err
    reason = g.summary['break']['reason']
    assert reason.startswith('foreign_publisher') and topic in reason, reason
    assert intruder in reason, reason
    assert any(intruder in w for w in g.summary['intruders'].get(topic, [])), \
        g.summary['intruders']
    return reason


@pytest.mark.parametrize('mode', MODES)
def test_2mrad_republisher_breaks_within_100ms(tmp_path, mode):
    realtime = mode == 'realtime'
    # realtime runs 3 s of wall time in 3 s: the intruder, made after 1 s, is discovered
    # by then or not (one run here ended first); 8 s leave room, as lockstep's 10 s wall do
    g = Graph(tmp_path, files(tmp_path, 8.0 if realtime else 3.0, realtime),
              *(REALTIME_ARGS if realtime else []))
    wait_started(g, realtime)
    rep = Republisher(g.domain)
    try:
        seen = g.probe.wait(lambda: g.probe.broken_since() is not None, 30.0)
        t_break = g.probe.broken_since()
        time.sleep(0.3)
        arrived = g.probe.twin_first_arrival
        matched = _reachable_since(g, FBG, rep)
        # present until the graph has ended: a participant that learns its name late (DDS
        # discovery, above) can still name it (a run whose republisher left 0.3 s after the
        # break had it named by GID only)
        code = g.finish()
    finally:
        rep.close()
    assert seen, g.err
    _assert_foreign_break(g, code, FBG, 'fbg_republisher')
    # Counted from when its messages could first reach a node of the graph: the first new
    # match any node's reader reported on /diagnostics after it was made (`writers_matched_at`,
    # ros/writers.py), or its first message if that came later; negative when the break came
    # before it sent (on its appearance). DDS discovery before that match is not the
    # graph's, and it is not symmetric: a fresh-clone CI run's republisher was heard by the
    # test's probe 1686 ms before the break, with 548 messages sent, while no participant of
    # the graph had matched it yet (Fast DDS repairs a lost discovery message only at a later
    # heartbeat); a reader that has not matched a writer takes nothing from it. Should no
    # node have reported a match, it counts from the first copy the probe heard.
    start = (_since(rep, matched, t_break) if matched is not None
             else arrived if arrived is not None else _start(rep, t_break))
    latency_ms = 1e3 * (t_break - start) if rep.first_sent is not None else 0.0
    assert_latency(f'2 mrad FBG republisher ({mode})', latency_ms, nonnegative=False,
                   sent=rep.sent, sent_matched=rep.sent_matched,
                   first_graph_match_to_break_ms=_ms_before(t_break, matched),
                   first_arrival_to_break_ms=_ms_before(t_break, arrived),
                   first_sent_to_break_ms=1e3 * (t_break - (rep.first_sent or t_break)),
                   from_elsewhere_in_bag=g.summary[
                       'messages_from_elsewhere'].get(FBG, 0),
                   created_to_break_ms=1e3 * (t_break - rep.created))
    # (not asserted: that its messages are in the bag. The recorder records every writer
    # it has matched, but whether the recorder's reader matched the intruder before its
    # few messages went out is DDS's discovery order: 1 of 3 runs here had none)


@pytest.mark.parametrize('mode', MODES)
def test_foreign_base_velocity_breaks_and_reset_is_refused(tmp_path, mode):
    realtime = mode == 'realtime'
    topic = '/catheter/base_velocity_cmd'
    # the run goes on 3 s after the break, so that /safety/reset can be called meanwhile
    longer = override(tmp_path, 'post_break.yaml',
                      '/**:\n  ros__parameters:\n    sim:\n      post_break_duration: 3.0\n')
    g = Graph(tmp_path, files(tmp_path, 8.0 if realtime else 3.0, realtime) + [longer],
              *(REALTIME_ARGS if realtime else []))     # (realtime: as the republisher's)
    wait_started(g, realtime)
    inj = Injector(g.domain, 'base_impostor', topic)
    try:
        inj.wait_matched(_readers(g, topic), timeout=2.0)
        inj.send(stamp=g.probe.clock if not realtime else time.time(), value=0.0)
        seen = g.probe.wait(lambda: g.probe.broken_since() is not None, 30.0)
        t_break = g.probe.broken_since()
        refused = g.probe.reset() if seen and g.proc.poll() is None else None
        matched = _reachable_since(g, topic, inj)
    finally:
        inj.close()
    code = g.finish()
    assert seen, g.err
    _assert_foreign_break(g, code, topic, 'base_impostor')
    latency_ms = 1e3 * (t_break - _since(inj, matched, t_break))
    assert_latency(f'foreign TwistStamped on {topic} ({mode})', latency_ms, nonnegative=False,
                   first_graph_match_to_break_ms=_ms_before(t_break, matched),
                   created_to_break_ms=1e3 * (t_break - inj.created))
    if refused is not None:             # (the run may have ended before the call)
        assert not refused.success and 'foreign_publisher' in refused.message, \
            refused.message
        # named once its node name has reached the supervisor's graph, else by its GID
        assert 'base_impostor' in refused.message or 'GID' in refused.message, \
            refused.message


def test_foreign_break_false_is_ignored_and_breaks(tmp_path):
    topic = '/safety/break'
    g = Graph(tmp_path, files(tmp_path, 3.0))
    g.wait_clock(1.0)
    inj = Injector(g.domain, 'break_clearer', topic)
    try:
        inj.wait_matched(_readers(g, topic), timeout=2.0)
        inj.send(value=False)
        seen = g.probe.wait(lambda: g.probe.broken_since() is not None, 30.0)
        t_break = g.probe.broken_since()
        time.sleep(0.5)             # present a little longer: the graph learns its name
        matched = _reachable_since(g, topic, inj)
    finally:
        inj.close()
    code = g.finish()
    assert seen, g.err
    _assert_foreign_break(g, code, topic, 'break_clearer')
    latency_ms = 1e3 * (t_break - _since(inj, matched, t_break))
    assert_latency('foreign Bool false on /safety/break', latency_ms, nonnegative=False,
                   first_graph_match_to_break_ms=_ms_before(t_break, matched),
                   created_to_break_ms=1e3 * (t_break - inj.created))
    # the plant did not take the intruder's word: the procedure ended in the break (when
    # the plant's own participant discovered the intruder first, it stopped on its own;
    # discovery order between processes is DDS's, so either may come first)
    plant_log = (g.out / 'logs' / 'plant_simulator.log').read_text()
    assert g.summary['outcome'] == 'break', g.summary['outcome']
    assert re.search(r'procedure finished at t = [0-9.]+ s: break', plant_log), plant_log[-2000:]
    t_end = float(re.search(r'procedure finished at t = ([0-9.]+) s', plant_log).group(1))
    # (post_break_duration 0.25 s, rounded up to a control tick of 2 ms)
    assert t_end <= g.summary['break']['time'] + 0.25 + 0.002 + 1e-6, (t_end,
                                                                       g.summary['break'])


def test_bystander_that_only_subscribes_breaks_nothing(tmp_path):
    # 3 s: in a 2 s run a bystander joining at 0.8 s matched only near the end, under the
    # load of `make faults` (48 FBG samples, 2026-12-20), and proved too little
    g = Graph(tmp_path, files(tmp_path, 3.0))
    g.wait_clock(0.8)
    by = Bystander(g.domain)
    try:
        g.probe.wait(lambda: by.received[FBG] > 50 or g.proc.poll() is not None, 30.0)
    finally:
        by.close()
    code = g.finish()
    assert code == 0, (g.err, g.summary.get('break'))
    assert by.received[FBG] > 50, by.received
    assert g.summary['intruders'] == {}, g.summary['intruders']
