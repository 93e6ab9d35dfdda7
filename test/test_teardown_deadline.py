"""graph_helpers.teardown_deadline: a test's DDS teardown that never returns with the GIL
held ends the test process (a crashed worker, a failure) instead of hanging the suite.

The hang is imitated by a C call that keeps the GIL (ctypes.PyDLL: libc sleep): like
Fast DDS spinning under rclpy's destroy_publisher, it lets no Python thread run, so a
Python timer (what pytest-timeout's handler is) cannot end it."""

from __future__ import annotations

import subprocess
import sys
import time

from graph_helpers import ROOT

CHILD = """
import ctypes, os, sys, threading
sys.path.insert(0, {test!r})
from graph_helpers import teardown_deadline
# a Python-level timeout, as pytest-timeout's: it cannot run while the GIL is held
threading.Timer({timer}, lambda: os._exit(5)).start()
with teardown_deadline({deadline}):
    ctypes.PyDLL(None).sleep({hang})
print('teardown returned', flush=True)
"""


def _child(deadline: float, hang: int, timer: float = 0.5) -> subprocess.Popen:
    code = CHILD.format(test=str(ROOT / 'test'), deadline=deadline, hang=hang, timer=timer)
    return subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_hung_teardown_holding_the_gil_ends_the_process_with_its_stacks():
    t0 = time.monotonic()
    proc = _child(deadline=1.0, hang=60)
    out, err = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 20
    assert proc.returncode == 1, (proc.returncode, out, err)       # faulthandler's exit
    assert 'Timeout' in err and 'Thread' in err and 'most recent call first' in err, err
    assert 'teardown returned' not in out


def test_without_the_deadline_the_hang_outlives_a_python_timer():
    # the control: the same hang, a deadline far away: the Python timer (0.5 s) cannot
    # fire, so the process is still there after 3 s
    proc = _child(deadline=600.0, hang=60)
    try:
        time.sleep(3.0)
        assert proc.poll() is None, (proc.returncode, proc.communicate())
    finally:
        proc.kill()
        proc.communicate()


def test_a_teardown_that_returns_cancels_the_deadline():
    proc = _child(deadline=1.0, hang=0, timer=2.5)
    out, err = proc.communicate(timeout=30)
    # returned at once: the deadline (1 s) is off, so the Python timer ends the process
    # (exit 5, at 2.5 s), not faulthandler (exit 1, at 1 s)
    assert 'teardown returned' in out, (out, err)
    assert proc.returncode == 5, (proc.returncode, err)
    assert 'Timeout' not in err, err
