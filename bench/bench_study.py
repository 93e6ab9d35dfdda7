#!/usr/bin/env python3
"""Study throughput (issue 14): a 40-sample study of a short scenario on 1 and 2 local workers.

Keys: study_samples_per_s_1_worker, study_samples_per_s_2_workers, study_parallel_efficiency
(rate with 2 workers / (2 x rate with 1)). The scenario is R4-A cut to 6 s (1 s of base
control); a Latin hypercube over the plant's k_e and k_c (x0.95 to x1.05). The clusters are
started and warmed up (imports) before the clock starts: the time is that of the samples,
their transfer and the writing of each record and of results.parquet.
"""

from __future__ import annotations

import io
import json
import logging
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


def _warm(client) -> None:
    def imports():
        import coil_deploy.analysis.metrics  # noqa: F401
        import coil_deploy.core.loop.simulation  # noqa: F401
        return True
    client.run(imports)


def samples_per_s(workers: int) -> tuple[float, dict]:
    from dask.distributed import Client, LocalCluster
    from coil_deploy.app.study import load_study, run_study
    with tempfile.TemporaryDirectory(prefix='bench_study_') as tmp:
        path = Path(tmp) / 'study.yaml'
        path.write_text(yaml.safe_dump(_study_doc()))
        study = load_study(path)
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            _warm(client)
            t0 = time.perf_counter()
            stats = run_study(study, Path(tmp) / 'out', client=client, figures=False,
                              stream=io.StringIO())
            wall = time.perf_counter() - t0
    if stats['ran'] != SAMPLES or stats['failed']:
        raise RuntimeError(f'bench study: {stats}')
    return SAMPLES / wall, stats


def bench_study() -> dict:
    one, _ = samples_per_s(1)
    two, _ = samples_per_s(2)
    return {'study_samples_per_s_1_worker': round(one, 3),
            'study_samples_per_s_2_workers': round(two, 3),
            'study_parallel_efficiency': round(two / (2 * one), 3),
            'study_bench': f'{SAMPLES} samples, R4-A cut to {DURATION_S:g} s, LocalCluster'}


if __name__ == '__main__':
    print(json.dumps(bench_study(), indent=2))
    sys.exit(0)
