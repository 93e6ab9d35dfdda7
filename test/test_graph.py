"""The node graph as a user runs it: bringup.py starts every node as its own process.

Each run claims its own ROS_DOMAIN_ID (bringup locks one) and DDS discovery stays on
this machine.
"""

from __future__ import annotations

import json

import pytest
import yaml

from coil_deploy.bag.compare import compare
from coil_deploy.app.simulate import run_in_process
from coil_deploy.contract.topics import TOPICS
from graph_helpers import CONFIG, bringup, duration_file, unclean_exits

R3A = CONFIG / 'r3a_force_regulation.yaml'
R4A = CONFIG / 'r4a_deployment.yaml'
pytestmark = [pytest.mark.graph, pytest.mark.timeout(600)]


@pytest.fixture(scope='module')
def r3a_graph(tmp_path_factory):
    """R3-A for 1.0 s through the graph, recorded (shared by several tests)."""
    tmp = tmp_path_factory.mktemp('r3a_graph')
    files = [R3A, duration_file(tmp, 1.0)]
    proc = bringup(tmp / 'run', files, None, '--no-report')
    return tmp, files, proc


def test_bringup_completes_and_records_every_topic(r3a_graph):
    tmp, _, proc = r3a_graph
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp / 'run' / 'summary.json').read_text())
    assert summary['outcome'] == 'completed' and summary['mode'] == 'lockstep'
    # every node stopped cleanly (exit 0; 1 only from the teardown watchdog after its count)
    assert summary['exit_codes'] and not unclean_exits(summary['exit_codes']), \
        summary['exit_codes']
    meta = yaml.safe_load((tmp / 'run' / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'mcap' and info['version'] == 9
    recorded = {t['topic_metadata']['name']: (t['topic_metadata']['type'], t['message_count'])
                for t in info['topics_with_message_count']}
    for topic in TOPICS:
        assert topic.name in recorded, topic.name
        assert recorded[topic.name][0] == topic.type
    # 1 s at 500 Hz: ticks 0, 2, ..., 1000 -> 501 samples of every per-tick topic
    for name in ('/fbg/joint_states', '/fluoro/base_displacement', '/clock',
                 '/catheter/tendon_torque_cmd', '/catheter/base_velocity_cmd',
                 '/coil/injection_rate_cmd', '/coil/growth', '/plant/contact_force',
                 '/safety/status', '/controller/tip_target'):
        assert recorded[name][1] == 501, (name, recorded[name][1])
    assert recorded['/constraints/feasible_region'][1] == 11          # 10 Hz
    assert recorded['/safety/break'][1] == 1                          # latched false


def test_graph_agrees_with_in_process(r3a_graph):
    """Same commands and sensor values (every message, to the byte) and outcome."""
    tmp, files, proc = r3a_graph
    assert proc.returncode == 0, proc.stderr
    summary = run_in_process(files, tmp / 'in_process', report=False, quiet=True)
    assert summary['outcome'] == 'completed'
    diffs = compare(tmp / 'in_process' / 'bag', tmp / 'run' / 'bag',
                    [t.name for t in TOPICS if t.name != '/diagnostics'])
    # byte-identical, as the README says: the same message count on every topic and
    # every message's wire bytes equal (zero tolerance)
    bad = [d.line() for d in diffs if not d.equal]
    assert not bad, '\n'.join(bad)
    assert all(d.count_a > 0 for d in diffs if d.topic != '/safety/reset'), diffs
    graph = json.loads((tmp / 'run' / 'summary.json').read_text())
    # (the graph's summary reads |F_e| back from the recorded wrench, hypot(-F ux, -F uy):
    # the same message bytes, one rounding away from the in-process trace's F_e)
    assert graph['force']['final_N'] == pytest.approx(summary['force']['final_N'], abs=1e-15)


def test_lockstep_is_deterministic(r3a_graph, tmp_path):
    """A rerun gives message-for-message identical bags (diagnostics: same stamps)."""
    first, files, proc = r3a_graph
    assert proc.returncode == 0, proc.stderr
    again = bringup(tmp_path / 'again', files, None, '--no-report')
    assert again.returncode == 0, again.stderr
    diffs = compare(first / 'run' / 'bag', tmp_path / 'again' / 'bag',
                    [t.name for t in TOPICS if t.name != '/diagnostics'])
    bad = [d.line() for d in diffs if not d.equal]
    assert not bad, '\n'.join(bad)


def test_graph_break_exit_code_and_reason(tmp_path):
    """The literal Table 3-1 target is unreachable: break at t = 0, exit 3, named."""
    proc = bringup(tmp_path / 'run', [CONFIG / 'r3b_thesis_ch3_literal.yaml'], None,
                   '--no-report')
    assert proc.returncode == 3, proc.stderr
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['outcome'] == 'break'
    assert summary['break']['time'] == pytest.approx(0.0)
    assert summary['break']['reason'].startswith('target_unreachable')
    assert '2.10 mm' in summary['break']['reason']
    # the run ends post_break_duration (0.25 s) after the break, frozen targets
    assert summary['simulated_time_s'] == pytest.approx(0.25, abs=0.003)


@pytest.mark.parametrize('text, fragment', [
    ("/**:\n  ros__parameters:\n    model:\n      link_mass: -1.0\n", 'model.link_mass'),
    ("/**:\n  ros__parameters:\n    control:\n      rate: 300.0\n", 'control.rate'),
    ("joint_controller:\n  ros__parameters:\n    force:\n      target: 'x'\n", 'force.target'),
])
def test_invalid_scenario_refused_before_start(tmp_path, text, fragment):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text)
    proc = bringup(tmp_path / 'run', [R3A, bad])
    assert proc.returncode == 2
    assert fragment in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.graph(alone=True)       # realtime latency: after the other lane
def test_realtime_mode_runs_and_measures_latency(tmp_path):
    """Wall-clock mode: commands held between arrivals; the plant measures latency.

    With SCHED_FIFO 50, as the README asks for realtime on a 2-core machine: at normal
    priority a fresh-clone CI run (2026-12-19) completed with a loop so late that the force
    had only reached -0.072 N by 1.5 s (normal priority is tested in
    test_realtime_priority.py: the run goes on)."""
    files = [R3A, duration_file(tmp_path, 1.5)]
    proc = bringup(tmp_path / 'run', files, None, '--no-report', '--realtime',
                   '--rt-priority', '50')
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert summary['mode'] == 'realtime'
    # On this 2-core machine realtime latency depends on load (tens of ms); a lagging loop
    # can overshoot a bend limit, and then the supervisor must break, for a named reason.
    if proc.returncode == 3:
        assert summary['break']['reason'].split(':')[0] in (
            'bend_limit', 'target_outside_c_join', 'tip_outside_wall', 'force_limit',
            'sensor_stale', 'heartbeat_lost', 'supervisor_lost'), summary['break']
    else:
        assert proc.returncode == 0, proc.stderr
        assert summary['outcome'] == 'completed'
        # regulating towards F* = -0.1 N (in-process peak -0.1219 N): a realtime loop that
        # lags on a loaded machine answers later and overshoots less (a CI run: -0.0989 N)
        assert -0.13 < summary['force']['peak_N'] < -0.09
    lat = summary['latency']['at_plant']
    assert lat['commands'] > 50                   # one torque per FBG sample answered
    assert 0.0 < lat['latency_p50_ms'] <= lat['latency_p99_ms']
    assert 0.0 <= lat['late_tick_fraction'] <= 1.0
