#!/usr/bin/env python3
"""make bench: speed figures written to runs/bench/results.json (not timed tests).

Keys (issue 2, 3, 7): core_r4a_realtime_factor, core_r4a_recorded_realtime_factor
(simulated s per wall s, R4-A, 25 s simulated, 1 kHz physics, control at 500 Hz, all
controllers and the supervisor active; best of 2 runs), graph_lockstep_realtime_factor,
graph_realtime_latency_p50_ms, graph_realtime_latency_p99_ms,
graph_realtime_late_tick_fraction (the R4-A deployment through the five node processes;
latency as the plant measures it: torque command arrival minus the FBG sample's stamp),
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


def core_factors(scenario: Path) -> dict:
    from coil_deploy.core.plant import kernel
    from coil_deploy.app.simulate import run_in_process
    out = {'core_kernel': 'compiled' if kernel.load() else f'python ({kernel.why_not})'}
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


def graph_run(scenario: Path, realtime: bool, domain: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        argv = [sys.executable, str(ROOT / 'launch_scripts' / 'bringup.py'), '--scenario',
                str(scenario), '--out', f'{tmp}/run', '--no-report']
        if realtime:
            argv.append('--realtime')
        proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
        summary = json.loads(Path(f'{tmp}/run/summary.json').read_text())
    summary['exit_code'] = proc.returncode
    return summary


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=str(ROOT / 'runs' / 'bench' / 'results.json'))
    ap.add_argument('--scenario', default=str(ROOT / 'config' / 'r4a_deployment.yaml'))
    ap.add_argument('--skip-graph', action='store_true')
    args = ap.parse_args()
    scenario = Path(args.scenario)
    results: dict = {'command': 'make bench', 'scenario': str(scenario.relative_to(ROOT)),
                     'machine': {'python': platform.python_version(),
                                 'platform': platform.platform(), 'cpus': os.cpu_count()},
                     'date': time.strftime('%Y-%m-%d %H:%M:%S')}
    results.update(core_factors(scenario))
    print(json.dumps(results, indent=2), flush=True)
    from bench_growth import bench_growth
    results.update(bench_growth())
    from bench_study import bench_study          # issue 14: Dask study throughput
    results.update(bench_study())
    if not args.skip_graph:
        lock = graph_run(scenario, realtime=False, domain=95)
        results['graph_lockstep_realtime_factor'] = round(lock['real_time_factor'], 3)
        results['graph_lockstep_outcome'] = lock['outcome']
        results['graph_lockstep_messages'] = lock.get('messages')
        rt = graph_run(scenario, realtime=True, domain=96)
        lat = (rt.get('latency') or {}).get('at_plant', {})
        results['graph_realtime_latency_p50_ms'] = lat.get('latency_p50_ms')
        results['graph_realtime_latency_p99_ms'] = lat.get('latency_p99_ms')
        results['graph_realtime_late_tick_fraction'] = lat.get('late_tick_fraction')
        results['graph_realtime_outcome'] = rt['outcome']
        results['graph_realtime_realtime_factor'] = rt.get('real_time_factor')
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + '\n')
    print(json.dumps(results, indent=2))
    print(f'written to {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
