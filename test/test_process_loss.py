"""Loss of the rest of the graph (issue 15, item 3), through the real graph.

- kill -9 of plant_simulator: the controllers stop commanding within 100 ms (process bond,
  ros/bond.py; lockstep and realtime) and the supervisor breaks with ``plant_lost``;
- kill -9 of bringup.py (it holds the recorder and the orchestrator): the plant stops
  injection and base motion on its own within 100 ms, every node process leaves by itself,
  and the bag written so far is readable by rosbags and by mcap (after
  ``python -m coil_deploy.bag repair DIR`` when the kill left it truncated).

Latencies are wall time (time.time) seen by an outside node (trust_helpers.Watcher): from
the kill to the last command that arrived after it, and from the kill to the plant's final
report.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from test_faults import (Graph, _stop_graphs, assert_latency, deploying,  # noqa: F401
                         once_more_on_a_latency_miss)
from graph_helpers import ROOT, override
from trust_helpers import (COMMANDS, MODES, REALTIME_ARGS, Watcher, realtime_allowance,
                           wait_started)

pytestmark = [pytest.mark.graph(alone=True), pytest.mark.timeout(300)]
# the fault under test is a process loss: a node stalled by this loaded machine must not
# be taken for a lost one first (node_silence stays below heartbeat_timeout: table rule)
PATIENT = ('/**:\n  ros__parameters:\n    supervisor:\n      node_silence: 0.8\n')
SETTLE_S = 0.5          # after a kill: what was in flight has arrived


def files(tmp_path, duration: float = 30.0, realtime: bool = False):
    """The scenario files; realtime adds trust_helpers.REALTIME_VM."""
    return (deploying(tmp_path, duration=duration) + [override(tmp_path, 'patient.yaml',
                                                              PATIENT)]
            + realtime_allowance(tmp_path, realtime))


def _wait_commanding(g: Graph, w: Watcher, realtime: bool, t: float = 1.0) -> None:
    """The procedure runs (t s of it) and the watcher receives every command topic."""
    wait_started(g, realtime, t)
    if not g.probe.wait(lambda: all(w.arrivals[c] for c in COMMANDS), 10.0):
        g.fail(f'the watcher received no commands: { {c: len(w.arrivals[c]) for c in COMMANDS} }')


def _node_pids(g: Graph) -> list[int]:
    """The node processes of this graph (bringup.py's children, found by the run dir)."""
    out = subprocess.run(['pgrep', '-f', f'bin/[a-z_]+ .*{g.out.parent}'],
                         capture_output=True, text=True).stdout.split()
    return [int(p) for p in out if int(p) != g.proc.pid]


def _alive(pids) -> list[int]:
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        alive.append(pid)
    return alive


@pytest.mark.parametrize('mode', MODES)
@once_more_on_a_latency_miss
def test_killed_plant_stops_the_commands_and_breaks_plant_lost(tmp_path, mode):
    realtime = mode == 'realtime'
    g = Graph(tmp_path, files(tmp_path, realtime=realtime), *(REALTIME_ARGS if realtime else []))
    w = Watcher(g.domain)
    try:
        _wait_commanding(g, w, realtime)
        victim = g.pid('plant_simulator')
        t_kill = time.time()
        os.kill(victim, signal.SIGKILL)
        time.sleep(SETTLE_S)
        # when the controllers sent their last command (source timestamps): what this
        # test process received after the kill was sent before it when it lags behind a
        # fast lockstep graph (`make faults`: 145 commands per topic arrived after the
        # kill, the last 152 ms after it)
        last = w.last_sent_after(COMMANDS, t_kill)
        arrived = w.last_after(COMMANDS, t_kill)
        after = {c: sum(a > t_kill for a in w.sent[c]) for c in COMMANDS}
    finally:
        w.close()
    code = g.finish()
    assert code == 3, g.err
    reason = g.summary['break']['reason']
    assert reason.startswith('plant_lost') and 'plant_simulator' in reason, reason
    assert 'plant_simulator' in g.summary['lost_nodes'], g.summary['lost_nodes']
    latency_ms = 0.0 if last is None else 1e3 * (last - t_kill)
    # the controllers stopped commanding: nothing was sent later than 100 ms after the kill
    assert_latency(f'kill -9 plant_simulator ({mode})', latency_ms,
                   commands_sent_after_kill=after, reason=reason.split(':')[0],
                   last_arrival_ms=None if arrived is None else 1e3 * (arrived - t_kill))


@pytest.mark.parametrize('mode', MODES)
@once_more_on_a_latency_miss
def test_killed_bringup_plant_stops_on_its_own_and_bag_is_readable(tmp_path, mode):
    realtime = mode == 'realtime'
    g = Graph(tmp_path, files(tmp_path, realtime=realtime), *(REALTIME_ARGS if realtime else []))
    w = Watcher(g.domain)
    try:
        _wait_commanding(g, w, realtime, t=1.5)
        nodes = _node_pids(g)
        assert len(nodes) == 6, nodes
        t_kill = time.time()
        os.kill(g.proc.pid, signal.SIGKILL)
        stopped = g.probe.wait(lambda: w.plant_final is not None, 5.0)
        # nobody is left to stop the nodes: each must leave by itself
        left = g.probe.wait(lambda: not _alive(nodes), 15.0)
    finally:
        w.close()
        stray = _alive(nodes) if 'nodes' in locals() else []
        for pid in stray:                    # (never leave them to the next test)
            os.kill(pid, signal.SIGKILL)
    g.proc.wait(10)
    assert stopped, 'the plant sent no final report after bringup.py was killed'
    t_final, report = w.plant_final
    latency_ms = 1e3 * (t_final - t_kill)
    # the kernel's part: the bond's death mutex is released at the start of the killed
    # process's exit (ros/bond.py; its socket closes only once its memory is unmapped);
    # the plant's part comes after
    closed_ms = 1e3 * (float(report['bond_closed_wall']) - t_kill)
    assert report.get('outcome') == 'break', report
    assert report.get('reason', '').startswith('orchestrator_lost'), report
    assert 'injection and base motion stopped by the plant' in report['reason'], report
    assert left, f'node processes still running 15 s after bringup.py was killed: {stray}'
    # the bag: complete chunks up to about the kill, readable by both libraries
    bag = g.out / 'bag'
    from coil_deploy.bag.repair import bag_opens
    repaired = not bag_opens(bag)
    if repaired:
        res = subprocess.run([sys.executable, '-m', 'coil_deploy.bag', 'repair', str(bag)],
                             capture_output=True, text=True, cwd=ROOT)
        assert res.returncode == 0, res.stderr
        assert bag_opens(bag), res.stdout
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        rosbags_count = sum(1 for _ in reader.messages())
        # (realtime has no /clock: the sensors' stream must be there all the same)
        clock = [c for c in reader.connections
                 if c.topic == ('/fbg/joint_states' if realtime else '/clock')]
        newest = max(ts for _, ts, _ in reader.messages(connections=clock))
    from mcap.reader import make_reader
    (mcap_file,) = bag.glob('*.mcap')
    with open(mcap_file, 'rb') as f:
        mcap_count = sum(1 for _ in make_reader(f).iter_messages())
    assert rosbags_count == mcap_count > 0, (rosbags_count, mcap_count)
    # recorded up to close to the kill: the newest /clock written is within 1 s (wall) of
    # the plant's last tick seen by the watcher (bounded chunks of 0.1 s, bag/writer.py)
    t_plant = float(report['tick']) * 0.001 if not realtime else None
    if t_plant is not None:
        assert newest * 1e-9 >= min(1.5, t_plant - 1.0), (newest * 1e-9, t_plant)
    assert 0.0 <= closed_ms <= latency_ms, (closed_ms, latency_ms)
    assert_latency(f'kill -9 bringup.py ({mode})', latency_ms, repaired=repaired,
                   messages_in_bag=rosbags_count, report=report,
                   bond_closed_after_kill_ms=closed_ms,
                   stopped_after_bond_closed_ms=latency_ms - closed_ms)
