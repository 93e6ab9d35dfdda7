#!/usr/bin/env python3
"""Study throughput (issue 14): a 40-sample study of a short scenario on 1 and 2 local workers.

Keys: study_samples_per_s_1_worker, study_samples_per_s_2_workers, study_parallel_efficiency
(rate with 2 workers / (2 x rate with 1)), study_worker_busy_fraction_1_worker and _2_workers.
The scenario is R4-A cut to 6 s (1 s of base control); a Latin hypercube over the plant's k_e
and k_c (x0.95 to x1.05). The clusters are started and warmed up (one short sample per
worker) before the clock starts: the time is that of the samples, their transfer and the
writing of each record and of results.parquet.
"""

from __future__ import annotations

import io
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 40
DURATION_S = 6.0


def _study_doc() -> dict:
    factor = {'node': 'plant_simulator', 'relative': True, 'distribution': 'uniform',
              'low': 0.95, 'high': 1.05}
    return {'name': 'bench_study', 'scenario': str(ROOT / 'config' / 'r4a_deployment.yaml'),
            'set': {'/**': {'scenario.duration': DURATION_S}}, 'design': 'lhs',
            'samples': SAMPLES, 'seed': 1,
            'factors': {'k_e_plant': {'parameter': 'model.wall_stiffness', **factor},
                        'k_c_plant': {'parameter': 'model.coil_stiffness', **factor}}}


def _warm(client, study) -> None:
    """One short sample in every worker: imports and first-run caches before the clock."""
    from coil_deploy.app.study import build_samples, run_sample
    files = {n: dict(v) for n, v in build_samples(study)[0].files.items()}
    files['/**']['scenario.duration'] = 0.2
    task = {'key': 'warm', 'files': files, 'trace_points': 0,
            'bag_dir': None}
    for rec in client.run(run_sample, task).values():
        if rec['status'] != 'ok':
            raise RuntimeError(f"bench warm-up failed: {rec['error']}")


def samples_per_s(workers: int) -> tuple[float, dict]:
    from dask.distributed import Client
    from coil_deploy.app.study import load_study, local_cluster, run_study
    with tempfile.TemporaryDirectory(prefix='bench_study_') as tmp:
        path = Path(tmp) / 'study.yaml'
        path.write_text(yaml.safe_dump(_study_doc()))
        study = load_study(path)
        with local_cluster(workers) as cluster, Client(cluster) as client:
            _warm(client, study)
            t0 = time.perf_counter()
            stats = run_study(study, Path(tmp) / 'out', client=client, figures=False,
                              stream=io.StringIO())
            wall = time.perf_counter() - t0
            import pandas as pd
            run_s = float(pd.read_parquet(Path(tmp) / 'out' / 'results.parquet')
                          ['wall_time'].sum())
    stats['busy_fraction'] = run_s / (workers * wall)     # time in run() / worker time
    if stats['ran'] != SAMPLES or stats['failed']:
        raise RuntimeError(f'bench study: {stats}')
    return SAMPLES / wall, stats


def bench_study(repeats: int = 5) -> dict:
    """Best of ``repeats`` for each worker count, interleaved (1, 2, 1, 2) so that load from
    other processes on the machine hits both alike."""
    best = {1: (0.0, None), 2: (0.0, None)}
    for _ in range(repeats):
        for workers in (1, 2):
            rate, stats = samples_per_s(workers)
            if rate > best[workers][0]:
                best[workers] = (rate, stats)
    (one, s1), (two, s2) = best[1], best[2]
    return {'study_samples_per_s_1_worker': round(one, 3),
            'study_samples_per_s_2_workers': round(two, 3),
            'study_parallel_efficiency': round(two / (2 * one), 3),
            # fraction of the workers' time spent inside the simulation (the rest: Dask,
            # scenario loading, summaries, or waiting for a core other processes hold)
            'study_worker_busy_fraction_1_worker': round(s1['busy_fraction'], 3),
            'study_worker_busy_fraction_2_workers': round(s2['busy_fraction'], 3),
            'study_bench': f'{SAMPLES} samples, R4-A cut to {DURATION_S:g} s, LocalCluster, '
                           f'best of {repeats}'}


if __name__ == '__main__':
    print(json.dumps(bench_study(), indent=2))
    sys.exit(0)
