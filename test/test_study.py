"""Robustness studies (issue 14): python -m coil_deploy.study on a LocalCluster.

Short scenarios (R4-A cut to 1 s, R3-A cut to 3 s) keep the file well under a minute."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from coil_deploy.app import study as st
from coil_deploy.core.loop.simulation import run
from coil_deploy.core.params.table import load_scenario

ROOT = Path(__file__).resolve().parents[1]
R4A = ROOT / 'config' / 'r4a_deployment.yaml'
R3A = ROOT / 'config' / 'r3a_force_regulation.yaml'
# Runtime columns: they differ between two runs of the same sample.
RUNTIME = ['wall_time', 'key']

pytestmark = pytest.mark.timeout(180)


def lhs_study(seed: int = 3) -> dict:
    """8 Latin-hypercube samples; fbg_noise on [-1e-4, 7e-4] puts exactly one of the 8 LHS
    strata (width 1e-4) below the parameter's range [0, 1] rad: that sample must fail."""
    return {'name': 'small', 'scenario': str(R4A), 'design': 'lhs', 'samples': 8, 'seed': seed,
            'set': {'/**': {'scenario.duration': 1.0}},
            'factors': {
                'k_e_plant': {'parameter': 'model.wall_stiffness', 'node': 'plant_simulator',
                              'relative': True, 'distribution': 'uniform', 'low': 0.9,
                              'high': 1.1},
                'fbg_noise': {'parameter': 'sensors.fbg_noise', 'node': 'plant_simulator',
                              'distribution': 'uniform', 'low': -1e-4, 'high': 7e-4}},
            'trace_points': 50}


def write(tmp: Path, doc: dict, name: str = 'study.yaml') -> Path:
    path = tmp / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture(scope='module')
def client():
    from dask.distributed import Client
    cluster = st.local_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope='module')
def small(client, tmp_path_factory):
    """The 8-sample study run once (with figures); its directory and counts."""
    tmp = tmp_path_factory.mktemp('small')
    study = st.load_study(write(tmp, lhs_study()))
    stats = st.run_study(study, tmp / 'out', client=client, stream=io.StringIO())
    return study, tmp / 'out', stats


def table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / 'results.parquet').drop(columns=RUNTIME)


def test_end_to_end_results_study_json_and_figures(small):
    study, out, stats = small
    frame = pd.read_parquet(out / 'results.parquet')
    assert len(frame) == 8 and stats['ran'] == 8 and stats['skipped'] == 0
    assert sorted(frame['sample']) == list(range(8))
    for col in ('k_e_plant', 'fbg_noise', 'seed', 'status', 'error', 'outcome', 'break_reason',
                'break_time', 'f_e_final', 'f_e_max_dev_pct', 'delta_w_max_abs', 'w_final',
                'settling_time', 'stiffness_ratio', 'trace_delta_w'):
        assert col in frame, col
    ok = frame[frame['status'] == 'ok']
    assert ok['outcome'].isin(['completed', 'break']).all()
    assert np.isfinite(ok['f_e_final']).all()
    # relative factor: the plant's k_e is the factor x the scenario's 9 N/m
    np.testing.assert_allclose(ok['stiffness_ratio'],
                               (9 * ok['k_e_plant'] * 6 / (9 * ok['k_e_plant'] + 6)) / 3.6)
    assert len(list((out / 'samples').glob('*.json'))) == 8
    meta = json.loads((out / 'study.json').read_text())
    assert meta['study']['samples'] == 8 and meta['study']['design'] == 'lhs'
    assert meta['versions']['dask'] and meta['versions']['SALib']
    assert meta['stats']['wall_time_s'] > 0 and meta['engine']['workers'] == 2
    assert meta['machine']['cpus'] == os.cpu_count()
    for name in ('break_probability', 'fe_error_vs_stiffness', 'delta_w_envelopes',
                 'sensitivity'):
        png = out / 'figures' / f'{name}.png'
        assert png.is_file() and png.read_bytes()[:4] == b'\x89PNG', name


def test_out_of_range_draw_is_recorded_and_the_rest_finish(small):
    _, out, stats = small
    frame = pd.read_parquet(out / 'results.parquet')
    failed = frame[frame['status'] == 'failed']
    assert len(failed) == 1 and stats['failed'] == 1
    row = failed.iloc[0]
    assert row['fbg_noise'] < 0
    assert "'sensors.fbg_noise'" in row['error'] and 'out of range' in row['error']
    others = frame[frame['status'] == 'ok']
    assert len(others) == 7 and (others['fbg_noise'] >= 0).all()
    assert others['error'].isna().all() and others['outcome'].notna().all()


def test_resume_skips_finished_samples(small, client):
    study, out, _ = small
    before = table(out)
    records = sorted((out / 'samples').glob('*.json'))
    removed, kept = records[:3], records[3:]
    mtimes = {p: p.stat().st_mtime_ns for p in kept}
    for p in removed:
        p.unlink()
    stats = st.run_study(study, out, client=client, figures=False, stream=io.StringIO())
    assert stats['ran'] == 3 and stats['skipped'] == 5
    assert all(p.stat().st_mtime_ns == mtimes[p] for p in kept)      # not rerun
    assert all(p.is_file() for p in removed)
    pd.testing.assert_frame_equal(table(out), before)
    again = st.run_study(study, out, client=client, figures=False, stream=io.StringIO())
    assert again['ran'] == 0 and again['skipped'] == 8 and again['stale_kept'] == 0
    # a record computed by other source is kept with a warning, or rerun on request
    rec = json.loads(kept[0].read_text())
    kept[0].write_text(json.dumps({**rec, 'code': 'other'}))
    log = io.StringIO()
    stale = st.run_study(study, out, client=client, figures=False, stream=log)
    assert stale['ran'] == 0 and stale['stale_kept'] == 1 and 'other coil_deploy' in log.getvalue()
    rerun = st.run_study(study, out, client=client, figures=False, rerun_stale=True,
                         stream=io.StringIO())
    assert rerun['ran'] == 1 and json.loads(kept[0].read_text())['code'] == rec['code']


def test_same_seed_same_table_other_seed_other_table(small, client, tmp_path):
    _, out, _ = small
    same = st.run_study(st.load_study(write(tmp_path, lhs_study(3), 'a.yaml')),
                        tmp_path / 'a', client=client, figures=False, stream=io.StringIO())
    assert same['ran'] == 8
    pd.testing.assert_frame_equal(table(tmp_path / 'a'), table(out))
    st.run_study(st.load_study(write(tmp_path, lhs_study(4), 'b.yaml')), tmp_path / 'b',
                 client=client, figures=False, stream=io.StringIO())
    assert not np.allclose(table(tmp_path / 'b')['k_e_plant'], table(out)['k_e_plant'])


def test_plant_factor_changes_only_the_plant_view(client, tmp_path):
    """k_e x 1.2 in the plant_simulator view only: F_e(T) equals a direct run with the same
    plant override (to 1e-12), the controller keeps k_e = 9, and F_e differs from nominal."""
    doc = {'scenario': str(R3A), 'set': {'/**': {'scenario.duration': 3.0}},
           'sensor_seed': 'fixed',
           'factors': {'k_e_plant': {'parameter': 'model.wall_stiffness',
                                     'node': 'plant_simulator', 'relative': True,
                                     'values': [1.0, 1.2]}}}
    st.run_study(st.load_study(write(tmp_path, doc)), tmp_path / 'out', client=client,
                 figures=False, stream=io.StringIO())
    frame = pd.read_parquet(tmp_path / 'out' / 'results.parquet').set_index('k_e_plant')
    row = frame.loc[1.2]
    assert row['plant_k_e'] == pytest.approx(10.8) and row['controller_k_e'] == 9.0
    override = tmp_path / 'plant.yaml'
    override.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'scenario.duration': 3.0}},
        'plant_simulator': {'ros__parameters': {'model.wall_stiffness': 9.0 * 1.2}}}))
    direct = run(load_scenario([R3A, override]))
    assert row['outcome'] == ('completed' if direct.completed else 'break')
    assert abs(row['f_e_final'] - direct.trace.f_e[-1]) <= 1e-12
    assert abs(frame.loc[1.0]['f_e_final'] - row['f_e_final']) > 1e-3


BAD = [
    ({'factors': {'x': {'parameter': 'model.wall_stiffnes', 'values': [1.0]}}},
     "unknown parameter 'model.wall_stiffnes'"),
    ({'factors': {'x': {'parameter': 'model.wall_stiffness', 'node': 'plant',
                        'values': [1.0]}}}, "unknown node 'plant'"),
    ({'factors': {'x': {'parameter': 'model.wall_stiffness', 'values': [9.0, -1.0]}}},
     'out of range'),
    ({'factors': {'x': {'parameter': 'sensors.fbg_noise', 'node': 'joint_controller',
                        'values': [0.0]}}}, "node 'joint_controller' does not declare"),
    ({'factors': {'x': {'parameter': 'model.wall_stiffness', 'distribution': 'cauchy',
                        'low': 1, 'high': 2}}}, "distribution 'cauchy' is unknown"),
    ({'factors': {'x': {'parameter': 'model.wall_stiffness', 'values': [9.0]}},
      'outputs': ['f_e_finall']}, "unknown output 'f_e_finall'"),
]


@pytest.mark.parametrize('doc,message', BAD)
def test_bad_study_file_exit_2_with_message(tmp_path, capsys, doc, message):
    path = write(tmp_path, {'scenario': str(R3A), **doc})
    assert st.main([str(path), '--out', str(tmp_path / 'out')]) == st.EXIT_INVALID
    err = capsys.readouterr().err
    assert message in err and 'error: invalid study' in err
    assert not (tmp_path / 'out').exists()


def test_bad_study_file_command_line_no_traceback(tmp_path):
    path = write(tmp_path, {'scenario': str(R3A), 'factors': {
        'x': {'parameter': 'model.wall_stiffness', 'node': 'plantsim', 'values': [1.0]}}})
    proc = subprocess.run([sys.executable, '-m', 'coil_deploy.study', str(path), '--out',
                           str(tmp_path / 'out')], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "unknown node 'plantsim'" in proc.stderr and 'Traceback' not in proc.stderr


def test_sample_progress_says_done_failed_remaining_rate_and_time_left():
    import io
    from coil_deploy.app.progress import SampleProgress
    pipe = io.StringIO()
    progress = SampleProgress(4, pipe, every=3600.0)     # not a terminal: a line now and then
    progress.update(False)
    progress.update(True)
    first, = pipe.getvalue().splitlines()                # the first at once, then every hour
    assert first.startswith('samples: 1 done, 0 failed, 3 remaining | ')
    progress.update(False)
    progress.update(False)
    last = pipe.getvalue().splitlines()[-1]
    assert last.startswith('samples: 3 done, 1 failed, 0 remaining | ') and last.endswith('ETA 0 s')


def test_batch_size_fills_the_target_and_leaves_work_for_every_thread():
    assert st.batch_size([], 100, 2) == 1                      # no sample time known yet
    assert st.batch_size([0.02], 1000, 2) == int(st.TASK_TARGET_S / 0.02)
    assert st.batch_size([0.001] * 5, 1000, 1) == st.MAX_BATCH
    assert st.batch_size([0.02], 9, 2) == 4                     # the end: left / threads
    assert st.batch_size([0.02], 1, 2) == 1
    assert st.batch_size([5.0], 1000, 2) == 1                   # long samples: one a task


def poison_sample(key: str):
    """A Dask worker plugin: the worker dies (os._exit) when it runs the sample ``key``,
    on every worker, restarted ones too."""
    from distributed import WorkerPlugin

    class PoisonSample(WorkerPlugin):
        name = 'poison-sample'

        def setup(self, worker) -> None:
            setup_poison(key)

    return PoisonSample()


def setup_poison(key: str) -> None:

    from coil_deploy.app import study
    original = study.run_sample

    def run_sample(task):
        if task['key'] == key:
            os._exit(3)
        return original(task)

    study.run_sample = run_sample


def test_a_worker_lost_in_a_batch_costs_only_the_sample_that_killed_it(tmp_path):
    """Samples run several to a Dask task; a worker that dies takes its task with it. The
    task's samples then run again one per task, so only the one that kills a worker is
    recorded as failed (KilledWorker), the other 7 complete."""
    import cloudpickle
    import dask
    from dask.distributed import Client
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    doc = lhs_study()
    del doc['factors']['fbg_noise']
    study = st.load_study(write(tmp_path, doc))
    samples = st.build_samples(study)
    poison = samples[5].key          # in the second batch of 3 (after one sample a thread)
    with dask.config.set({'distributed.scheduler.allowed-failures': 0}):
        cluster = st.local_cluster(2)
        client = Client(cluster)
        try:
            client.register_plugin(poison_sample(poison))
            stats = st.run_study(study, tmp_path / 'out', client=client, figures=False,
                                 stream=io.StringIO())
        finally:
            client.close()
            cluster.close()
    frame = pd.read_parquet(tmp_path / 'out' / 'results.parquet')
    failed = frame[frame['status'] != 'ok']
    assert list(failed['key']) == [poison], failed[['key', 'error']]
    assert 'KilledWorker' in failed['error'].iloc[0]
    assert (frame['status'] == 'ok').sum() == 7 and stats['failed'] == 1
    assert stats.get('resubmitted', 0) >= 2, stats      # it was lost in a batch, rerun alone


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_an_interrupted_study_keeps_every_finished_sample_and_resumes(tmp_path, sig):
    """Ctrl-C (SIGINT) or a batch system's SIGTERM while samples run: exit 130, every
    finished sample on disk and in results.parquet, and a rerun runs only the rest."""
    import signal
    import time
    doc = lhs_study()
    del doc['factors']['fbg_noise']
    doc['samples'] = 64
    doc['set'] = {'/**': {'scenario.duration': 6.0}}
    path = write(tmp_path, doc)
    out = tmp_path / 'out'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    argv = [sys.executable, '-m', 'coil_deploy.study', str(path), '--out', str(out),
            '--workers', '2', '--no-figures']
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while not list((out / 'samples').glob('*.json')) and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=120)
    finished = sorted((out / 'samples').glob('*.json'))
    assert proc.returncode == 130, err[-2000:]
    assert 0 < len(finished) < 64, f'{len(finished)} samples finished before the signal'
    assert not list((out / 'samples').glob('*.tmp'))
    frame = pd.read_parquet(out / 'results.parquet')
    assert len(frame) == len(finished) and (frame['status'] == 'ok').all()
    rerun = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f'{len(finished)} already in' in rerun.stderr and \
        f'{64 - len(finished)} to run' in rerun.stderr, rerun.stderr
    assert len(pd.read_parquet(out / 'results.parquet')) == 64
