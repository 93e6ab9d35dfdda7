"""A bystander (what `ros2 topic echo`, rqt or a Foxglove bridge do) joining the domain of a
running graph, listening and leaving, must not break the procedure (issue 12, item 4).

Through the real graph (bringup.py), lockstep and realtime: the bystander
(coil_deploy.ros.bystander) joins again and again, each time a new DDS participant, from
start-up until the graph has gone, subscribing sensors, commands, /diagnostics and markers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from coil_deploy.app.orchestration import claim_domain_id, release_domain_id
from graph_helpers import CONFIG, ROOT, bringup, duration_file

R3A = CONFIG / 'r3a_force_regulation.yaml'
R4A = CONFIG / 'r4a_deployment.yaml'
pytestmark = [pytest.mark.graph(alone=True), pytest.mark.timeout(300)]
SENSOR, COMMAND = '/fbg/joint_states', '/catheter/tendon_torque_cmd'
MARKERS, DIAGNOSTICS = '/visualization/markers', '/diagnostics'
# a mix of QoS modes, as different tools would subscribe. best_available is not asserted
# on: a fresh participant resolves it before it has discovered the writers, which may then
# refuse it (incompatible LIVELINESS, seen here)
TOPICS = [f'{SENSOR}:topic', f'{COMMAND}:topic', '/coil/growth:topic',
          '/fluoro/base_displacement:echo', '/coil/injection_rate_cmd:best_available',
          '/safety/status:default', f'{DIAGNOSTICS}:topic', f'{MARKERS}:default',
          '/plant/contact_force:sensor_data', '/clock:best_available']


def run_with_bystander(tmp_path, files, *extra: str):
    """bringup.py with a bystander on the same domain: (bringup process, summary,
    bystander report)."""
    domain = claim_domain_id()                 # held here; bringup keeps the id it is given
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   PYTHONUNBUFFERED='1')
        bystander = subprocess.Popen(
            [sys.executable, '-m', 'coil_deploy.ros.bystander', '--topics', *TOPICS,
             '--join-after', '2.0', '--stay', '1.0', '--pause', '0.3', '--repeat', '40',
             '--until-idle', '--poll-graph', '2'],
            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            proc = bringup(tmp_path / 'run', files, domain, '--no-report', *extra)
            out, err = bystander.communicate(timeout=90)
        finally:
            if bystander.poll() is None:
                bystander.kill()
                bystander.wait()
    finally:
        release_domain_id(domain)
    (tmp_path / 'bystander.json').write_text(out)     # kept for a post-mortem
    assert bystander.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    return proc, summary, report


def check(proc, summary, report, span_end: float, start: float = 0.0):
    assert proc.returncode == 0, proc.stderr
    assert summary['outcome'] == 'completed' and summary['break'] is None, summary['break']
    assert not summary['lost_nodes']
    # it really listened: sensors, commands and markers arrived, diagnostics' writers seen
    for topic in (SENSOR, COMMAND, MARKERS, '/coil/growth', '/safety/status',
                  '/fluoro/base_displacement'):
        assert report['counts'][topic] > 0, (topic, report['counts'])
    assert any(v['publishers'][DIAGNOSTICS] > 0 for v in report['visits'])
    # and at least one visit joined or left while the procedure ran (the discovery of a
    # participant arriving or going is what disturbed the first wave's graph): its first
    # sensor sample is a later one than the start, or its last one is before the end
    inside = [v for v in report['visits'] if SENSOR in v['stamps']
              and (start < v['stamps'][SENSOR][0] or v['stamps'][SENSOR][1] < span_end)]
    assert inside, [v.get('stamps') for v in report['visits']]
    return inside


def test_bystander_mid_run_lockstep(tmp_path):
    # 3 s simulated (~6 s wall here): markers go out at 10 Hz of sim time, and with 1.5 s a
    # loaded CI run once gave the bystander's visits no marker at all (0 of ~15 sent) while
    # everything else arrived: the run must outlast a few visits
    files = [R3A, duration_file(tmp_path, 3.0)]
    proc, summary, report = run_with_bystander(tmp_path, files)
    assert summary['mode'] == 'lockstep'
    check(proc, summary, report, span_end=3.0)
    # lockstep: nothing the bystander did changes what the graph recorded or published
    assert summary['messages_lost'] == {} and summary['messages_from_elsewhere'] == {}


# Realtime: in `make soak` (5 R4-A runs with bystanders by default; `make soak
# SOAK_REALTIME=N`), not in the suite: a realtime run needs the machine to itself (a test
# lane beside it takes the CPU SCHED_FIFO nodes need), and one run tells little. Since the
# graph's realtime readers are best effort and it has no shared-memory transport (README
# "Bystanders and the soak", fourth session of 2026-12-24) the default soak's realtime
# runs completed 5 of 5 with bystanders; before, 3-4 of 5.


def test_a_bystander_does_not_count_its_own_rosout_writer():
    """On a domain with nobody else, every join finds no publisher, /rosout included
    (its own rosout writer is not the graph's: counted, it made --until-idle wait for a
    graph that had long gone, and the soak killed the bystander with its report unsaid)."""
    domain = claim_domain_id()
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        proc = subprocess.run([sys.executable, '-m', 'coil_deploy.ros.bystander', '--topics',
                               '/rosout', SENSOR, '--stay', '1.0', '--pause', '0.1',
                               '--repeat', '3'],
                              capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    finally:
        release_domain_id(domain)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(report['visits']) == 3
    assert [v['publishers'] for v in report['visits']] == \
        [{'/rosout': 0, SENSOR: 0}] * 3, report['visits']


def test_a_bystander_keeps_joining_while_the_process_lives_and_stops_after():
    """--while-pid (make soak: the graph's bringup.py): joins go on while the process
    lives, even when they find nobody (--until-idle stopped early on a starved machine),
    and stop once it has gone."""
    domain = claim_domain_id()
    began = time.monotonic()
    watched = subprocess.Popen(['sleep', '4'])
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        proc = subprocess.run([sys.executable, '-m', 'coil_deploy.ros.bystander', '--topics',
                               SENSOR, '--stay', '0.2', '--pause', '0.1', '--repeat', '200',
                               '--while-pid', str(watched.pid)],
                              capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
        ended = time.monotonic()
    finally:
        watched.kill()
        watched.wait()
        release_domain_id(domain)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(line) for line in proc.stdout.strip().splitlines()]
    report = lines[-1]
    visits = report['visits']
    # a report after every join (what a bystander that hangs in its teardown has said),
    # then the final one
    assert [len(r['visits']) for r in lines] == list(range(1, len(visits) + 1)) + \
        [len(visits)]
    assert [r['final'] for r in lines] == [False] * len(visits) + [True]
    # more than one join, although none found a publisher; fewer than --repeat: it stopped
    assert 2 <= len(visits) < 200, len(visits)
    assert all(v['publishers'] == {SENSOR: 0} for v in visits)
    # it went on as long as `sleep 4` ran, and no join began after that (a zombie counts
    # as gone: it is reaped only after the bystander ended, here; 0.5 s: one check late)
    assert ended >= began + 4.0
    assert visits[-1]['joined'] <= began + 4.5, visits[-1]['joined'] - began


@pytest.mark.parametrize('argv, fragment', [
    (['--topics', 'fbg/joint_states'], "a topic name starts with '/'"),
    (['--topics', '/fbg/joint_states:reliable'], "QoS mode 'reliable'"),
    (['--topics', '/clock', '--stay', '-1'], '--stay = -1 must be >= 0'),
    (['--topics', '/clock', '--repeat', '0'], '--repeat = 0 must be >= 1'),
    (['--topics', '/clock', '--while-pid', '2147483000'], '--while-pid 2147483000: no such'),
    (['--topics', '/clock', '--while-pid', '1', '--until-idle'],
     '--while-pid and --until-idle: give one of them'),
])
def test_bystander_refuses_bad_options(argv, fragment):
    """Before it joins any domain: exit 2 and a message naming what is wrong."""
    proc = subprocess.run([sys.executable, '-m', 'coil_deploy.ros.bystander', *argv],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and fragment in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr


@pytest.mark.parametrize('argv, fragment', [
    (['--rt-priority', '120'], '--rt-priority = 120: allowed 0 (off) or 1..99'),
    (['--lockstep-runs', '0', '--realtime-runs', '0'], 'nothing to run'),
])
def test_soak_refuses_bad_options(argv, fragment):
    """make soak's script: exit 2 and the option named, before any run starts."""
    proc = subprocess.run([sys.executable, str(ROOT / 'bench' / 'soak.py'), *argv],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and fragment in proc.stderr, (proc.returncode, proc.stderr)


def test_soak_checks_the_control_quality_of_completed_realtime_runs():
    import importlib.util
    spec = importlib.util.spec_from_file_location('soak', ROOT / 'bench' / 'soak.py')
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)

    def summary(final, dw, outcome='completed'):
        return {'outcome': outcome, 'force': {'final_N': final, 'f_star_N': -0.1},
                'delta_w': {'max_abs_after_start_plus_1s_m': dw}}
    good = soak.control_quality(summary(-0.0995, 4.1e-4), 'realtime')
    assert good['ok'] and abs(good['force_error_pct'] - 0.5) < 1e-9
    assert not soak.control_quality(summary(-0.1012, 4.1e-4), 'realtime')['ok']   # 1.2 %
    assert not soak.control_quality(summary(-0.1005, 5.48e-4), 'realtime')['ok']  # 0.548 mm
    assert not soak.control_quality(summary(-0.1, None), 'realtime')['ok']
    assert soak.control_quality(summary(-0.1, 1e-4, 'break'), 'realtime') is None
    assert soak.control_quality(summary(-0.1, 1e-4), 'lockstep') is None
