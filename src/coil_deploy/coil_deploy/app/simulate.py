"""In-process closed-loop simulation: ``python -m coil_deploy.simulate``.

    python -m coil_deploy.simulate --scenario config/r4a_deployment.yaml --out runs/x

Writes DIR/bag (rosbag2 MCAP), DIR/summary.json and DIR/report/ (design.md "Files"), and
DIR/scenario.yaml: every parameter the run used (the report draws the run's own geometry).
Exit codes: 0 completed, 3 break issued, 2 invalid scenario, 1 other failure.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from coil_deploy.app.progress import Progress
from coil_deploy.contract.exit_codes import EXIT_BREAK, EXIT_COMPLETED, EXIT_FAILURE, EXIT_INVALID
from coil_deploy.core.params.table import ScenarioError, load_scenario
from coil_deploy.core.params.views import params


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='python -m coil_deploy.simulate', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--scenario', action='append', required=True,
                    help='ROS 2 parameter file; repeat to override (later files win)')
    ap.add_argument('--out', required=True, help='output directory (created)')
    ap.add_argument('--no-report', action='store_true', help='skip the figures')
    ap.add_argument('--no-record', action='store_true', help='write no bag (benchmarks)')
    return ap.parse_args(argv)


def run_in_process(scenario_files, out: Path, record: bool = True, report: bool = True,
                   quiet: bool = False) -> dict:
    """Run a scenario in one process; return the summary (also written to out)."""
    from coil_deploy.core.loop.simulation import run
    from coil_deploy.core.params.table import scenario_for_node
    from coil_deploy.core.growth.source import growth_profiles, profile_for_node
    from coil_deploy.analysis.metrics import summarise, write_summary
    from coil_deploy.core.params.resolved import FILE_NAME, write_resolved_scenario

    scenario = load_scenario(scenario_files)
    v = scenario.values
    p = params(v)
    estimator_profile, plant_profile = growth_profiles(scenario)   # before any file exists
    base_profile = profile_for_node(scenario_for_node(scenario, 'base_controller'),
                                    'base_controller')
    out.mkdir(parents=True, exist_ok=True)
    bag = sink = None
    if record:
        from coil_deploy.bag.writer import BagWriter, SimulationSink   # (rosbags: only here)
        bag_dir = out / 'bag'
        if bag_dir.exists():
            raise ScenarioError(f'{bag_dir} exists already: choose a new --out directory')
        bag = BagWriter(bag_dir)
        sink = SimulationSink(bag, p.sim.time_step, p.model.base_angle)
    write_resolved_scenario(scenario, out / FILE_NAME)
    progress = Progress(p.scenario.name) if not quiet else None
    try:
        outcome = run(scenario, sink, progress, estimator_profile, plant_profile, base_profile)
    finally:
        if bag is not None:
            bag.close()
        if progress:
            progress.done()
    tr = outcome.trace
    summary = summarise(
        scenario=p.scenario.name, mode='in-process', completed=outcome.completed,
        break_time=outcome.break_time, break_reason=outcome.break_reason, t=tr.t, f_e=tr.f_e,
        w=tr.w, delta_w=tr.delta_w, wdot=tr.wdot, tip=tr.tip, target=tr.target,
        f_star=p.force.target, f_max=p.force.max, base_start=p.base.start_time,
        wall_time=outcome.wall_time,
        extra={'scenario_files': [str(p) for p in scenario_files],
               'messages': bag.count if bag else 0})
    write_summary(summary, out / 'summary.json')
    if report and record:
        from coil_deploy.analysis.figures import SceneModel, write_report
        write_report(out / 'bag', out / 'report', f_star=p.force.target,
                     f_max=p.force.max, eps=p.base.epsilon if p.base.enabled else None,
                     model=SceneModel.from_scenario(scenario, str(out / FILE_NAME)))
    if report:
        from coil_deploy.analysis.growth_report import write_growth_report
        write_growth_report(scenario, out / 'report')      # Figs. 2-10, 2-11 (geometric)
    return summary


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        summary = run_in_process([Path(p) for p in args.scenario], Path(args.out),
                                 record=not args.no_record, report=not args.no_report)
    except ScenarioError as exc:
        print(f'error: invalid scenario: {exc}', file=sys.stderr)
        return EXIT_INVALID
    except KeyboardInterrupt:
        print('interrupted: the bag written so far is closed and readable', file=sys.stderr)
        return EXIT_FAILURE
    print_outcome(summary, Path(args.out))
    return EXIT_COMPLETED if summary['outcome'] == 'completed' else EXIT_BREAK


def print_outcome(summary: dict, out: Path) -> None:
    f = summary.get('force', {})
    line = f"{summary['scenario']}: {summary['outcome']}"
    if summary['break']:
        line += f" at t = {summary['break']['time']:.3f} s ({summary['break']['reason']})"
    if f:
        line += f"; F_e final {f['final_N']:.5f} N, peak {f['peak_N']:.5f} N"
    rtf = summary.get('real_time_factor')
    if rtf:
        line += f'; {rtf:.1f}x real time'
    print(line)
    print(f'outputs in {out}/ (bag/, summary.json, report/)')


if __name__ == '__main__':
    sys.exit(main())
