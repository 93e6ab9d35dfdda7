"""Fault injection on the running graph (separate processes, as a user runs it).

Every fault must end in a timely, explained break, no node may crash or command a
non-finite value, and nothing recorded may be lost:
- kill -9 of a controller or the growth estimator: the supervisor breaks on the lost
  liveliness of its output within 100 ms of its last message; kill -9 of the supervisor:
  the plant's dead-man switch stops injection and base motion within 100 ms;
- NaN, Inf, an out-of-range value, a stale stamp and a burst of 1000 messages published
  into /fbg/joint_states and /fluoro/base_displacement by an outside node;
- an FBG dropout (lockstep: sim time; realtime: wall time) and /safety/reset;
- SIGINT and SIGTERM to bringup.py mid-run: every node's published count equals the bag's.

With COIL_DEPLOY_FAULT_LOG=FILE every test appends its measured detection latency to FILE
(JSON lines; `make faults` runs the tests repeatedly and tabulates them).
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from coil_deploy.contract.graph import NODE_NAMES
from coil_deploy.bag.reader import read_bag
from coil_deploy.app.orchestration import claim_domain_id, release_domain_id
from graph_helpers import (BRINGUP, CONFIG, ROOT, on_loaded_machine, override,
                           teardown_deadline)
from shm_hygiene import clean_stale_segments

pytestmark = [pytest.mark.graph(alone=True), pytest.mark.timeout(300)]
H = 0.002                                   # control period of the scenarios here (500 Hz)
FBG, FLUORO = '/fbg/joint_states', '/fluoro/base_displacement'
COMMAND_SERIES = ('tendon_torque_cmd', 'base_velocity_cmd', 'injection_rate_cmd',
                  'coil_growth', 'tip_target', 'joint_targets', 'force_estimate')

# R4-A mid-deployment: coil injection and base motion from 0.5 s
DEPLOYING = """
/**:
  ros__parameters:
    scenario:
      duration: {duration}
    operator:
      injection_start: 0.5
base_controller:
  ros__parameters:
    base:
      start_time: 0.5
"""


def log_measurement(fault: str, latency_ms: float, **extra) -> None:
    path = os.environ.get('COIL_DEPLOY_FAULT_LOG')
    if path:
        with open(path, 'a') as f:
            f.write(json.dumps({'fault': fault, 'latency_ms': latency_ms, **extra}) + '\n')


# Detection-latency targets (the README's fault table) are speed targets: they are met in
# `make faults`, the benchmark that runs these tests with COIL_DEPLOY_FAULT_LOG set and
# tabulates them (bench/fault_table.py fails on a miss); there the target is asserted. In
# `make test`, on a CI machine of unknown load, the same test asserts the mechanism (the
# break, its reason, the node named) and a latency below LOADED_SLACK times the target: a
# CI run on a machine shared with other test runs measured 348 and 357 ms against 100 ms.
LOADED_SLACK = 10.0


def latency_bound(target_ms: float) -> float:
    """The bound a latency is asserted against here: the target when measuring."""
    return target_ms if os.environ.get('COIL_DEPLOY_FAULT_LOG') else LOADED_SLACK * target_ms


class LatencyMiss(AssertionError):
    """A measured latency over its bound (assert_latency)."""


def assert_latency(fault: str, latency_ms: float, target_ms: float = 100.0,
                   nonnegative: bool = True, **extra) -> None:
    """Log the measured latency (with its target) and assert it against latency_bound."""
    log_measurement(fault, latency_ms, target_ms=target_ms, **extra)
    bound = latency_bound(target_ms)
    if not (latency_ms < bound and (latency_ms >= 0.0 or not nonnegative)):
        raise LatencyMiss(fault, f'{latency_ms:.1f} ms',
                          f'bound {bound:g} ms (target {target_ms:g} ms)', extra)


def once_more_on_a_latency_miss(test):
    """For the kill -9 tests in `make test`: a run whose latency missed its bound is run
    once more, and that run must meet it. Every other failure fails at once, and so does
    a second miss. With COIL_DEPLOY_FAULT_LOG set (`make faults`, which measures), there is
    no second run: the miss counts.

    Why: `make test` runs on CI machines of unknown load. Until 2026-12-24 the graph could
    also stall for 1-3 s after a kill -9 (a killed writer left a shared-memory port's mutex
    locked; README, "The post-kill stall"): fresh-clone CI of 6683a7c, kill -9 bringup.py,
    its bond seen closed 1000 ms after the kill; suite runs of 2026-12-23, kill -9
    base_controller 1004 ms, safety_supervisor 1006 ms; standalone, 3 of 62 supervisor
    kills, 3003-3007 ms. User data now goes over loopback UDP, which removes that cause.
    The miss is reported as a warning in the suite's summary; it is not hidden."""
    @functools.wraps(test)
    def run(**kwargs):
        try:
            return test(**kwargs)
        except LatencyMiss as miss:
            if os.environ.get('COIL_DEPLOY_FAULT_LOG'):
                raise
            warnings.warn(f'latency miss, run once more: {miss.args[:3]}', UserWarning)
            for g in Graph.running:
                g.stop()
            again = kwargs['tmp_path'] / 'once_more'
            again.mkdir()
            return test(**{**kwargs, 'tmp_path': again})
    return run


class Probe:
    """An outside rclpy node in the graph's domain: watches /clock, /safety/break and FBG
    samples, publishes injected samples, calls /safety/reset.

    The times it keeps for a break and an FBG sample are when they were sent (the writer's
    DDS source timestamp, on this machine's system clock, as time.time()), not when this
    process got to them: it takes /clock, both sensors and /diagnostics from a lockstep
    graph running at full speed and falls behind on a loaded machine, and a latency counted
    from its arrivals was its own lag (the realtime dropout figure was negative in every
    `make faults` run, 2026-12-20)."""

    def __init__(self, domain: int, name: str = 'fault_probe', publishes: bool = False) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger
        from coil_deploy.ros.qos import qos, topic_qos
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.clock = -1.0
        self.breaks: list[tuple[float, bool]] = []        # (sent, value)
        self.fbg_arrivals: list[tuple[float, float]] = []  # (sent, stamp)
        self._fbg_by_stamp: dict[float, tuple] = {}
        self.twin_first_arrival: float | None = None      # sent (see _on_fbg)
        self.latest: dict[str, tuple[float, tuple]] = {}   # topic: (stamp, positions)
        n = self.node
        n.create_subscription(Clock, '/clock', self._on_clock, qos('clock'))
        n.create_subscription(Bool, '/safety/break', self._on_break, topic_qos('/safety/break'))
        n.create_subscription(JointState, FBG, self._on_fbg, topic_qos(FBG))
        n.create_subscription(JointState, FLUORO, self._on_fluoro, topic_qos(FLUORO))
        from diagnostic_msgs.msg import DiagnosticArray
        self.break_reasons: list[str] = []
        self.matched: dict[tuple[str, str], tuple[int, int]] = {}   # (node, topic): counts
        # (node, topic) -> every system time its reader reported a new match at
        self.matched_at: dict[tuple[str, str], set[float]] = {}
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                              topic_qos('/diagnostics'))
        # A writer on the sensors only where a test injects (writer identity, ros/writers.py:
        # any other writer present is a foreign_publisher break); named INJECTOR, which the
        # scenario lets every node trust (writers.also_trust, TRUST_INJECTOR), so the
        # sample checks are what these tests exercise. (Named 'plant_simulator' instead, it
        # was pinned as the plant's, and a node that discovered the real plant's writer
        # after activation broke the run as a foreign_publisher: make faults, 2026-12-18)
        self.pubs = {t: n.create_publisher(JointState, t, topic_qos(t))
                     for t in ((FBG, FLUORO) if publishes else ())}
        self.reset_client = n.create_client(Trigger, '/safety/reset')
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(n)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)

    def _on_clock(self, msg) -> None:
        self.clock = max(self.clock, msg.clock.sec + 1e-9 * msg.clock.nanosec)

    def _on_break(self, msg, info) -> None:
        self.breaks.append((1e-9 * info['source_timestamp'], bool(msg.data)))

    def _on_fbg(self, msg, info) -> None:
        now = 1e-9 * info['source_timestamp']
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.fbg_arrivals.append((now, stamp))
        self.latest[FBG] = (stamp, tuple(msg.position))
        # a second sample of one stamp with other angles: a republisher's copy reached a
        # reader of the graph (this one); when the first such copy was sent is what an
        # intruder's detection latency counts from (test_foreign_writer)
        first = self._fbg_by_stamp.setdefault(stamp, tuple(msg.position))
        if first != tuple(msg.position) and self.twin_first_arrival is None:
            self.twin_first_arrival = now
        if len(self._fbg_by_stamp) > 4000:
            self._fbg_by_stamp.clear()

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            kv = {v.key: v.value for v in st.values}
            if st.name.endswith('/writers'):
                # each reader's own side of its matches (ros/writers.py matched_writers)
                node = st.name[:-len('/writers')]
                for key, value in kv.items():
                    if key.startswith('writers_matched/'):
                        m, p = re.match(r'(\d+) matched, (\d+) pinned', value).groups()
                        self.matched[(node, key[len('writers_matched'):])] = (int(m), int(p))
                    elif key.startswith('writers_matched_at/'):
                        self.matched_at.setdefault((node, key[len('writers_matched_at'):]),
                                                   set()).add(float(value))
            if st.name == 'safety_supervisor' and kv.get('broken') == 'true':
                self.break_reasons.append(kv.get('reason', st.message))

    def _on_fluoro(self, msg) -> None:
        self.latest[FLUORO] = (msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                               tuple(msg.position))

    def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def readers_have_matched(self, topic: str, writers: int) -> bool:
        """Whether every node reading ``topic`` (the wiring's) reports that its reader has
        matched and pinned ``writers`` writers (on /diagnostics, ros/writers.py)."""
        from coil_deploy.contract.sros2_policy import edges
        return all(min(self.matched.get((n, topic), (0, 0))) >= writers
                   for n in edges()[topic][1])

    def first_match_after(self, topic: str, since: float) -> float | None:
        """The earliest time a reader of the graph reported a new match on ``topic`` after
        ``since`` (a new writer's samples could reach that node from then; None if no node
        has reported one)."""
        times = [t for (_, tp), ts in list(self.matched_at.items()) if tp == topic
                 for t in ts if t > since]
        return min(times, default=None)

    def broken_since(self) -> float | None:
        return next((t for t, v in self.breaks if v), None)

    def publish(self, topic: str, stamp: float, values) -> None:
        from sensor_msgs.msg import JointState
        msg = JointState()
        sec = math.floor(stamp)
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), int(round((stamp - sec) * 1e9))
        msg.name = ['tip_joint_1', 'tip_joint_2'] if topic == FBG else ['base_insertion']
        msg.position = [float(v) for v in values]
        self.pubs[topic].publish(msg)

    def reset(self, timeout: float = 10.0):
        from std_srvs.srv import Trigger
        assert self.reset_client.wait_for_service(timeout_sec=timeout)
        future = self.reset_client.call_async(Trigger.Request())
        assert self.wait(future.done, timeout)
        return future.result()

    def close(self) -> None:
        import rclpy
        self._stop = True
        self._thread.join(timeout=2.0)
        with teardown_deadline():
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.ctx)


class Graph:
    """bringup.py as a subprocess in its own DDS domain, with a probe beside it."""
    running: list['Graph'] = []

    def __init__(self, tmp_path: Path, files, *extra: str, timeout: float = 120.0,
                 probe_name: str = 'fault_probe', probe_publishes: bool = False) -> None:
        Graph.running.append(self)
        self.out = tmp_path / 'run'
        self.domain = claim_domain_id()
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        # a process an earlier test killed may have left Fast DDS's shared memory in a
        # state that hangs every new participant (test/shm_hygiene.py)
        clean_stale_segments()
        argv = [sys.executable, str(BRINGUP), '--out', str(self.out), '--no-report',
                '--timeout', str(timeout)]
        for f in on_loaded_machine(files):
            argv += ['--scenario', str(f)]
        self.probe = Probe(self.domain, probe_name, probe_publishes)
        self.proc = subprocess.Popen(argv + list(extra), env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, cwd=ROOT)

    def wait_clock(self, t: float, timeout: float = 120.0) -> None:
        if not self.probe.wait(lambda: self.probe.clock >= t or self.proc.poll() is not None,
                               timeout) or self.proc.poll() is not None:
            self.fail(f'the graph did not reach t = {t} s')

    def fail(self, what: str) -> None:
        self.stop()
        logs = ''.join(f'\n--- {p.name}: ' + p.read_text()[-600:]
                       for p in sorted((self.out / 'logs').glob('*.log')))
        pytest.fail(f'{what} (domain {self.domain}): {self.err[-800:]}' + logs)

    def pid(self, executable: str) -> int:
        pids = subprocess.run(['pgrep', '-f', f'bin/{executable} .*{self.out.parent}'],
                              capture_output=True, text=True).stdout.split()
        assert len(pids) == 1, pids
        return int(pids[0])

    def finish(self, timeout: float = 150.0):
        try:
            _, self.err = self.proc.communicate(timeout=timeout)
        finally:
            self.stop()
        self.summary = json.loads((self.out / 'summary.json').read_text())
        self.bag = read_bag(self.out / 'bag')
        return self.proc.returncode

    def stop(self) -> None:
        if self.proc.poll() is None:         # never leave a graph running for the next test
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        if not hasattr(self, 'err'):
            self.err = self.proc.stderr.read() if self.proc.stderr else ''
        if self.probe is not None:
            self.probe.close()
            self.probe = None
            release_domain_id(self.domain)


@pytest.fixture(autouse=True)
def _stop_graphs():
    """Whatever a test asserted, its graph and probe are stopped (no process, no DDS
    thread outlives the test)."""
    yield
    while Graph.running:
        Graph.running.pop().stop()


# Tests of a supervisor rule (the lockstep dropout, reset, half beta, and the injected bad
# samples) run the graph composed (`--composed`: the same nodes, each its own rclpy node
# with its own topics, in one container process; it records the same bag,
# test_composition.py). A 3 s scenario took 8-11 s against 20-21 s as separate processes
# here. The injected-sample tests wait for each reader's own side of the match first
# (Probe.readers_have_matched): composed, without that wait, the outside publisher's one
# sample was lost in 10 of 42 runs (a reader matched the injector's writer up to 2 s after
# the probe saw the reader: discovery is not symmetric). `make faults`
# (COIL_DEPLOY_FAULT_LOG set) runs every test as separate processes, the layout whose
# latencies the README's fault table gives.
RULE_GRAPH = () if os.environ.get('COIL_DEPLOY_FAULT_LOG') else ('--composed',)

# Tests of other faults than a lost node: this loaded 2-core machine stalls a process for
# up to ~1 s now and then (measured: the supervisor silent 1026 ms with its lease missed),
# which the 60 ms default rightly treats as a lost node; here it must not mask the fault
# under test
PATIENT = '/**:\n  ros__parameters:\n    supervisor:\n      node_silence: 3.0\n'
INJECTOR = 'fault_injector'
TRUST_INJECTOR = f'/**:\n  ros__parameters:\n    writers:\n      also_trust: {INJECTOR}\n'


def deploying(tmp_path, duration: float = 30.0, extra: str = '', patient: bool = False):
    files = [CONFIG / 'r4a_deployment.yaml',
             override(tmp_path, 'deploying.yaml', DEPLOYING.format(duration=duration) + extra)]
    return files + ([override(tmp_path, 'patient.yaml', PATIENT)] if patient else [])


def after(series, field, t0):
    return np.asarray(series[field])[series.stamp > t0 + 1e-9]


def commands_finite(bag) -> list[str]:
    """Command topics carrying a non-finite value (should be none)."""
    bad = []
    for name in COMMAND_SERIES:
        ts = getattr(bag, name)
        for field, values in (ts.fields.items() if ts is not None else ()):
            if not np.isfinite(np.asarray(values, dtype=float)).all():
                bad.append(f'{name}.{field}')
    return bad


def assert_clean_stop(s) -> None:
    """Every node went through its stop (acknowledged, counted: ros/runner.py run_nodes) and
    none had to be killed: exit 0 (a DDS teardown that hangs after the count exits 0 too,
    ros/exit_watchdog.py) - never a crash or a kill."""
    processes = s['published_messages']['nodes']        # (a container reports by node)
    nodes = [n for name, entry in processes.items() for n in entry.get('by_node', {name: 0})]
    assert sorted(nodes) == sorted(NODE_NAMES), sorted(nodes)
    assert not s['killed_at_stop'], s['killed_at_stop']
    assert set(s['exit_codes'].values()) == {0}, s['exit_codes']


def ms_after_last_message(reason: str) -> float:
    return float(re.search(r'(-?\d+) ms after its last message', reason).group(1))


# --- kill -9 ------------------------------------------------------------------------------

@pytest.mark.parametrize('victim, topics', [
    ('joint_controller', ('torque', 'force_estimate')),
    ('base_controller', ('wdot',)),
    ('growth_estimator', ('growth',)),
])
@once_more_on_a_latency_miss
def test_killed_node_breaks_within_100ms(tmp_path, victim, topics):
    g = Graph(tmp_path, deploying(tmp_path))
    g.wait_clock(1.0)
    os.kill(g.pid(victim), signal.SIGKILL)
    code = g.finish()
    assert code == 3, g.err
    s, bag = g.summary, g.bag
    reason = s['break']['reason']
    assert reason.startswith('heartbeat_lost') and 'process is gone (bond closed)' in reason, reason
    assert any(t in reason for t in topics), reason
    assert victim in s['lost_nodes']
    latency = ms_after_last_message(reason)
    assert_latency(f'kill -9 {victim}', latency, lost=0, reason=reason)
    t_break = s['break']['time']
    # Injection and base motion stop at the break: the operator's command is zero from
    # one period after it, and the measured base displacement does not move any more.
    assert (after(bag.injection_rate_cmd, 'tau_in', t_break + H) == 0.0).all()
    w_after = after(bag.base_displacement, 'w', t_break + H)
    assert len(w_after) > 50 and np.ptp(w_after) == 0.0, np.ptp(w_after)
    assert not commands_finite(bag)
    # the run went on for post_break_duration with the lost command held
    assert s['simulated_time_s'] == pytest.approx(t_break + 0.25, abs=0.012)
    # the other nodes exited cleanly and lost nothing they published
    counts = s['published_messages']['nodes']
    assert set(counts) == {'plant_simulator', 'joint_controller', 'base_controller',
                           'growth_estimator', 'safety_supervisor', 'operator_console'} - {victim}
    for node, c in counts.items():
        for topic, n in c['counts'].items():
            if topic in s['recorded_messages'] and topic not in ('/diagnostics',
                                                                 '/visualization/markers'):
                assert s['recorded_messages'][topic] == n, (node, topic)


HUNG_WATCHDOG = '/**:\n  ros__parameters:\n    supervisor:\n      heartbeat_timeout: 1.0\n'


@contextmanager
def hung(tmp_path, node: str):
    """A deploying graph (heartbeat_timeout 1 s) whose ``node`` is SIGSTOPped at t = 1 s
    (hung, not dead: its bond holds) for the block, then let go to finish and stop."""
    g = Graph(tmp_path, deploying(tmp_path) + [override(tmp_path, 'hung.yaml',
                                                         HUNG_WATCHDOG)])
    g.wait_clock(1.0)
    pid = g.pid(node)
    os.kill(pid, signal.SIGSTOP)
    try:
        yield g
    finally:
        os.kill(pid, signal.SIGCONT)


def test_a_hung_node_breaks_after_the_heartbeat_timeout(tmp_path):
    """SIGSTOP (a hung node, not a dead one: its bond holds, so neither the bond nor the
    lease decides): the lockstep watchdog (core.safety.liveness.LockstepWatchdog) breaks
    heartbeat_lost naming its output once it has been missing supervisor.heartbeat_timeout
    (1 s here, the default; the suite's loaded-machine overlay undone), not before."""
    with hung(tmp_path, 'growth_estimator') as g:
        broke = g.probe.wait(lambda: g.probe.broken_since() is not None, 60.0)
    assert broke, 'no break within 60 s of the SIGSTOP'
    code = g.finish()
    assert code == 3, g.err
    reason = g.summary['break']['reason']
    assert reason.startswith('heartbeat_lost') and 'growth' in reason, reason
    assert 'bond closed' not in reason and 'liveliness' not in reason, reason
    # the 5 ms watchdog breaks at the timeout, not before; how late is a detection latency
    waited = float(re.search(r'within (\d+) ms', reason).group(1))
    assert waited >= 1000.0, reason
    assert_latency('SIGSTOP growth_estimator (after the 1 s heartbeat timeout)',
                   waited - 1000.0, reason=reason)


def test_a_hung_supervisor_trips_the_dead_man_switch_after_two_heartbeat_timeouts(tmp_path):
    """SIGSTOP the supervisor (hung, not dead: its bond holds, so the bond and the lease
    lines of core/safety/deadman.py do not decide): the plant stops injection and base
    motion itself once the verdict it waits for is 2 x supervisor.heartbeat_timeout
    overdue (README timeout table row 6), not before, and names the silence."""
    with hung(tmp_path, 'safety_supervisor') as g:
        time.sleep(2.0 * 1.0 + 2.0)     # the plant's verdict-less wait lasts 2 s, then it ends
    code = g.finish()
    assert code == 3, g.err
    # the plant's own final report names it (summary.json's break may be the supervisor's
    # heartbeat_lost, given once it runs again: its verdict takes precedence there)
    reasons = [r.values['reason'] for r in g.bag.diagnostics or []
               if r.name == 'plant_simulator' and r.values.get('reason')]
    assert reasons, [r.name for r in g.bag.diagnostics or []]
    reason = reasons[-1]
    assert reason.startswith('supervisor_lost'), reason
    assert 'bond closed' not in reason and 'liveliness' not in reason, reason
    waited = float(re.search(r'none within (\d+) ms', reason).group(1))
    assert waited == 2000.0, reason
    t_stop = float(re.search(r'after t = ([0-9.]+) s', reason).group(1))
    assert g.bag.contact_force.stamp.max() <= t_stop + 1e-9


@once_more_on_a_latency_miss
def test_killed_supervisor_trips_the_dead_man_switch_within_100ms(tmp_path):
    g = Graph(tmp_path, deploying(tmp_path))
    g.wait_clock(1.0)
    os.kill(g.pid('safety_supervisor'), signal.SIGKILL)
    code = g.finish()
    assert code == 3, g.err
    s, bag = g.summary, g.bag
    reason = s['break']['reason']
    assert reason.startswith('supervisor_lost') and 'process is gone (bond closed)' in reason, reason
    assert 'safety_supervisor' in s['lost_nodes']
    latency = ms_after_last_message(reason)
    assert_latency('kill -9 safety_supervisor', latency, reason=reason)
    # the plant stopped at the tick it waited for the verdict, and nothing after it
    t_stop = float(re.search(r'after t = ([0-9.]+) s', reason).group(1))
    assert bag.contact_force.stamp.max() <= t_stop + 1e-9


# --- bad samples from an outside publisher --------------------------------------------------

INJECTIONS = {
    # name: (values for FBG, values for fluoroscopy (None: the newest real sample's),
    #        stamp offset from the newest real sample in s, messages, reason code)
    'nan': ((math.nan, 0.5), (math.nan,), 0.1, 1, 'non_finite_input'),
    'inf': ((0.3, math.inf), (math.inf,), 0.1, 1, 'non_finite_input'),
    'out_of_range': ((4.0, 0.5), (1.0,), 0.1, 1, 'sensor_out_of_range'),
    'stale_stamp': (None, None, -0.5, 1, 'stale_stamp'),    # plausible values, old stamp
    # 1000 copies of a plausible sample stamped 1 s ahead: the copies are a burst; when a
    # real sample slips in between the first copies, the real stream seems to go back in
    # time (stale_stamp) - either way an input-stream break naming the topic
    'burst': (None, None, 1.0, 1000, ('sensor_burst', 'stale_stamp')),
}


@pytest.mark.parametrize('topic', [FBG, FLUORO])
@pytest.mark.parametrize('fault', list(INJECTIONS))
def test_injected_sample_breaks_with_its_reason(tmp_path, topic, fault):
    fbg_values, fluoro_values, offset, count, expected = INJECTIONS[fault]
    g = Graph(tmp_path, deploying(tmp_path, duration=3.0, patient=True)
              + [override(tmp_path, 'trust.yaml', TRUST_INJECTOR)], *RULE_GRAPH,
              probe_name=INJECTOR, probe_publishes=True)
    g.wait_clock(1.0)
    # every reader of the topic, the recorder's too, before the injection: /fluoro has 4
    # (waiting for 3 lost the injected sample for the recorder twice, `make faults`)
    from coil_deploy.contract.sros2_policy import edges
    readers = len(edges()[topic][1]) + 1
    assert g.probe.wait(lambda: g.probe.node.count_subscribers(topic) >= readers, 10.0)
    # and the readers' own side of the match: discovery is not symmetric, and in one
    # process (composed) a reader matched the injector's writer up to 2 s after the probe
    # saw it (10 of 42 composed runs lost the one sample before this wait)
    writers = len(edges()[topic][0]) + 1
    assert g.probe.wait(lambda: g.probe.readers_have_matched(topic, writers), 10.0), \
        g.probe.matched
    stamp, real = g.probe.latest[topic]
    values = (fbg_values if topic == FBG else fluoro_values) or real
    wall = time.time()
    for _ in range(count):
        g.probe.publish(topic, stamp + offset, values)
    seen = g.probe.wait(lambda: g.probe.broken_since() is not None, 30.0)
    t_seen = g.probe.broken_since()
    code = g.finish()
    assert seen and code == 3, g.err
    s = g.summary
    reason = s['break']['reason']
    assert reason.split(':')[0] in (expected if isinstance(expected, tuple) else
                                    (expected,)) and topic in reason, reason
    assert s['break']['time'] >= 1.0
    latency = 1e3 * (t_seen - wall)
    # no node crashed (each exited 0 on the orchestrator's SIGINT), none was lost
    assert_clean_stop(s)
    assert not s['lost_nodes']
    assert not commands_finite(g.bag), commands_finite(g.bag)
    assert s['messages_lost'] == {}, s['messages_lost']
    # the injected ones are in the bag (identical copies once: the recorder keeps one)
    assert list(s['messages_from_elsewhere']) == [topic]
    assert 1 <= s['messages_from_elsewhere'][topic] <= count
    # the README's fault table: a bad sample stops the procedure within 100 ms (a burst is
    # told from re-sends only once its copies have arrived: logged, not asserted)
    if fault != 'burst':
        assert_latency(f'{fault} on {topic}', latency, lost=0, reason=reason.split(':')[0])
    else:
        log_measurement(f'{fault} on {topic}', latency, lost=0, reason=reason.split(':')[0])


# --- sensor dropout ------------------------------------------------------------------------

DROPOUT = """
/**:
  ros__parameters:
    scenario:
      duration: {duration}
    sim:
      post_break_duration: {post_break}
    faults:
      fbg_dropout_start: {start}
      fbg_dropout_duration: {length}
"""


@pytest.mark.graph       # lockstep result, no timing claim: beside the other lane
def test_dropout_in_lockstep_breaks_at_the_same_time_as_in_process(tmp_path):
    """Lockstep: the dropout is part of the sample schedule; the supervisor sees it only
    from the stamps (sim time) and breaks exactly where the in-process simulation does."""
    from coil_deploy.core.params.table import load_scenario
    from coil_deploy.core.loop.simulation import run
    files = [CONFIG / 'r3a_force_regulation.yaml', override(tmp_path, 'dropout.yaml', DROPOUT.format(
        duration=1.6, post_break=0.25, start=1.0, length=0.2)),
             override(tmp_path, 'patient.yaml', PATIENT)]
    expected = run(load_scenario(files))
    g = Graph(tmp_path, files, *RULE_GRAPH)
    code = g.finish()
    assert code == 3, g.err
    s = g.summary
    assert s['break']['reason'] == expected.break_reason
    assert s['break']['time'] == pytest.approx(expected.break_time, abs=1e-9)
    assert expected.break_reason.startswith('sensor_stale') and FBG in expected.break_reason
    assert s['messages_lost'] == {}
    log_measurement('FBG dropout 0.2 s (lockstep)', 1e3 * (expected.break_time - 0.998) - 100.0,
                    note='sim time beyond the 100 ms sensor_timeout', lost=0)
    # no FBG sample stamped inside the dropout was published
    st = g.bag.joint_states.stamp
    assert not ((st >= 1.0 - 1e-9) & (st < 1.2 - 1e-9)).any()


@pytest.mark.graph       # lockstep result, no timing claim: beside the other lane
def test_reset_is_refused_while_the_stream_is_silent_and_accepted_after(tmp_path):
    """Lockstep, a 3 s FBG dropout from 3.5 s (R3-A settled): the break comes at 3.6 s;
    /safety/reset called while the sim clock is inside the dropout is refused with the
    stale stream named; called once samples flow again, it is accepted and /safety/break
    goes false."""
    start, length = 3.5, 3.0
    files = [CONFIG / 'r3a_force_regulation.yaml', override(tmp_path, 'dropout.yaml', DROPOUT.format(
        duration=start + length + 2.0, post_break=length + 1.5, start=start, length=length)),
        override(tmp_path, 'patient.yaml', PATIENT)]
    g = Graph(tmp_path, files, *RULE_GRAPH)
    p = g.probe
    if not p.wait(lambda: p.broken_since() is not None or g.proc.poll() is not None, 90.0):
        g.fail('no break')
    assert p.wait(lambda: p.break_reasons, 5.0)
    assert p.break_reasons[0].startswith('sensor_stale') and FBG in p.break_reasons[0]
    # the probe's /clock can trail the latched break (a CI run: clock 3.402 s when the
    # break of 3.6 s was seen): call once its clock has reached the break
    assert p.wait(lambda: p.clock >= start + 0.1, 10.0), p.clock
    before = p.clock
    refused = p.reset()
    after_call = p.clock
    assert start < before and after_call < start + length, (before, after_call)  # inside it
    assert not refused.success and 'sensor_stale' in refused.message, refused.message
    g.wait_clock(start + length + 0.2)
    accepted = p.reset()
    assert accepted.success, accepted.message
    assert p.wait(lambda: p.breaks[-1][1] is False, 5.0)
    code = g.finish()
    assert code == 3, g.err
    assert g.summary['break']['time'] == pytest.approx(start + 0.1, abs=1e-9)


# a realtime run with more late plant ticks than this was not real time (a run of this test
# that met the README's realtime figures had 0.001-0.007)
LATE_NOT_REALTIME = 0.05


def test_dropout_in_realtime_breaks_on_wall_time(tmp_path):
    """Realtime: the FBG stream stops for 0.5 s at 1 s; the supervisor's wall-time check
    (here a 0.25 s timeout: this 2-core machine stalls a realtime node for up to ~120 ms)
    breaks inside the dropout. A realtime run on this machine may break earlier for a
    load-made reason (an overshoot, see test_graph): then it is run again, at most 3 times,
    and the earlier reasons are reported. At SCHED_FIFO 50, as the README asks for
    realtime here: at normal priority a fresh-clone CI run (2026-12-19) gave 2 of 3
    attempts a loop that was not real time (late fraction 0.15) and one an overshoot."""
    start, length, timeout = 1.0, 0.5, 0.25
    earlier = []
    for attempt in range(3):
        run_dir = tmp_path / f'attempt{attempt}'
        run_dir.mkdir()
        files = [CONFIG / 'r3a_force_regulation.yaml', override(run_dir, 'dropout.yaml', DROPOUT.format(
            duration=start + length + 1.0, post_break=0.5, start=start, length=length)
            + f'    supervisor:\n      sensor_timeout: {timeout}\n')]
        g = Graph(run_dir, files, '--realtime', '--rt-priority', '50')
        p = g.probe
        if not p.wait(lambda: p.broken_since() is not None or g.proc.poll() is not None, 60.0):
            g.fail('no break')
        t_seen = p.broken_since()
        if t_seen is None:
            # the run ended with no break: only a run that was not real time may miss the
            # dropout (README, known limitations: owed ticks integrated in bursts make the
            # gap look shorter; a CI run); a real-time one that misses it fails here
            g.finish()
            late = ((g.summary or {}).get('latency') or {}).get('at_plant', {}).get(
                'late_tick_fraction')
            assert late is not None and late > LATE_NOT_REALTIME, \
                f'the dropout was missed by a run that was real time (late fraction {late})'
            earlier.append(f'no break: the run was not real time (late fraction {late:.2f})')
            continue
        assert p.wait(lambda: p.break_reasons, 5.0)
        reason = p.break_reasons[0]
        t0 = p.fbg_arrivals[0][1]
        # this process, at normal priority beside a SCHED_FIFO graph, can be a second
        # behind: the last sample before the dropout is known once one after it is in
        # (measured: a sample sent at 0.18 s arrived here at 1.12 s)
        p.wait(lambda: p.fbg_arrivals[-1][1] >= t0 + start + length, 10.0)
        before = [a for a, st in p.fbg_arrivals if st < t0 + start]
        g.finish()
        if reason.startswith('sensor_stale') and FBG in reason and 'wall time' in reason:
            break
        earlier.append(reason)
    else:
        pytest.fail(f'no dropout break in 3 realtime runs: {earlier}')
    gap = float(re.search(r'for ([0-9.]+) s', reason).group(1))
    assert timeout <= gap, reason                   # after the timeout
    # inside the dropout: the silence beyond the timeout is a detection latency, held to
    # length - timeout in make faults (latency_bound); a lagging realtime loop on a loaded
    # machine sees a longer silence than the dropout was (here, once: 0.632 s for 0.5 s)
    assert 1e3 * (gap - timeout) < latency_bound(1e3 * (length - timeout)), reason
    log_measurement('FBG dropout 0.5 s (realtime)', 1e3 * (t_seen - max(before)) - 1e3 * timeout,
                    note=f'beyond the {timeout * 1e3:.0f} ms sensor_timeout; earlier runs: '
                         f'{earlier}')


# --- SIGINT / SIGTERM to bringup ---------------------------------------------------------------

@pytest.mark.graph       # lockstep result, no timing claim: beside the other lane
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_loses_nothing(tmp_path, sig):
    g = Graph(tmp_path, deploying(tmp_path, patient=True))
    g.wait_clock(1.5)
    g.proc.send_signal(sig)
    code = g.finish(timeout=60.0)
    assert code == 1, g.err                  # interrupted
    assert 'interrupted' in g.err
    s, bag = g.summary, g.bag
    assert s['outcome'] == 'interrupted'
    assert_clean_stop(s)
    nodes = s['published_messages']['nodes']
    assert len(nodes) == 6, sorted(nodes)
    assert s['messages_lost'] == {}, s['messages_lost']
    published = s['published_messages']['total']
    assert set(published) - set(s['recorded_messages']) == {'/parameter_events'}
    for topic, n in s['recorded_messages'].items():
        assert published.get(topic, 0) == n, (topic, published.get(topic), n)
    # the bag file itself (not only the recorder's counters) holds them
    for topic, n in bag.message_counts.items():
        assert published.get(topic) == n, (topic, published.get(topic), n)
    assert bag.contact_force.stamp.max() >= 1.5               # it was mid-run
    log_measurement(f'{signal.Signals(sig).name} to bringup', None,
                    messages=int(sum(bag.message_counts.values())), lost=0)


# --- a scenario designed to break ---------------------------------------------------------------

@pytest.mark.graph       # lockstep result, no timing claim: beside the other lane
def test_half_beta_breaks_through_the_graph_where_the_thesis_expects(tmp_path):
    """R4-A with beta*/2 (scenarios.md): the base is too slow, the target leaves C_join
    at 9.968 s; the graph breaks there for that reason, exactly as in-process."""
    from coil_deploy.core.params.table import load_scenario
    from coil_deploy.core.loop.simulation import run
    files = [CONFIG / 'r4a_deployment_half_beta.yaml', override(tmp_path, 'patient.yaml', PATIENT)]
    expected = run(load_scenario(files))
    g = Graph(tmp_path, files, *RULE_GRAPH)
    code = g.finish(timeout=240.0)
    assert code == 3, g.err
    s = g.summary
    assert s['break']['time'] == pytest.approx(9.968, abs=1e-9) == expected.break_time
    assert s['break']['reason'] == expected.break_reason
    assert s['break']['reason'].startswith('target_outside_c_join')
    assert s['messages_lost'] == {}
