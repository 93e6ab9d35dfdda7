"""Running the node graph as processes: start, connect, record, monitor, stop.

Used by launch_scripts/bringup.py (the user's entry point) and the graph tests.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from coil_deploy.app.progress import Progress
from coil_deploy.contract.exit_codes import EXIT_BREAK, EXIT_COMPLETED, EXIT_FAILURE, EXIT_INVALID
from coil_deploy.contract.graph import NODE_NAMES, WIRING, launches
from coil_deploy.core.safety.writers import gid_hex, gid_key
from coil_deploy.core.params.views import params

CONNECT_TIMEOUT_S = 60.0
# at the end: how long the recorder may take to write what the nodes delivered to it
RECORDER_FLUSH_S = 10.0
# ... and the lull after which nothing more is coming (lockstep; realtime: 0.3 s)
RECORDER_LULL_S = 1.0


_domain_locks: dict[int, object] = {}


_claims = {'next': None, 'last': None}   # where this process's next pick starts; its last


PF_EXITING = 0x4            # include/linux/sched.h: the task is getting shut down


def _exiting(pid: int) -> bool:
    """Whether process ``pid`` is in its exit (PF_EXITING in /proc/<pid>/stat's flags; its
    main thread sets it first thing in do_exit)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            stat = f.read()
    except OSError:
        return False
    fields = stat[stat.rindex(')') + 2:].split()    # (the name may hold spaces)
    return bool(int(fields[6]) & PF_EXITING)        # field 9, flags


def claim_domain_id(preferred: int | None = None) -> int:
    """A ROS_DOMAIN_ID held for this process by a lock file, so that concurrent runs and
    tests on this machine never share one. An id given by the user is kept (and locked
    if free, so automatic picks avoid it); otherwise a free one from 1..101, never the one
    this process claimed last: a test process runs graph after graph, and a straggler
    of the previous graph (a node still shutting down after a kill test) was discovered
    by the next one on the same id, pinned as the plant's writer, and the real plant's
    writer broke the run as a foreign_publisher (make faults, 2026-12-18). The next pick
    starts 7 ids after the last claimed one (7: coprime to 101) and skips that one: a
    fixed step from the process id gave the same id three times in a row when the ids
    after it were held (fresh-clone CI, 2026-12-23: [70, 77, 100, 100, 100] with 80..99
    held by test_package's processes of the same worker)."""
    import fcntl
    start = os.getpid() if _claims['next'] is None else _claims['next']
    ring = ((start + i) % 101 + 1 for i in range(101))
    candidates = [preferred] if preferred is not None else \
        [d for d in ring if d != _claims['last']]
    for domain in candidates:
        f = open(f'/tmp/coil_deploy_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            if preferred is not None:
                return preferred           # the user's choice stands; another run holds it
            continue
        _domain_locks[domain] = f          # held until this process exits
        if preferred is None:
            _claims['next'], _claims['last'] = domain + 6, domain
        return domain
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..101')


def release_domain_id(domain: int) -> None:
    """Give a claimed ROS_DOMAIN_ID back (a test process runs many graphs one after the
    other; 101 ids are not many)."""
    f = _domain_locks.pop(domain, None)
    if f is not None:
        f.close()                          # closing releases the flock


@dataclass
class Result:
    outcome: str = 'unknown'         # completed | break | unknown
    failed: bool = False
    invalid: bool = False
    message: str = ''
    wall_time: float = 0.0
    sim_time: float = 0.0
    exit_codes: dict = field(default_factory=dict)


STOP_TIMEOUT_S = 20.0


class GraphRun:
    def __init__(self, scenario, scenario_files: Sequence[Path], out: Path,
                 realtime: bool = False, record: bool = True, rt_priority: int = 0,
                 composed: str | None = None) -> None:
        self.scenario, self.files, self.out = scenario, list(scenario_files), Path(out)
        self.realtime, self.record = realtime, record
        # issue 13: SCHED_FIFO priority of every node (0: off); composition (graph.py)
        self.rt_priority, self.composed = rt_priority, composed
        # Fast DDS defaults of this process and of the nodes it starts (they inherit it)
        from coil_deploy.ros.qos import use_dds_profiles
        use_dds_profiles()
        self.hosts: dict[str, str] = {}     # node -> the process (executable) running it
        self.resident_kib: dict[str, int] = {}
        self.cpu_s: dict[str, float] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.lost: dict[str, int] = {}
        self.context = None
        self.executor = None
        self.recorder = None
        self.monitor = None
        self._spin_thread = None

    # -- processes ---------------------------------------------------------------------
    def _start_processes(self) -> None:
        logs = self.out / 'logs'
        logs.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PYTHONUNBUFFERED='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        for launch in launches(self.files, self.realtime, self.record, self.rt_priority,
                               self.composed):
            self.hosts.update({n: launch.executable for n in launch.runs()})
            log = open(logs / f'{launch.executable}.log', 'w')
            self.procs[launch.executable] = subprocess.Popen(
                launch.argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                start_new_session=True)
            log.close()

    def _sample_resident(self, every_s: float = 1.0) -> None:
        """VmRSS of every node process (/proc/<pid>/status), once a second: the last
        sample, near the end of the run, is summary.json's resident_mb."""
        now = time.monotonic()
        elapsed = now - getattr(self, '_rss_at', 0.0)
        if elapsed < every_s:
            return
        self._rss_at = now
        for name, p in self.procs.items():
            try:
                with open(f'/proc/{p.pid}/status', encoding='ascii') as f:
                    kib = next(int(line.split()[1]) for line in f if line.startswith('VmRSS:'))
                with open(f'/proc/{p.pid}/stat', encoding='ascii') as f:
                    fields = f.read().rsplit(')', 1)[1].split()
            except (OSError, StopIteration, ValueError):
                continue                   # exited: keep its last sample
            self.resident_kib[name] = kib
            # user + system CPU time (clock ticks): where the graph's time goes
            cpu = (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
            if self.rt_priority and self.realtime and name in self.cpu_s:
                self._spin_check(name, p.pid, (cpu - self.cpu_s[name]) / elapsed)
            self.cpu_s[name] = cpu

    def _spin_check(self, name: str, pid: int, busy: float) -> None:
        """The backstop of ros/realtime.py SpinGuard, from outside (the kernel's RT
        throttling leaves this process 50 ms a second): a node process on SCHED_FIFO busy
        above 95 % of a CPU for 3 s in a row is put back on normal scheduling."""
        over = self.__dict__.setdefault('_over', {})
        over[name] = over.get(name, 0) + 1 if busy > 0.95 else 0
        if over[name] == 3:
            for tid in os.listdir(f'/proc/{pid}/task'):
                try:
                    os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            print(f'warning: {name} used {busy:.0%} of a CPU for 3 s on SCHED_FIFO: put '
                  'back on normal scheduling (it would starve the machine)', file=sys.stderr)

    def _dead(self) -> dict[str, int]:
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def _wait_dying(self, timeout: float = 2.0) -> None:
        """Wait (at most ``timeout``) for the node processes that are already exiting. A
        killed process is seen gone by its peers at the start of its exit (ros/bond.py,
        the death mutex), while the kernel may still be unmapping its memory for tens of
        ms: a run its loss ended can be over before the process can be reaped, and it
        must still count as lost (kill -9 safety_supervisor, make faults 2026-12-24)."""
        deadline = time.monotonic() + timeout
        for proc in self.procs.values():
            while proc.poll() is None and _exiting(proc.pid) and time.monotonic() < deadline:
                time.sleep(0.005)

    def _log_tail(self, name: str, lines: int = 3) -> str:
        try:
            text = (self.out / 'logs' / f'{name}.log').read_text().strip().splitlines()
        except OSError:
            return ''
        return ' | '.join(text[-lines:])

    def _stop_processes(self) -> dict[str, int]:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        # a node first waits (<= 2 s) until its messages are acknowledged, then exits
        deadline = time.monotonic() + STOP_TIMEOUT_S
        self.killed = []
        for name, p in self.procs.items():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f'warning: {name} did not exit within {STOP_TIMEOUT_S:.0f} s of SIGINT: '
                      'killed', file=sys.stderr)
                self.killed.append(name)
                p.kill()
                p.wait()
        return {n: p.returncode for n, p in self.procs.items()}

    # -- ROS side ----------------------------------------------------------------------
    def _start_ros(self) -> None:
        import rclpy
        from coil_deploy.ros.monitor import Monitor
        from rclpy.experimental import EventsExecutor
        from coil_deploy.contract.topics import BOND_ORCHESTRATOR
        from coil_deploy.ros.bond import BondServer
        # the plant stops the procedure on its own when this process (orchestrator and
        # recorder) dies: it watches this bond (ros/bond.py)
        self.bond = BondServer(BOND_ORCHESTRATOR)
        if self.realtime and self.rt_priority:
            # this process stays on normal scheduling (below), but its death must be seen
            # at once, and the mutex is released in its holder thread's own exit: killed
            # with -9 beside the SCHED_FIFO graph, once not before the socket closed, 102 ms
            # after the kill (a 133 ms stop, 2026-12-24)
            refused = self.bond.prioritise(min(99, self.rt_priority + 1))
            if refused:
                print(f'warning: {refused}', file=sys.stderr, flush=True)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.monitor = Monitor(self.context, use_sim_time=not self.realtime)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.monitor)
        if self.record:
            from coil_deploy.ros.nodes.recorder import Recorder
            self.recorder = Recorder(str(self.out / 'bag'), context=self.context,
                                     use_sim_time=not self.realtime, realtime=self.realtime)
            self.executor.add_node(self.recorder)
        # The recorder and monitor stay on normal scheduling with --rt-priority: recording
        # every topic keeps a CPU busy, and a SCHED_FIFO thread that never sleeps makes the
        # kernel throttle all RT threads on its CPU for 50 ms a second
        # (sched_rt_runtime_us): the plant loop then missed ~50 ms each second (measured)
        self._stop_spin = False
        self._spin_thread = threading.Thread(target=self._spin, daemon=True)
        self._spin_thread.start()

    def _spin(self) -> None:
        import rclpy
        try:
            while rclpy.ok(context=self.context) and not self._stop_spin:
                self.executor.spin_once(timeout_sec=0.1)
        except Exception as exc:
            if not self._stop_spin:        # not the shutdown at the end: say so
                print(f'error: the recorder/monitor executor stopped: '
                      f'{type(exc).__name__}: {exc}', file=sys.stderr, flush=True)

    def missing(self) -> list[str]:
        """The endpoints of WIRING (and the recorder's) and the /plant/start service not
        yet matched, readable; [] once the graph is connected."""
        m = self.monitor
        out = []
        for topic, (pubs, subs) in WIRING.items():
            if self.realtime and topic == '/clock':
                continue
            have_pubs = {i.node_name for i in m.get_publishers_info_by_topic(topic)}
            have_subs = {i.node_name for i in m.get_subscriptions_info_by_topic(topic)}
            want_subs = set(subs) | ({'recorder'} if self.record else set())
            out += [f'{n} publishing {topic}' for n in sorted(set(pubs) - have_pubs)]
            out += [f'{n} subscribing {topic}' for n in sorted(want_subs - have_subs)]
        if not m.start_client.service_is_ready():
            out.append('plant_simulator serving /plant/start')
        if self.record and not out:
            # the recorder's own readers (its graph can show a writer it has not matched:
            # a tick-0 sample sent meanwhile would be missing from the bag)
            from coil_deploy.ros.inputs import unmatched_readers
            out += [f'recorder reading {u}' for u in unmatched_readers(
                self.recorder, self.recorder.subscriptions_by_topic, 'shown')]
        return out

    def _connected(self) -> bool:
        return not self.missing()

    managed_up = False          # configured and activated (start_plant does it first)

    def transition_all(self, transition: str, timeout: float) -> str | None:
        """Drive every node of the graph through ``transition``; None on success, else
        which node refused and why. 'configure' goes to every node at once (it only
        creates endpoints; each node's takes about 0.1 s, in its own process); every other
        transition in NODE_NAMES order (the plant last: every subscriber of its /clock and
        sensors is active before it)."""
        t0 = time.monotonic()
        missing = self.monitor.lifecycle_missing(NODE_NAMES, timeout)
        if missing:
            return (f'no lifecycle service (~/change_state) of {", ".join(missing)} after '
                    f'{timeout:.0f} s')

        def drive(name: str) -> str | None:
            return self.monitor.lifecycle(name, transition,
                                          max(5.0, timeout - (time.monotonic() - t0)))
        if transition == 'configure':
            from concurrent.futures import ThreadPoolExecutor
            with ThreadPoolExecutor(max_workers=len(NODE_NAMES)) as pool:
                problems = list(pool.map(drive, NODE_NAMES))
            return next((p for p in problems if p), None)
        for name in NODE_NAMES:
            problem = drive(name)
            if problem:
                return problem
        return None

    def execute(self, interrupted: threading.Event, timeout: float | None = None) -> Result:
        v = self.scenario.values
        p = params(v)
        duration = p.scenario.duration + p.sim.post_break_duration
        limit = timeout if timeout is not None else 20.0 * duration + 60.0
        res = Result()
        self._start_processes()
        self._start_ros()
        t0 = time.monotonic()
        # Managed start-up (ros/managed.py): configure every node, wait until every
        # endpoint of the wiring is matched, then activate them, plant last
        problem = None if self.managed_up else self.transition_all('configure',
                                                                   CONNECT_TIMEOUT_S)
        if problem:
            dead = self._dead()
            if dead:
                return self._early_exit(res, dead)
            res.failed, res.message = True, f'lifecycle: {problem}'
            return res
        while not self._connected():
            dead = self._dead()
            if dead:
                return self._early_exit(res, dead)
            if interrupted.is_set() or time.monotonic() - t0 > CONNECT_TIMEOUT_S:
                res.failed = True
                res.message = ('interrupted' if interrupted.is_set() else
                               f'graph not connected after {CONNECT_TIMEOUT_S:.0f} s')
                return res
            time.sleep(0.05)
        # (no settling sleep: each node's activation waits until its own readers and
        # writers have matched, on their own side, ros/managed.py)
        problem = None if self.managed_up else self.transition_all('activate',
                                                                   CONNECT_TIMEOUT_S)
        if problem:
            res.failed, res.message = True, f'lifecycle: {problem}'
            return res
        self.managed_up = True
        problem = self.monitor.start_plant()
        if problem:
            res.failed, res.message = True, problem
            return res
        progress = Progress(p.scenario.name, p.scenario.duration, unit='s')
        t_start = time.monotonic()
        try:
            while not self.monitor.finished.is_set():
                progress(self.monitor.sim_time)
                self._sample_resident()
                dead = self._dead()
                self._scan_writers()
                self._name_intruder()
                if self.hosts.get('plant_simulator', 'plant_simulator') in dead:
                    # the supervisor breaks with plant_lost (the plant's bond closed): wait
                    # for it, then end the run as a break
                    deadline = time.monotonic() + 2.0
                    while self.monitor.break_info() is None and time.monotonic() < deadline:
                        time.sleep(0.02)
                    self.lost.update({n: c for n, c in dead.items() if n not in self.lost})
                    brk = self.monitor.break_info() or {}
                    if str(brk.get('reason', '')).startswith('plant_lost'):
                        self.plant_lost = True
                        print(f"warning: the plant exited during the run (code "
                              f"{dead.get('plant_simulator')}): {brk['reason']}",
                              file=sys.stderr)
                        break
                    res.failed = True
                    res.message = 'the plant exited during the run: ' + ', '.join(
                        f'{n} (exit {c}: {self._log_tail(n, 1)})' for n, c in dead.items())
                    break
                for n, c in dead.items():           # a lost node: the supervisor breaks
                    if n not in self.lost:
                        self.lost[n] = c
                        print(f'warning: {n} exited (code {c}) during the run',
                              file=sys.stderr)
                if interrupted.is_set():
                    res.failed, res.message = True, 'interrupted: graph stopped, bag kept'
                    break
                if time.monotonic() - t_start > limit:
                    res.failed, res.message = True, f'wall-time limit {limit:.0f} s exceeded'
                    break
                time.sleep(0.02)
        finally:
            progress.done()
        # the run may end at once on a foreign writer (lockstep plant): up to 1 s more to
        # name an intruder the break gave only by GID (the graph learns names late)
        deadline = time.monotonic() + 1.0
        while not self._name_intruder() and time.monotonic() < deadline:
            time.sleep(0.02)
        res.wall_time = time.monotonic() - t_start
        self._wait_dying()
        for n, c in self._dead().items():       # one that died as the run ended (its loss
            self.lost.setdefault(n, c)          # ended it: the dead-man switch, say)
        if interrupted.is_set() and not self.monitor.finished.is_set():
            # end the procedure at the plant first (it reports its last tick), then drain
            # the recorder up to it, then stop the nodes: nothing in flight is lost
            if self.monitor.stop_plant():
                self.monitor.finished.wait(5.0)
        self._drain()
        res.sim_time = self.monitor.sim_time
        res.outcome = self.monitor.outcome or ('break' if getattr(self, 'plant_lost', False)
                                               else 'interrupted' if interrupted.is_set()
                                               else 'unknown')
        return res

    def _scan_writers(self, period: float = 0.2) -> None:
        """Every ``period`` s: publishers of the design.md topics that the wiring does not
        allow (contract/sros2_policy.py), by topic, for summary.json ('intruders')."""
        now = time.monotonic()
        if now - getattr(self, '_scanned', 0.0) < period:
            return
        self._scanned = now
        from coil_deploy.contract.sros2_policy import publishers_of
        from coil_deploy.contract.topics import TOPICS
        found = self.__dict__.setdefault('intruders', {})
        for topic in TOPICS:
            allowed = set(publishers_of(topic.name))
            for info in self.monitor.get_publishers_info_by_topic(topic.name):
                if info.node_name.startswith('_NODE_NAME_UNKNOWN'):
                    continue                # (named at the next scan)
                if info.node_name not in allowed:
                    who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    self.__dict__.setdefault('_writer_names', {})[
                        gid_hex(gid_key(bytes(info.endpoint_gid)))] = who
                    if who not in found.setdefault(topic.name, []):
                        found[topic.name].append(who)

    def _name_intruder(self) -> bool:
        """A foreign_publisher break that could only give the intruder's GID (the node
        that broke had not learnt its name yet: measured up to > 300 ms under load): name
        it from this process's graph, re-read every loop until it is (the summary's
        break reason then says both)."""
        brk = self.monitor.break_info()
        reason = str((brk or {}).get('reason', ''))
        m = re.search(r'an unknown writer \(GID ([0-9a-f]+)\)', reason)
        if m is None:
            return True                     # nothing to name
        self._scan_writers(period=0.0)
        who = getattr(self, '_writer_names', {}).get(m.group(1))
        if who is not None:
            brk['reason'] = reason.replace(
                m.group(0), f'node {who} (GID {m.group(1)}; named by the orchestrator)')
        return who is not None

    def _intruders(self) -> dict:
        """The scan's intruders and the nodes' findings (a writer that came and went
        between two scans is still named by the node that saw it)."""
        out = {t: list(w) for t, w in getattr(self, 'intruders', {}).items()}
        for topic, found in sorted(getattr(self.monitor, 'intruders', {}).items()):
            out.setdefault(topic, []).extend(sorted(found - set(out.get(topic, []))))
        for topic, found in out.items():    # a writer named later: not again by GID
            out[topic] = [w for w in found if not (w.startswith('an unknown writer (GID ')
                          and any(w[len('an unknown writer '):] in o for o in found
                                  if o != w))]
        return out

    def _drain(self, timeout: float = 30.0) -> None:
        """Wait until the recorder has written /clock up to the plant's final tick: the
        plant may run up to sim.recorder_lag ahead, and stopping the nodes earlier would
        lose what is still in flight."""
        if self.recorder is None or self.realtime:
            return
        report = getattr(self.monitor, 'plant_report', None) or {}
        if 'tick' not in report:
            return
        h_ns = int(round(params(self.scenario.values).sim.time_step * 1e9))
        final_ns = int(report['tick']) * h_ns
        deadline = time.monotonic() + timeout
        while self.recorder.last_clock_ns < final_ns and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)                    # the same tick's other topics

    def _early_exit(self, res: Result, dead: dict[str, int]) -> Result:
        bad = {n: c for n, c in dead.items() if c == EXIT_INVALID}
        if bad:
            res.invalid = True
            res.message = '; '.join(self._log_tail(n, 1) for n in bad)
        else:
            res.failed = True
            res.message = 'node(s) exited at start-up: ' + ', '.join(
                f'{n} (exit {c}: {self._log_tail(n)})' for n, c in dead.items())
        return res

    def stop(self) -> None:
        """The node processes stopped, the bag written and closed: what the summary needs.
        DDS stays up until ``close_ros``."""
        if getattr(self, 'bond', None) is not None:
            self.bond.close()               # an orderly stop: the nodes are told first
        codes = self._stop_processes()
        self.exit_codes = codes
        if self.recorder is not None:
            self._flush_recorder()
            self.recorder.close()

    def close_ros(self, code: int) -> None:
        """Tear this process's DDS participant down, within lifecycle.teardown_timeout's
        default beyond the executor's own 4 s: a teardown that hangs (rclpy's destroy calls
        do in the nodes, about 1 in 50 stops here) has its stacks printed and the process
        exits with ``code``, the run's, all the same (ros/exit_watchdog.py). Called once
        the summary is written: a `make faults` bringup.py whose run had ended did not exit
        within 150 s, and wrote no summary (2026-12-20; where it hung was not captured)."""
        from coil_deploy.ros.exit_watchdog import ExitDeadline, teardown_timeout_default
        with ExitDeadline(teardown_timeout_default() + 4.0, code=code):
            if self.executor is not None:
                self._stop_spin = True
                self._spin_thread.join(timeout=2.0)
                self.executor.shutdown(timeout_sec=2.0)
            if self.context is not None:
                import rclpy
                rclpy.try_shutdown(context=self.context)

    def _flush_recorder(self, timeout: float = RECORDER_FLUSH_S) -> None:
        """Each node waited for the recorder's acknowledgements before exiting; what was
        acknowledged may still be queued in the recorder's reader: write it all. In
        lockstep every recorded topic is reliable, so the recorder waits until it holds
        what the nodes say they published (their last log line); a 0.3 s lull was taken
        for the end before, and a loaded CI run closed the bag 62 samples short of the
        plant's last ticks. Realtime (best-effort readers) and nodes that did not report:
        until nothing has come for 0.3 s."""
        rec = self.recorder
        expected = {} if self.realtime else {
            t: n for t, n in self.published_messages().get('total', {}).items()
            if t in rec.counts}
        quiet_since, last, deadline = time.monotonic(), -1, time.monotonic() + timeout
        while time.monotonic() < deadline:
            if expected and all(rec.counts.get(t, 0) >= n for t, n in expected.items()):
                return
            total = sum(rec.counts.values()) + rec.duplicates
            if total != last:
                quiet_since, last = time.monotonic(), total
            elif time.monotonic() - quiet_since > (RECORDER_LULL_S if expected else 0.3):
                return                  # nothing more is coming
            time.sleep(0.02)

    # -- summary -------------------------------------------------------------------------
    def published_messages(self) -> dict:
        """What each node said it published (its last log line, nodes.common
        .flush_publishers), and the totals per topic; nodes that did not exit cleanly
        are missing."""
        import json
        per_node, total = {}, {}
        for name in self.procs:
            try:
                lines = (self.out / 'logs' / f'{name}.log').read_text().splitlines()
            except OSError:
                continue
            for line in reversed(lines):
                if line.startswith('published messages: '):
                    per_node[name] = json.loads(line[len('published messages: '):])
                    for t, n in per_node[name]['counts'].items():
                        total[t] = total.get(t, 0) + n
                    break
        return {'nodes': per_node, 'total': total} if per_node else {}

    def summarise(self, res: Result) -> dict | None:
        from coil_deploy.analysis.graph_summary import summary_from_bag
        v = self.scenario.values
        p = params(v)
        mode = 'realtime' if self.realtime else 'lockstep'
        extra = {'scenario_files': [str(p) for p in self.files],
                 'domain_id': int(os.environ.get('ROS_DOMAIN_ID', '0')),
                 'exit_codes': getattr(self, 'exit_codes', {}),
                 'failure': res.message if res.failed else None,
                 'lost_nodes': dict(self.lost),
                 # publishers the wiring does not allow, seen on the graph during the run
                 # (their samples are in the bag: the evidence; messages_from_elsewhere)
                 'intruders': self._intruders(),
                 'killed_at_stop': list(getattr(self, 'killed', []))}
        extra['processes'] = {exe: [n for n, h in self.hosts.items() if h == exe]
                              for exe in self.procs}
        extra['rt_priority'] = self.rt_priority
        if self.resident_kib:
            extra['resident_mb'] = {'total': round(sum(self.resident_kib.values()) / 1024, 1),
                                    'per_process': {n: round(k / 1024, 1) for n, k in
                                                    self.resident_kib.items()}}
            extra['cpu_s'] = {n: round(c, 2) for n, c in self.cpu_s.items()}
        setup = (getattr(self.monitor, 'plant_report', None) or {}).get('realtime_setup')
        if setup:
            extra['plant_loop_setup'] = setup
        published = self.published_messages()
        if published:
            extra['published_messages'] = published
        if self.recorder is not None:
            extra['recorded_messages'] = dict(self.recorder.counts)
            extra['repeats_dropped'] = self.recorder.duplicates
            unreported = sorted(set(self.procs) - set(published.get('nodes', {})))
            if not published:
                pass                        # the nodes run elsewhere (start_plant)
            elif not unreported:
                # reliable topics: every message a node published (re-sends apart) is in
                # the bag. Not counted when a node did not report (killed: what it had
                # not yet delivered is gone with it)
                rec = self.recorder.counts
                extra['messages_lost'] = {t: n - rec[t] for t, n in published['total'].items()
                                          if t in rec and n > rec[t]}
                # more in the bag than the nodes published: another publisher on the topic
                extra['messages_from_elsewhere'] = {
                    t: rec[t] - published['total'].get(t, 0) for t in rec
                    if rec[t] > published['total'].get(t, 0)}
            else:
                extra['messages_lost'] = None
                extra['unreported_nodes'] = unreported
            extra['latency'] = self.monitor.latency_stats()
            named = self.monitor.break_info()
            out = summary_from_bag(self.out / 'bag', v, mode, res.wall_time, res.outcome,
                                   extra, seen_break=named)
            if out.get('break') and named and 'an unknown writer (GID' in out['break'][
                    'reason'] and 'an unknown writer (GID' not in named['reason']:
                out['break']['reason'] = named['reason']     # the intruder named later
            return out
        return {'scenario': p.scenario.name, 'mode': mode, 'outcome': res.outcome,
                'break': self.monitor.break_info(), 'wall_time_s': res.wall_time,
                'simulated_time_s': res.sim_time,
                'real_time_factor': res.sim_time / res.wall_time if res.wall_time else None,
                **extra}


def conclude(run: 'GraphRun', result: Result, scenario, out: Path, record: bool,
             report: bool, interrupted: threading.Event,
             early: tuple[int, str] | None = None) -> int:
    """After ``run.stop()`` (the node processes stopped, the bag closed): the summary and
    the report (finish_run), or the early exit ``early`` (exit code, error), then this
    process's DDS torn down last, within its deadline (GraphRun.close_ros); the exit code.
    Shared by bringup.py and start_plant."""
    code = EXIT_FAILURE
    try:
        if early is not None:
            code, message = early
            print(f'error: {message}', file=sys.stderr)
        else:
            code = finish_run(run, result, scenario, out, record=record, report=report,
                              interrupted=interrupted)
    finally:
        run.close_ros(code)
    return code


def finish_run(run: 'GraphRun', result: Result, scenario, out: Path, record: bool,
               report: bool, interrupted: threading.Event) -> int:
    """After a graph run: summary.json, the report, the outcome line, the exit code
    (0 completed, 3 break, 1 failure or interrupted). Shared by bringup.py and
    start_plant (the graph started elsewhere)."""
    import json
    from coil_deploy.core.params.resolved import FILE_NAME, write_resolved_scenario
    v = scenario.values
    p = params(v)
    write_resolved_scenario(scenario, out / FILE_NAME)
    summary = run.summarise(result)
    if summary is not None:
        (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    if record and report and summary is not None:
        try:
            from coil_deploy.analysis.growth_report import write_growth_report
            from coil_deploy.analysis.figures import SceneModel, write_report
            write_report(out / 'bag', out / 'report', f_star=p.force.target,
                         f_max=p.force.max,
                         eps=p.base.epsilon if p.base.enabled else None,
                         model=SceneModel.from_scenario(scenario, str(out / FILE_NAME)))
            write_growth_report(scenario, out / 'report')   # Figs. 2-10, 2-11 (geometric)
        except Exception as exc:          # the run's outcome stands without its figures
            print(f'warning: report failed: {exc}', file=sys.stderr)
    if result.failed:
        print(f'error: {result.message}', file=sys.stderr)
        return EXIT_FAILURE
    line = f"{p.scenario.name}: {summary['outcome'] if summary else result.outcome}"
    if summary and summary.get('break'):
        line += f" at t = {summary['break']['time']:.3f} s ({summary['break']['reason']})"
    if summary and summary.get('real_time_factor'):
        line += f"; {summary['real_time_factor']:.2f}x real time ({summary['mode']})"
    print(line)
    lost = (summary or {}).get('messages_lost') or {}
    if lost and summary.get('mode') == 'realtime':
        kept = sum((summary.get('recorded_messages') or {}).values())
        print(f'warning: the bag holds {kept} of {kept + sum(lost.values())} messages: the '
              'realtime recorder reads best effort and never holds the graph back; it fell '
              'behind (README, "Recording in realtime")', file=sys.stderr)
    print(f'outputs in {out}/ (bag/, summary.json, report/, logs/)')
    if interrupted.is_set():
        return EXIT_FAILURE
    return EXIT_BREAK if result.outcome == 'break' else EXIT_COMPLETED
