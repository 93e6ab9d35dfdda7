"""A deadline on a node process's last step, DDS teardown, that holds even while the step
holds the GIL.

After a clean stop everything is delivered and counted (ros/publications.py); tearing DDS
down then only tells the other participants at once that this one left. rclpy 7.1.6's
destroy_publisher hung there, holding the GIL, in about 1 of 50 stops on this project's
2-core machines (always in destroy_publisher; CI 14, CI 17, soaks of 2026-12-19): no Python
timer can run then. faulthandler's C watchdog prints where it hung; a POSIX timer whose
SIGEV_THREAD notification is libc's own ``_exit`` (no Python involved) then ends the
process with the stop's own exit code, so ``ros2 run`` and the orchestrator see the clean
stop that it was. Where that timer cannot be made (not glibc), faulthandler's watchdog
ends the process instead, with code 1.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import faulthandler
import os

_SIGEV_THREAD = 2           # <bits/sigevent-consts.h>
_CLOCK_MONOTONIC = 1        # <bits/time.h>
# COIL_DEPLOY_HANG_DUMP=DIR: at the deadline gdb writes every thread's native stack to
# DIR/hang-<pid>.txt (the exit then waits GDB_DUMP_S for it)
HANG_DUMP_ENV = 'COIL_DEPLOY_HANG_DUMP'
GDB_DUMP_S = 15.0


def exit_now(code: int) -> None:
    """Leave at once, output flushed, without the interpreter's finalisation of DDS
    objects (1.8 s of destructors, and it can hang: a completed bringup.py hung in it for
    3 min in a suite run, 2026-12-20). For a process whose work is all written."""
    import sys
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def teardown_timeout_default() -> float:
    """lifecycle.teardown_timeout's default (core/params/table.py), for a process
    without the parameter."""
    from coil_deploy.core.params.table import SPEC_BY_NAME
    return float(SPEC_BY_NAME['lifecycle.teardown_timeout'].default)


class _Sigevent(ctypes.Structure):
    # struct sigevent of glibc on LP64 (x86_64, aarch64): 64 bytes
    _fields_ = [('sigev_value', ctypes.c_void_p),           # union sigval: _exit's status
                ('sigev_signo', ctypes.c_int),
                ('sigev_notify', ctypes.c_int),
                ('sigev_notify_function', ctypes.c_void_p),  # void (*)(union sigval)
                ('sigev_notify_attributes', ctypes.c_void_p),
                ('_pad', ctypes.c_byte * 32)]


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [('it_interval', _Timespec), ('it_value', _Timespec)]


class ExitDeadline:
    """``with ExitDeadline(seconds, code):`` the block either returns, or after
    ``seconds`` the stacks are printed (stderr) and, ``exit_after`` later, the process
    exits with ``code`` from a C thread."""

    def __init__(self, seconds: float, code: int, exit_after: float = 0.1) -> None:
        if seconds <= 0 or exit_after <= 0:
            raise ValueError(f'ExitDeadline: seconds ({seconds}) and exit_after '
                             f'({exit_after}) must be > 0')
        self.seconds, self.code, self.exit_after = seconds, code, exit_after
        self._timer = None
        self._libc = None

    def __enter__(self) -> 'ExitDeadline':
        dump = os.environ.get(HANG_DUMP_ENV)
        if dump:                    # the native stacks too, by gdb, before the exit
            self._dump_timer = self._arm_dump(dump)
            self.exit_after = max(self.exit_after, GDB_DUMP_S)
        self._timer = self._arm_exit_timer(self.seconds + self.exit_after)
        # without the timer, faulthandler ends the process itself (code 1)
        faulthandler.dump_traceback_later(self.seconds, exit=self._timer is None)
        return self

    def __exit__(self, *exc) -> None:
        faulthandler.cancel_dump_traceback_later()
        if getattr(self, '_dump_timer', None) is not None:
            self._libc.timer_delete(self._dump_timer)
            self._dump_timer = None
        if self._timer is not None:
            self._libc.timer_delete(self._timer)
            self._timer = None

    @property
    def exits_with_code(self) -> bool:
        """True when the exit code given is the one a hang ends with (the C timer)."""
        return self._timer is not None

    def _arm_dump(self, directory: str):
        """A timer at the deadline whose notification is libc's system(): gdb prints every
        thread's native stack into ``directory``/hang-<pid>.txt (diagnosis of the hang)."""
        path = os.path.join(directory, f'hang-{os.getpid()}.txt')
        self._command = ctypes.create_string_buffer(
            (f"gdb -p {os.getpid()} -batch -ex 'thread apply all bt' > '{path}' 2>&1")
            .encode())
        return self._arm(self.seconds, 'system', ctypes.addressof(self._command))

    def _arm_exit_timer(self, seconds: float):
        return self._arm(seconds, '_exit', self.code or None)

    def _arm(self, seconds: float, function: str, value):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
            exit_fn = ctypes.cast(getattr(libc, function), ctypes.c_void_p).value
            event = _Sigevent(sigev_value=value, sigev_notify=_SIGEV_THREAD,
                              sigev_notify_function=exit_fn)
            timer = ctypes.c_void_p()
            if libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event),
                                 ctypes.byref(timer)) != 0:
                return None
            whole = int(seconds)
            spec = _Itimerspec(it_value=_Timespec(whole, int((seconds - whole) * 1e9)))
            libc.timer_settime.argtypes = [ctypes.c_void_p, ctypes.c_int,
                                           ctypes.POINTER(_Itimerspec), ctypes.c_void_p]
            libc.timer_delete.argtypes = [ctypes.c_void_p]
            if libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
                libc.timer_delete(timer)
                return None
        except (OSError, AttributeError):
            return None
        self._libc = libc
        return timer
