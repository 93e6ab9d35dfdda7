"""start_plant: run a scenario on a node graph that was started elsewhere.

    ros2 run coil_deploy start_plant --scenario /ws/config/r4a_deployment.yaml --out /data/run
    ros2 run coil_deploy start_plant --scenario config/r4a_deployment.yaml --out-root runs
        [--scenario override.yaml ...] [--realtime] [--no-record] [--no-report]
        [--connect-timeout S] [--timeout S]

launch_scripts/bringup.py starts every node itself; this command does the rest of its job
for nodes that run in their own containers or hosts (docker/compose.yaml) or under
``ros2 launch coil_deploy bringup.launch.py``: it waits until every endpoint of
graph.WIRING (and the recorder's) is matched and the plant serves /plant/start, calls
/plant/start, records every design.md topic into OUT/bag while the procedure runs, and
writes OUT/summary.json and OUT/report/. The scenario files must be the ones the nodes
were started with. A node that leaves the ROS graph during the run ends it as a failure.

Exit codes as bringup.py: 0 completed, 3 break issued, 2 invalid scenario, 1 other failure
(graph not connected in time, a node left the graph, interrupted).
DDS settings come from the environment (ROS_DOMAIN_ID; ROS_AUTOMATIC_DISCOVERY_RANGE,
LOCALHOST when unset, SUBNET for a graph spread over containers or hosts).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

from coil_deploy.contract.graph import NODE_NAMES
from coil_deploy.app.orchestration import GraphRun, Result, conclude
from coil_deploy.contract.exit_codes import EXIT_FAILURE, EXIT_INVALID
from coil_deploy.core.params.views import params

DEFAULT_CONNECT_TIMEOUT_S = 120.0
GONE_AFTER_S = 3.0            # a node absent from the graph this long has left it


class AttachedGraphRun(GraphRun):
    """A GraphRun on nodes it did not start: no processes of its own to start or stop;
    a node counts as exited when it has been absent from the ROS graph for GONE_AFTER_S."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._watching = False
        self._absent_since: dict[str, float] = {}
        self._next_check = 0.0

    def _start_processes(self) -> None:
        pass

    def _stop_processes(self) -> dict[str, int]:
        return {}

    def _start_ros(self) -> None:
        if self.context is None:          # wait_connected() may have started it already
            super()._start_ros()

    def wait_connected(self, interrupted: threading.Event, timeout: float) -> list[str]:
        """Wait for the whole graph; [] once connected, else what is still missing."""
        self._start_ros()
        t0 = time.monotonic()
        next_report = t0 + 5.0
        # Managed start-up: configure all, wait until matched, activate all (plant last)
        problem = self.transition_all('configure', timeout)
        if problem:
            return [problem]
        while True:
            missing = self.missing()
            if not missing:
                problem = self.transition_all('activate', timeout)
                if problem:
                    return [problem]
                self.managed_up = True
                self._watching = True
                return []
            now = time.monotonic()
            if interrupted.is_set():
                return ['interrupted'] + missing
            if now - t0 > timeout:
                return missing
            if now >= next_report:
                nodes = sorted({m.split(' ', 1)[0] for m in missing})
                print(f'start_plant: waiting for {len(missing)} endpoint(s) of '
                      f'{", ".join(nodes)} ({now - t0:.0f} s)', file=sys.stderr, flush=True)
                next_report = now + 5.0
            time.sleep(0.1)

    def _dead(self) -> dict[str, int]:
        if not self._watching:
            return {}
        now = time.monotonic()
        if now >= self._next_check:
            self._next_check = now + 0.5
            present = set(self.monitor.get_node_names())
            for name in NODE_NAMES:
                if name in present:
                    self._absent_since.pop(name, None)
                else:
                    self._absent_since.setdefault(name, now)
        return {n: -1 for n, t in self._absent_since.items() if now - t > GONE_AFTER_S}

    def _log_tail(self, name: str, lines: int = 3) -> str:
        return 'left the ROS graph'


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog='start_plant', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--scenario', action='append', required=True,
                    help='ROS 2 parameter file the nodes run with; repeat to override '
                         '(later files win)')
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument('--out', help='output directory (must hold no bag yet)')
    where.add_argument('--out-root', help='write to OUT_ROOT/<scenario name>_<UTC time>')
    ap.add_argument('--realtime', action='store_true',
                    help='the nodes run in wall-clock mode (realtime:=true)')
    ap.add_argument('--no-record', action='store_true', help='record no bag')
    ap.add_argument('--no-report', action='store_true', help='skip the figures')
    ap.add_argument('--connect-timeout', type=float, default=DEFAULT_CONNECT_TIMEOUT_S,
                    help='seconds to wait for the whole graph (default %(default)s)')
    ap.add_argument('--timeout', type=float, default=None,
                    help='wall-time limit of the run in s (default: 20 x the scenario '
                         'duration + 60)')
    return ap.parse_args(argv)


def output_dir(args, scenario_name: str) -> Path:
    if args.out:
        return Path(args.out)
    stamp = datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    return Path(args.out_root) / f'{scenario_name}_{stamp}'


def main(argv=None) -> int:
    if argv is None:                       # `ros2 launch` may append --ros-args ...
        from rclpy.utilities import remove_ros_args
        argv = remove_ros_args(args=sys.argv)[1:]
    args = parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from coil_deploy.core.params.table import ScenarioError, load_scenario
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f'error: invalid scenario: {exc}', file=sys.stderr)
        return EXIT_INVALID
    v = scenario.values
    p = params(v)
    out = output_dir(args, p.scenario.name)
    if not args.no_record and (out / 'bag').exists():
        print(f'error: {out / "bag"} exists already: choose a new --out directory',
              file=sys.stderr)
        return EXIT_INVALID
    out.mkdir(parents=True, exist_ok=True)
    run = AttachedGraphRun(scenario, [Path(p) for p in args.scenario], out,
                           realtime=args.realtime, record=not args.no_record)
    interrupted = threading.Event()

    def on_signal(signum, frame):
        interrupted.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(f"start_plant: {p.scenario.name} on ROS_DOMAIN_ID "
          f"{os.environ.get('ROS_DOMAIN_ID', '0')} "
          f"({os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}), waiting for the graph",
          flush=True)
    try:
        missing = run.wait_connected(interrupted, args.connect_timeout)
        if missing:
            result = Result(failed=True, message=(
                f'graph not connected after {args.connect_timeout:.0f} s; missing: '
                + '; '.join(missing[:12]) + (' ...' if len(missing) > 12 else '')))
        else:
            result = run.execute(interrupted, timeout=args.timeout)
    finally:
        run.stop()              # the node processes stopped, the bag closed
    return conclude(run, result, scenario, out, record=not args.no_record,
                    report=not args.no_report, interrupted=interrupted,
                    early=(EXIT_FAILURE, result.message) if missing else None)


if __name__ == '__main__':
    sys.exit(main())
