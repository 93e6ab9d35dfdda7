"""Real-time practice (issue 13): absolute deadlines, SCHED_FIFO, a refusal that warns.

The deadline logic runs on a fake clock (no DDS); the OS side in child processes (this
machine permits SCHED_FIFO; a refusal is made by dropping CAP_SYS_NICE and RLIMIT_RTPRIO
to 0 in the child); one graph run checks that the node threads really are on SCHED_FIFO.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coil_deploy.ros.realtime import DeadlineLoop
from graph_helpers import BRINGUP, CONFIG, ROOT, duration_file

P = 1_000_000                         # 1 ms in ns
pytestmark = [pytest.mark.graph(alone=True), pytest.mark.timeout(600)]


class FakeClock:
    """Monotonic ns that moves only when the loop sleeps or a step 'works'; each sleep
    wakes ``jitter[i]`` ns after its deadline (0 when the list runs out)."""

    def __init__(self, start: int = 5 * P + 123, jitter=()) -> None:
        self.now, self.jitter, self.sleeps = start, list(jitter), []

    def clock(self) -> int:
        return self.now

    def sleep_until(self, deadline: int) -> None:
        self.sleeps.append(deadline)
        late = self.jitter.pop(0) if self.jitter else 0
        self.now = max(self.now, deadline) + late


def run_loop(passes: int, work=None, jitter=()):
    clock = FakeClock(jitter=jitter)
    dues = []

    def step(due: int) -> bool:
        dues.append(due)
        if work:
            clock.now += work.get(len(dues), 0)     # this pass takes that long
        return len(dues) < passes
    loop = DeadlineLoop(P, step, clock.clock, clock.sleep_until)
    loop.deadlines = []
    t0 = clock.now
    loop.run()
    return loop, dues, t0


def test_deadlines_are_absolute_no_drift():
    # every wake-up 0.4 ms late and 0.3 ms of work: a relative sleep would drift 0.7 ms
    # a pass; the absolute grid stays on t0 + n P
    loop, dues, t0 = run_loop(1000, work={i: 300_000 for i in range(1, 1001)},
                              jitter=[400_000] * 1000)
    assert loop.deadlines == [t0 + n * P for n in range(1, 1001)]
    assert dues == list(range(1, 1001))
    assert loop.deadline_misses == 0 and loop.passes == 1000
    assert max(loop.lateness_ns) == 400_000


def test_a_stall_is_one_deadline_miss_and_the_grid_goes_on():
    # pass 10 takes 3.5 periods: the next pass starts 2.5 periods late (a miss), does the
    # owed work at once (due jumps), then the grid continues where it was
    loop, dues, t0 = run_loop(20, work={10: 3 * P + P // 2})
    assert loop.deadline_misses == 1
    assert dues[:10] == list(range(1, 11)) and dues[10] == 13
    assert dues[11:] == list(range(14, 23))
    assert loop.deadlines[11:] == [t0 + n * P for n in range(14, 23)]


def test_late_by_less_than_a_period_is_not_a_miss():
    loop, _, _ = run_loop(5, jitter=[P - 1, P, P + 1, 0, 0])
    assert loop.deadline_misses == 1             # only the wake-up P + 1 ns late
    assert loop.lateness_ns[:3] == [P - 1, P, P + 1]


def test_the_loop_stops_on_its_event():
    clock = FakeClock()
    loop = DeadlineLoop(P, lambda due: loop.stop.set(), clock.clock, clock.sleep_until)
    loop.run()
    assert loop.passes == 1
    with pytest.raises(ValueError, match='period'):
        DeadlineLoop(0, lambda due: True)


PROBE = '''
import json, os, threading
from coil_deploy.ros.realtime import configure_thread, warning_once
out = {}
def loop():
    s = configure_thread(50)
    out.update(fifo=s.fifo, policy=os.sched_getscheduler(threading.get_native_id()),
               prio=os.sched_getparam(threading.get_native_id()).sched_priority,
               refused=s.refused, warnings=[w for w in (warning_once(s), warning_once(s)) if w])
t = threading.Thread(target=loop); t.start(); t.join()
out['main_policy'] = os.sched_getscheduler(0)
print(json.dumps(out))
'''


def probe(prefix=()):
    proc = subprocess.run([*prefix, sys.executable, '-c', PROBE], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_configure_thread_puts_that_thread_on_sched_fifo():
    got = probe()
    assert got['fifo'] and got['policy'] == os.SCHED_FIFO and got['prio'] == 50
    assert got['main_policy'] == os.SCHED_OTHER     # the thread, not the process
    assert got['refused'] == [] and got['warnings'] == []


REFUSE = ('setpriv', '--bounding-set', '-sys_nice', 'prlimit', '--rtprio=0:0')
needs_setpriv = pytest.mark.skipif(not (shutil.which('setpriv') and shutil.which('prlimit')),
                                   reason='setpriv/prlimit (util-linux) not installed')


@needs_setpriv
def test_a_refused_priority_gives_one_warning():
    got = probe(REFUSE)
    assert not got['fifo'] and got['policy'] == os.SCHED_OTHER
    assert len(got['warnings']) == 1                 # once per process
    text = got['warnings'][0]
    assert 'refused by the OS' in text and 'RLIMIT_RTPRIO 0' in text
    assert 'rtprio 99' in text and '--cap-add=sys_nice' in text


def _bringup(out: Path, files, *extra, prefix=()):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    env.pop('ROS_DOMAIN_ID', None)
    argv = [*prefix, sys.executable, str(BRINGUP), '--out', str(out), '--no-report']
    for f in files:
        argv += ['--scenario', str(f)]
    return subprocess.Popen(argv + list(extra), env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _threads(pid: int) -> list[tuple[int, int]]:
    """(policy, rt priority) of every thread of a process (/proc/PID/task/TID/stat,
    fields 41 and 40)."""
    out = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            stat = Path(f'/proc/{pid}/task/{tid}/stat').read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(')') + 2:].split()
        out.append((int(fields[38]), int(fields[37])))       # policy, rt_priority
    return out


def test_rt_priority_puts_every_node_thread_on_sched_fifo(tmp_path):
    files = [CONFIG / 'r3a_force_regulation.yaml', duration_file(tmp_path, 3.0)]
    proc = _bringup(tmp_path / 'run', files, '--realtime', '--rt-priority', '50')
    seen: dict[int, list] = {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            kids = subprocess.run(['pgrep', '-P', str(proc.pid)], capture_output=True,
                                  text=True).stdout.split()
            for pid in map(int, kids):
                try:
                    seen[pid] = _threads(pid)
                except OSError:
                    pass
            # the plant's loop thread (priority 51) is running: the run is under way
            if len(seen) >= 6 and any((1, 51) in t for t in seen.values()):
                break
            time.sleep(0.2)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(seen) == 6, seen
    for pid, threads in seen.items():
        # SCHED_FIFO is 1: every thread of every node process (executor and middleware)
        assert all(p == 1 for p, _ in threads), (pid, threads)
    assert sum((1, 51) in t for t in seen.values()) == 1     # the plant's physics loop
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['rt_priority'] == 50
    assert summary['plant_loop_setup'].startswith('SCHED_FIFO 51')
    at_plant = summary['latency']['at_plant']
    # (a realtime run on this loaded machine may break early: the loop still ran)
    assert at_plant['loop_passes'] > 100 and 'deadline_misses' in at_plant
    logs = tmp_path / 'run' / 'logs'
    for name in ('joint_controller', 'plant_simulator', 'safety_supervisor'):
        text = (logs / f'{name}.log').read_text()
        assert 'executor thread: SCHED_FIFO 50' in text and 'refused' not in text


@needs_setpriv
def test_refused_rt_priority_warns_once_per_node_and_the_run_goes_on(tmp_path):
    files = [CONFIG / 'r3a_force_regulation.yaml', duration_file(tmp_path, 1.0)]
    proc = _bringup(tmp_path / 'run', files, '--realtime', '--rt-priority', '50',
                    prefix=REFUSE)
    stdout, stderr = proc.communicate(timeout=240)
    assert proc.returncode in (0, 3), stderr          # completed or broke: it ran
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    # it went on at normal scheduling: the plant's loop ran and reported. How long it ran is
    # the machine's: realtime at normal priority on this 2-core machine breaks early for
    # load alone (README "Where the time goes"); a fresh-clone CI run saw 5 passes before a
    # sensor_stale break (2026-12-18), so no count is asserted beyond "it ran"
    assert summary['latency']['at_plant']['loop_passes'] >= 1
    assert summary['plant_loop_setup'].startswith('normal scheduling')
    for log in sorted((tmp_path / 'run' / 'logs').glob('*.log')):
        text = log.read_text()
        assert text.count('refused by the OS') == 1, (log.name, text[-2000:])


def test_spin_guard_demotes_a_process_that_never_sleeps():
    from coil_deploy.ros.realtime import SpinGuard
    t, cpu, demoted, warned = [0.0], [0.0], [], []
    guard = SpinGuard(warned.append, cpu_s=lambda: cpu[0], clock=lambda: t[0],
                      demote=lambda: demoted.append(True))

    def second(busy):
        t[0] += 1.0
        cpu[0] += busy
        return guard.check()
    # a loaded but sleeping process (60 %), then two busy seconds: nothing yet
    assert not any(second(b) for b in (0.6, 0.6, 1.0, 1.0, 0.5))
    assert not demoted
    assert [second(1.0) for _ in range(3)] == [False, False, True]
    assert demoted == [True] and len(warned) == 1 and 'withdrawn' in warned[0]
    assert second(1.0) and demoted == [True]           # once
