"""ros/exit_watchdog.py: a deadline that ends a process with the exit code given even while
the code it guards holds the GIL (as rclpy's destroy_publisher did when it hung)."""

import subprocess
import sys
import time

import pytest

from graph_helpers import ROOT

# the guarded step hangs holding the GIL: a catastrophic regex runs in C for minutes
_HANG = '''
import re, sys
sys.path.insert(0, {src!r})
from coil_deploy.ros.exit_watchdog import ExitDeadline
with ExitDeadline({seconds}, code={code}) as deadline:
    print('armed', deadline.exits_with_code, flush=True)
    re.match(r'(a+)+$', 'a' * 60 + 'b')
print('not reached', flush=True)
sys.exit(5)
'''

_RETURNS = '''
import sys, time
sys.path.insert(0, {src!r})
from coil_deploy.ros.exit_watchdog import ExitDeadline
with ExitDeadline(0.3, code=0):
    time.sleep(0.05)
time.sleep(1.0)                    # past the deadline: it was disarmed
print('done', flush=True)
sys.exit(4)
'''

SRC = str(ROOT / 'src' / 'coil_deploy')


def _run(code: str, timeout: float = 30.0):
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=timeout)
    return proc, time.monotonic() - t0


@pytest.mark.parametrize('exit_code', [0, 7])
def test_a_hang_holding_the_gil_ends_with_the_code_given(exit_code):
    proc, took = _run(_HANG.format(src=SRC, seconds=0.5, code=exit_code))
    assert proc.stdout.startswith('armed True'), proc.stdout + proc.stderr
    assert 'not reached' not in proc.stdout
    assert proc.returncode == exit_code, proc.stderr
    # faulthandler printed where it hung, before the exit
    assert 'Timeout (0:00:00.500000)!' in proc.stderr, proc.stderr
    assert 'in <module>' in proc.stderr, proc.stderr
    assert took < 20.0


def test_a_step_that_returns_disarms_the_deadline():
    proc, _ = _run(_RETURNS.format(src=SRC))
    assert proc.returncode == 4, proc.stderr
    assert proc.stdout.strip() == 'done'
    assert 'Timeout' not in proc.stderr


def test_a_deadline_must_be_positive():
    sys.path.insert(0, SRC)
    from coil_deploy.ros.exit_watchdog import ExitDeadline
    with pytest.raises(ValueError, match='seconds'):
        ExitDeadline(0.0, code=0)
