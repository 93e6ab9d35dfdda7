"""The OS side of realtime runs: SCHED_FIFO, CPU pinning, locked memory, absolute deadlines.

The practice of ros2_control (realtime_tools, controller_manager): a loop thread runs on
SCHED_FIFO at a fixed priority whatever the kernel (a PREEMPT_RT kernel, /sys/kernel/
realtime = 1, only tightens it), all memory is locked so that no page fault stalls a
deadline, and the loop sleeps to absolute deadlines so that lateness never accumulates.
Where the OS refuses (no CAP_SYS_NICE and RLIMIT_RTPRIO below the priority, RLIMIT_MEMLOCK
too small), the caller gets one warning and the run goes on at normal priority.

Nothing here imports rclpy: the deadline logic is unit-tested with a fake clock.
"""

from __future__ import annotations

import ctypes
import os
import resource
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

MCL_CURRENT, MCL_FUTURE = 1, 2          # <sys/mman.h>
CLOCK_MONOTONIC, TIMER_ABSTIME = 1, 1   # <time.h>, Linux values


def has_realtime_kernel() -> bool:
    """A PREEMPT_RT kernel says so in /sys/kernel/realtime (absent elsewhere)."""
    try:
        with open('/sys/kernel/realtime', encoding='ascii') as f:
            return f.read().strip() == '1'
    except OSError:
        return False


@dataclass
class RealtimeSetup:
    """What configure_thread obtained for one thread, and what the OS refused."""

    priority: int
    fifo: bool = False
    cpus: tuple[int, ...] = ()
    memory_locked: bool = False
    refused: list[str] = field(default_factory=list)

    def describe(self) -> str:
        got = [f'SCHED_FIFO {self.priority}' if self.fifo else 'normal scheduling']
        if self.cpus:
            got.append(f'CPU {",".join(map(str, self.cpus))}')
        if self.memory_locked:
            got.append('memory locked')
        kernel = 'PREEMPT_RT' if has_realtime_kernel() else 'not PREEMPT_RT'
        return f'{", ".join(got)} ({kernel} kernel)'

    def warning(self) -> str | None:
        """The warning for what was refused, None when nothing was."""
        if not self.refused:
            return None
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
        soft = 'unlimited' if soft == resource.RLIM_INFINITY else soft
        then = ('running at normal priority' if not self.fifo else
                f'running on SCHED_FIFO {self.priority} without the rest')
        return (f'realtime.priority {self.priority} refused by the OS (' +
                '; '.join(self.refused) + f'; RLIMIT_RTPRIO {soft}): {then}. Allow it with '
                '"@realtime - rtprio 99" and "@realtime - memlock unlimited" in '
                '/etc/security/limits.conf (user in group realtime), or docker run '
                '--cap-add=sys_nice --ulimit rtprio=99 --ulimit memlock=-1 (README)')


_warned = [False]


def warning_once(setup: RealtimeSetup) -> str | None:
    """setup.warning(), the first time in this process only: one warning per run of a
    node, however many of its threads asked."""
    text = setup.warning()
    if text is None or _warned[0]:
        return None
    _warned[0] = True
    return text


_memory = {'locked': False, 'tried': False, 'error': ''}
_libc = None


def _lib():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(None, use_errno=True)
    return _libc


def lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE), once per process; '' or why it failed."""
    if not _memory['tried']:
        _memory['tried'] = True
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        if soft != resource.RLIM_INFINITY and os.geteuid() != 0:
            # MCL_FUTURE under a finite limit makes later allocations fail (EAGAIN)
            _memory['error'] = (f'mlockall: RLIMIT_MEMLOCK {soft // 1024} KiB is not '
                                'unlimited, memory left unlocked')
        elif _lib().mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            _memory['error'] = f'mlockall: {os.strerror(ctypes.get_errno())}'
        else:
            _memory['locked'] = True
    return _memory['error']


def configure_thread(priority: int, cpus: Sequence[int] = (), lock: bool = True,
                     tid: int = 0) -> RealtimeSetup:
    """Put thread ``tid`` (0: the calling thread; Linux schedules threads, not processes)
    on SCHED_FIFO ``priority``, pin it to ``cpus`` and lock the process's memory.
    ``priority`` 0 changes nothing. Never raises for a refusal: see .refused."""
    setup = RealtimeSetup(priority=int(priority))
    if priority <= 0:
        return setup
    if not 1 <= priority <= 99:
        raise ValueError(f'realtime.priority {priority}: allowed 0 (off) or 1..99')
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
        setup.fifo = True
    except OSError as exc:             # EPERM: no CAP_SYS_NICE, rtprio limit too low
        setup.refused.append(f'SCHED_FIFO: {exc.strerror}')
    if cpus:
        try:
            os.sched_setaffinity(tid, set(cpus))
            setup.cpus = tuple(sorted(set(cpus)))
        except OSError as exc:         # EINVAL: a CPU this machine does not have
            setup.refused.append(f'CPU affinity {sorted(set(cpus))}: {exc.strerror}')
    if lock:
        error = lock_memory()
        setup.memory_locked = not error
        if error:
            setup.refused.append(error)
    return setup


def configure_process(priority: int) -> list[str]:
    """SCHED_FIFO ``priority`` for every thread this process has now (the middleware's
    receive and event threads deliver each message before the executor sees it: at
    normal priority they queue behind every other process on a loaded machine); threads
    created later inherit the policy of their creator. What was refused, per thread."""
    refused = []
    if priority <= 0:
        return refused
    for tid in sorted(int(t) for t in os.listdir('/proc/self/task')):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
        except ProcessLookupError:
            pass                                 # the thread ended meanwhile
        except OSError as exc:
            refused.append(f'thread {tid}: {exc.strerror}')
    return refused


def normal_process() -> None:
    """Every thread of this process back on normal scheduling."""
    for tid in (int(t) for t in os.listdir('/proc/self/task')):
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def process_cpu_s() -> float:
    """User + system CPU time of this process so far (/proc/self/stat)."""
    with open('/proc/self/stat', encoding='ascii') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class SpinGuard:
    """A safety valve for SCHED_FIFO processes: a thread that never sleeps on SCHED_FIFO
    starves every normal process on its CPU (on a shared 2-core machine: everyone's).
    Once a second, at the highest priority, it reads this process's CPU time; after
    ``periods`` seconds in a row above ``limit`` of one CPU it puts every thread back on
    normal scheduling and says so (``warn``). Measured here: a composed realtime run
    whose container and plant both span at 100 % on SCHED_FIFO for 5 minutes."""

    def __init__(self, warn: Callable[[str], None], limit: float = 0.95,
                 periods: int = 3, period_s: float = 1.0,
                 cpu_s: Callable[[], float] = process_cpu_s,
                 clock: Callable[[], float] = time.monotonic,
                 demote: Callable[[], None] = normal_process) -> None:
        self.warn, self.limit, self.periods, self.period_s = warn, limit, periods, period_s
        self.cpu_s, self.clock, self.demote = cpu_s, clock, demote
        self.stop = threading.Event()
        self.tripped = False
        self._last = (clock(), cpu_s())
        self._over = 0

    def check(self) -> bool:
        """One look; True when it demoted the process."""
        now, cpu = self.clock(), self.cpu_s()
        t0, c0 = self._last
        self._last = (now, cpu)
        busy = (cpu - c0) / max(1e-9, now - t0)
        self._over = self._over + 1 if busy > self.limit else 0
        if self._over >= self.periods and not self.tripped:
            self.tripped = True
            self.demote()
            self.warn(f'realtime.priority withdrawn: this process used {busy:.0%} of a CPU '
                      f'for {self.periods} s on SCHED_FIFO (a thread that does not sleep '
                      'would starve the machine): normal scheduling from now on')
        return self.tripped

    def start(self) -> None:
        def run():
            try:                        # above every loop, so that it runs when they spin
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
            except OSError:
                pass
            while not self.stop.wait(self.period_s) and not self.check():
                pass
        threading.Thread(target=run, daemon=True, name='rt_spin_guard').start()


_guard: list = []


def guard_process(warn: Callable[[str], None]) -> None:
    """Start this process's SpinGuard once."""
    if not _guard:
        _guard.append(SpinGuard(warn))
        _guard[0].start()


def thread_policy(native_id: int) -> int:
    """The scheduling policy of a thread (os.SCHED_FIFO, os.SCHED_OTHER, ...)."""
    return os.sched_getscheduler(native_id)


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


def sleep_until_ns(deadline_ns: int) -> None:
    """Sleep until CLOCK_MONOTONIC reaches ``deadline_ns`` (clock_nanosleep with
    TIMER_ABSTIME: an absolute deadline, so a late wake-up never shifts the next one).
    time.monotonic_ns() is CLOCK_MONOTONIC on Linux. The GIL is released (ctypes)."""
    ts = _Timespec(deadline_ns // 1_000_000_000, deadline_ns % 1_000_000_000)
    try:
        nanosleep = _lib().clock_nanosleep
    except AttributeError:                       # no clock_nanosleep: relative sleep
        left = deadline_ns - time.monotonic_ns()
        if left > 0:
            time.sleep(left * 1e-9)
        return
    while nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == 4:   # EINTR
        pass


class DeadlineLoop:
    """Calls ``step(due)`` once per period on the absolute grid t0 + n P (no drift).

    ``due`` is the number of whole periods since t0 at the wake-up: the work owed so far
    (the plant integrates up to tick ``due``). A pass is late when it starts more than one
    period after its deadline: a deadline miss. A stall is not replayed deadline by deadline
    (one stall, one miss): the pass after it does the owed work, then the grid goes on.
    ``clock_ns`` and ``sleep_until`` are injectable (tests use a fake clock).
    """

    def __init__(self, period_ns: int, step: Callable[[int], bool],
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 sleep_until: Callable[[int], None] = sleep_until_ns) -> None:
        if period_ns <= 0:
            raise ValueError(f'DeadlineLoop: period {period_ns} ns must be > 0')
        self.period_ns, self.step = int(period_ns), step
        self.clock_ns, self.sleep_until = clock_ns, sleep_until
        self.stop = threading.Event()
        self.t0_ns: int | None = None
        self.passes = 0
        self.deadline_misses = 0
        self.max_lateness_ns = 0
        self.lateness_ns: list[int] = []             # wake-up minus deadline, per pass
        self.deadlines: list[int] | None = None      # kept when a test asks for them

    def run(self, t0_ns: int | None = None) -> None:
        """Loop until ``step`` returns False or ``stop`` is set."""
        P = self.period_ns
        self.t0_ns = self.clock_ns() if t0_ns is None else int(t0_ns)
        deadline = self.t0_ns + P
        while not self.stop.is_set():
            self.sleep_until(deadline)
            now = self.clock_ns()
            lateness = now - deadline
            self.passes += 1
            self.max_lateness_ns = max(self.max_lateness_ns, lateness)
            self.lateness_ns.append(lateness)
            if lateness > P:
                self.deadline_misses += 1
            if self.deadlines is not None:
                self.deadlines.append(deadline)
            due = (now - self.t0_ns) // P
            if self.step(due) is False:
                return
            # every grid point up to due is served: the next deadline is the first one
            # after this wake-up (a pass that overran starts late, and counts, once)
            deadline = self.t0_ns + (due + 1) * P
