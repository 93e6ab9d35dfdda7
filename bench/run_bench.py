#!/usr/bin/env python3
"""make bench: speed figures written to runs/bench/results.json (not timed tests).

Keys (issue 2, 3, 7, 13, 14): core_r4a_realtime_factor, core_r4a_recorded_realtime_factor
(simulated s per wall s, R4-A, 25 s simulated, 1 kHz physics, control at 500 Hz, all
controllers and the supervisor active; best of 2 runs; without a bag the control tick is
compiled, core/loop/compiled.py: core_tick says whether it was), graph_lockstep_realtime_factor
(composed: all six nodes in one container; _separate: one process each),
graph_realtime_latency_p50_ms, graph_realtime_latency_p99_ms,
graph_realtime_late_tick_fraction, graph_realtime_deadline_misses (the R4-A deployment
through the graph, separate processes on SCHED_FIFO 50; latency as the plant measures it:
torque command arrival minus the FBG sample's stamp; a deadline miss: a plant loop pass
more than one 1 ms period late), graph_resident_mb (summed VmRSS of the node processes
near the end of the lockstep run; _composed), graph_table (every configuration, also
written as the README's table to docs/bench_README_section.md),
growth_alg2_ms_per_segment (1000-segment coil in the conical sac),
study_samples_per_s_1_worker, study_samples_per_s_2_workers, study_parallel_efficiency
(bench_study.py: a 40-sample study on 1 and 2 local Dask workers).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))

from coil_deploy.analysis.metrics import force_error    # noqa: E402  (F_e(T) vs F*)


def core_factors(scenario: Path) -> dict:
    from coil_deploy.core.plant import kernel
    from coil_deploy.core.loop import compiled
    from coil_deploy.app.simulate import run_in_process
    out = {'core_kernel': 'compiled' if kernel.load() else f'python ({kernel.why_not})',
           'core_tick': 'compiled' if compiled.load() else f'python ({compiled.why_not})'}
    for key, record in (('core_r4a_realtime_factor', False),
                        ('core_r4a_recorded_realtime_factor', True)):
        best = None
        for _ in range(2):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                s = run_in_process([scenario], Path(tmp) / 'run', record=record, report=False,
                                   quiet=True)
                wall = time.perf_counter() - t0
            rtf = s['simulated_time_s'] / wall
            best = rtf if best is None else max(best, rtf)
            steps = round(s['simulated_time_s'] / 0.001)
        out[key] = round(best, 2)
        out[key.replace('realtime_factor', 'us_per_step')] = round(
            1e6 * s['simulated_time_s'] / best / steps, 2)
    return out


def graph_run(scenario: Path, realtime: bool, domain: int | None = None,
              extra: tuple[str, ...] = ()) -> dict:
    """One bringup.py run of the scenario; its summary.json (+ exit_code). Without
    ``domain`` bringup claims a free ROS_DOMAIN_ID itself (lock files)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        env.pop('ROS_DOMAIN_ID', None)
        if domain is not None:
            env['ROS_DOMAIN_ID'] = str(domain)
        argv = [sys.executable, str(ROOT / 'launch_scripts' / 'bringup.py'), '--scenario',
                str(scenario), '--out', f'{tmp}/run', '--no-report', *extra]
        if realtime:
            argv.append('--realtime')
        proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
        try:
            summary = json.loads(Path(f'{tmp}/run/summary.json').read_text())
        except (OSError, ValueError):
            summary = {'outcome': 'no summary', 'failure': proc.stderr.strip()[-300:]}
    summary['exit_code'] = proc.returncode
    return summary


# issue 13: the graph as separate processes and composed, with and without SCHED_FIFO
RT_PRIORITY = 50            # ros2_control's controller_manager default
GRAPH_CONFIGS = (           # (label, bringup arguments)
    ('separate processes', ()),
    ('composed (all six in one container)', ('--composed', 'all')),
    ('composed (plant apart)', ('--composed', 'plant-apart')),
)


def graph_matrix(scenario: Path) -> tuple[dict, list[dict]]:
    """Every configuration in lockstep and in realtime without and with RT priority:
    the headline keys and the table rows."""
    rows, by = [], {}
    for label, extra in GRAPH_CONFIGS:
        lock = graph_run(scenario, realtime=False, extra=extra)
        # machine load at the start of each run: the graph shares 2 cores with everyone
        row = {'config': label, 'load_average': round(os.getloadavg()[0], 1),
               'lockstep_factor': _r(lock.get('real_time_factor'), 3),
               'lockstep_outcome': lock['outcome'],
               'lockstep_resident_mb': (lock.get('resident_mb') or {}).get('total')}
        for prio in (0, RT_PRIORITY):
            rt = graph_run(scenario, realtime=True,
                           extra=extra + (('--rt-priority', str(prio)) if prio else ()))
            lat = (rt.get('latency') or {}).get('at_plant', {})
            key = 'rt' if prio else 'normal'
            row[key] = {'p50_ms': lat.get('latency_p50_ms'), 'p99_ms': lat.get('latency_p99_ms'),
                        'late_tick_fraction': lat.get('late_tick_fraction'),
                        'deadline_misses': lat.get('deadline_misses'),
                        'outcome': rt['outcome'], 'force_error': _r(force_error(rt), 5),
                        'resident_mb': (rt.get('resident_mb') or {}).get('total'),
                        'break': ((rt.get('break') or {}).get('reason') or '')[:80] or None,
                        'failure': rt.get('failure')}
        rows.append(row)
        by[label] = row
        print(json.dumps(row), flush=True)
    sep, comp = by['separate processes'], by['composed (all six in one container)']
    head = {
        'graph_lockstep_realtime_factor': comp['lockstep_factor'],          # composed
        'graph_lockstep_realtime_factor_separate': sep['lockstep_factor'],
        'graph_lockstep_outcome': comp['lockstep_outcome'],
        # realtime headline: separate processes on SCHED_FIFO RT_PRIORITY
        'graph_realtime_config': f'separate processes, --rt-priority {RT_PRIORITY}',
        'graph_realtime_latency_p50_ms': sep['rt']['p50_ms'],
        'graph_realtime_latency_p99_ms': sep['rt']['p99_ms'],
        'graph_realtime_late_tick_fraction': sep['rt']['late_tick_fraction'],
        'graph_realtime_deadline_misses': sep['rt']['deadline_misses'],
        'graph_realtime_outcome': sep['rt']['outcome'],
        'graph_realtime_force_error': sep['rt']['force_error'],
        'graph_resident_mb': sep['lockstep_resident_mb'],
        'graph_resident_mb_composed': comp['lockstep_resident_mb'],
    }
    return head, rows


def _r(x, n):
    return None if x is None else round(x, n)


def table_markdown(rows: list[dict], when: str) -> str:
    """The README's benchmark table (docs/bench_README_section.md)."""
    def cell(d, k, fmt):
        return '-' if d.get(k) is None else format(d[k], fmt)

    def outcome(d):
        if d['outcome'] == 'completed':
            return f"completed, {cell(d, 'force_error', '.2%')}"
        return f"{d['outcome']}" + (f" ({d['break'].split(':')[0]})" if d.get('break') else '')
    lines = [f'Graph benchmark, R4-A (25 s), `make bench` of {when} on this 2-core machine '
             f'(RT: `--rt-priority {RT_PRIORITY}`, SCHED_FIFO; realtime latency: torque '
             'command arrival at the plant minus its FBG sample stamp; late: plant loop '
             'passes more than one 1 ms period late; memory: summed VmRSS of the node '
             'processes near the end).', '',
             '| processes | lockstep x real time | realtime p50 / p99 ms | late fraction | '
             'deadline misses | realtime outcome, F_e(T) vs F* | resident MB (lockstep / '
             'realtime) |', '|---|---|---|---|---|---|---|']
    for row in rows:
        for key, tag in (('normal', 'normal priority'), ('rt', 'RT')):
            d = row[key]
            lines.append(
                f"| {row['config']}, {tag} | "
                f"{cell(row, 'lockstep_factor', '.2f') if key == 'normal' else '(not applied)'} | "
                f"{cell(d, 'p50_ms', '.2f')} / {cell(d, 'p99_ms', '.2f')} | "
                f"{cell(d, 'late_tick_fraction', '.4f')} | {cell(d, 'deadline_misses', '.0f')} | "
                f"{outcome(d)} | "
                f"{cell(row, 'lockstep_resident_mb', '.0f')} / {cell(d, 'resident_mb', '.0f')} |")
    loads = ', '.join(f"{r['config']}: {r['load_average']}" for r in rows
                      if r.get('load_average') is not None)
    if loads:
        lines += ['', f'Load average (1 min) when each configuration started: {loads}.']
    return '\n'.join(lines) + '\n'


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=str(ROOT / 'runs' / 'bench' / 'results.json'))
    ap.add_argument('--scenario', default=str(ROOT / 'config' / 'r4a_deployment.yaml'))
    ap.add_argument('--skip-graph', action='store_true')
    ap.add_argument('--graph-only', action='store_true', help='only the graph matrix')
    ap.add_argument('--table', default=str(ROOT / 'docs' / 'bench_README_section.md'),
                    help='where the README benchmark table text goes')
    args = ap.parse_args()
    scenario = Path(args.scenario)
    results: dict = {'command': 'make bench', 'scenario': str(scenario.relative_to(ROOT)),
                     'machine': {'python': platform.python_version(),
                                 'platform': platform.platform(), 'cpus': os.cpu_count()},
                     'date': time.strftime('%Y-%m-%d %H:%M:%S')}
    if not args.graph_only:
        results.update(core_factors(scenario))
        print(json.dumps(results, indent=2), flush=True)
        from bench_growth import bench_growth
        results.update(bench_growth())
        from bench_study import bench_study          # issue 14: Dask study throughput
        results.update(bench_study())
    if not args.skip_graph:
        head, rows = graph_matrix(scenario)
        results.update(head)
        results['graph_table'] = rows
        table = Path(args.table)
        table.parent.mkdir(parents=True, exist_ok=True)
        table.write_text(table_markdown(rows, results['date']))
        print(f'benchmark table written to {table}')
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + '\n')
    print(json.dumps(results, indent=2))
    print(f'written to {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
