"""Running launch_scripts/bringup.py from tests: isolated DDS domain, short scenarios."""

from __future__ import annotations

import faulthandler
import os
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BRINGUP = ROOT / 'launch_scripts' / 'bringup.py'
CONFIG = ROOT / 'config'
# Layered over every graph run of the suite whose subject is not the hung-node watchdog: a
# CI machine of unknown load can stall a lockstep graph longer than its 1 s default (the
# file says what was measured). COIL_DEPLOY_TEST_DEFAULT_WATCHDOGS=1 runs with the defaults.
LOADED_MACHINE = CONFIG / 'overlays' / 'loaded_machine.yaml'


# How long a test's own DDS teardown (an outside node's destroy_node, rclpy shutdown) may take
# before the test process is ended (teardown_deadline)
TEARDOWN_DEADLINE_S = 60.0


@contextmanager
def teardown_deadline(seconds: float = TEARDOWN_DEADLINE_S):
    """Bound a DDS teardown in the test process. After a kill -9 of a graph process, rclpy's
    destroy_publisher can spin for good inside Fast DDS (`SharedMemTransport::find_port`,
    boost `managed_open_or_create_impl::priv_open`) with the GIL held: seen twice on
    2026-12-24, in a test's Watcher after kill -9 bringup.py (realtime) and in a probe
    after a supervisor kill. Then no Python runs, pytest-timeout's SIGALRM handler
    included, and the suite would never end. faulthandler's watchdog is a C thread that
    needs no GIL: past ``seconds`` it prints every thread's stack and ends the process
    (exit 1). pytest-xdist reports that as a crashed worker, a failure naming the test."""
    faulthandler.dump_traceback_later(seconds, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def on_loaded_machine(files) -> list:
    """The scenario files with the loaded-machine overlay right after the scenario (the
    test's own overrides, later, still win)."""
    files = list(files)
    if os.environ.get('COIL_DEPLOY_TEST_DEFAULT_WATCHDOGS') == '1' or not files:
        return files
    return files[:1] + [LOADED_MACHINE] + files[1:]


def override(tmp_path: Path, name: str, text: str) -> Path:
    """A small parameter file layered over a scenario (later files win)."""
    path = tmp_path / name
    path.write_text(text)
    return path


def duration_file(tmp_path: Path, seconds: float) -> Path:
    return override(tmp_path, f'duration_{seconds}.yaml', '/**:\n  ros__parameters:\n'
                    f'    scenario:\n      duration: {float(seconds)}\n')


def bringup(out: Path, scenarios, domain: int | None = None, *extra: str,
            timeout: float = 240.0):
    """Run bringup.py as a user would; returns the CompletedProcess. Without ``domain``
    bringup claims a free ROS_DOMAIN_ID itself (a lock file per id), which keeps parallel
    runs on this machine apart."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    env.pop('ROS_DOMAIN_ID', None)
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    from shm_hygiene import clean_stale_segments
    clean_stale_segments()          # (what an earlier test's kill left: shm_hygiene.py)
    argv = [sys.executable, str(BRINGUP), '--out', str(out)]
    for s in on_loaded_machine(scenarios):
        argv += ['--scenario', str(s)]
    return subprocess.run(argv + list(extra), env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def unclean_exits(exit_codes: dict) -> list[str]:
    """The node processes of a run whose exit was not a clean stop (0: a DDS teardown that
    hangs after everything was delivered exits 0 too, ros/exit_watchdog.py)."""
    return [f'{name}: exit {code}' for name, code in exit_codes.items() if code != 0]
