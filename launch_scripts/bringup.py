#!/usr/bin/env python3
"""Bring up the coil_deploy node graph, run a scenario, record it, report it.

    python launch_scripts/bringup.py --scenario config/r4a_deployment.yaml --out runs/x
        [--scenario override.yaml ...] [--realtime] [--no-record] [--no-report]
        [--rt-priority N] [--composed [all|plant-apart]]

Starts every node as its own process (the executables `ros2 run coil_deploy <node>`
runs), waits until the graph is connected, starts the plant, records every design.md
topic into OUT/bag while the procedure runs, stops when it ends or the supervisor
breaks, shuts every process down, and writes OUT/summary.json and OUT/report/.
Exit codes: 0 completed, 3 break issued, 2 invalid scenario, 1 other failure.
DDS stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); a free
ROS_DOMAIN_ID is picked unless one is set. Ctrl-C stops the graph and keeps the bag.
--rt-priority N puts every node's loop threads on SCHED_FIFO N (README, real-time);
--composed runs the nodes in one `container` process (all) or all but the plant in one
(plant-apart), each still its own node.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from coil_deploy.contract.exit_codes import EXIT_INVALID


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--scenario', action='append', required=True,
                    help='ROS 2 parameter file; repeat to override (later files win)')
    ap.add_argument('--out', required=True, help='output directory')
    ap.add_argument('--realtime', action='store_true', help='wall-clock mode')
    ap.add_argument('--no-record', action='store_true', help='record no bag')
    ap.add_argument('--no-report', action='store_true', help='skip the figures')
    ap.add_argument('--rt-priority', type=int, default=0, metavar='N',
                    help='SCHED_FIFO priority 1..99 of every node loop thread, memory '
                         'locked (realtime.priority); 0: off (default)')
    ap.add_argument('--composed', nargs='?', const='all', default=None,
                    choices=('all', 'plant-apart'),
                    help='run the nodes composed in one container process: all (default) '
                         'or plant-apart (the plant in its own process)')
    ap.add_argument('--timeout', type=float, default=None,
                    help='wall-time limit in s (default: 20 x the scenario duration + 60)')
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if not 0 <= args.rt_priority <= 99:
        print(f'error: --rt-priority {args.rt_priority}: allowed 0 (off) to 99',
              file=sys.stderr)
        return EXIT_INVALID
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from coil_deploy.app.orchestration import claim_domain_id
    given = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id(int(given) if given else None))
    os.environ['PYTHONUNBUFFERED'] = '1'
    from coil_deploy.core.params.table import ScenarioError, load_scenario
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f'error: invalid scenario: {exc}', file=sys.stderr)
        return EXIT_INVALID
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.no_record and (out / 'bag').exists():
        print(f'error: {out / "bag"} exists already: choose a new --out directory',
              file=sys.stderr)
        return EXIT_INVALID
    from coil_deploy.app.orchestration import GraphRun
    run = GraphRun(scenario, [Path(p) for p in args.scenario], out,
                   realtime=args.realtime, record=not args.no_record,
                   rt_priority=args.rt_priority, composed=args.composed)
    interrupted = threading.Event()

    def on_signal(signum, frame):
        interrupted.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        result = run.execute(interrupted, timeout=args.timeout)
    finally:
        run.stop()              # the node processes stopped, the bag closed
    from coil_deploy.app.orchestration import conclude
    return conclude(run, result, scenario, out, record=not args.no_record,
                    report=not args.no_report, interrupted=interrupted,
                    early=((EXIT_INVALID, f'invalid scenario: {result.message}')
                           if result.invalid else None))


if __name__ == '__main__':
    from coil_deploy.ros.exit_watchdog import exit_now
    exit_now(main())        # the bag, summary.json and the report are written
