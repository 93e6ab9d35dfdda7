"""Composition (issue 13): the nodes in one `container` process, each still its own node.

A composed lockstep graph records the same bag as separate processes, message for message
and byte for byte (every topic but /diagnostics, whose wall-clock texts differ).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from coil_deploy.bag.compare import compare
from coil_deploy.contract.graph import COMPOSITIONS, NODE_NAMES, launches
from coil_deploy.contract.topics import TOPICS
from graph_helpers import CONFIG, ROOT, bringup, duration_file, unclean_exits

R3A = CONFIG / 'r3a_force_regulation.yaml'
pytestmark = [pytest.mark.graph, pytest.mark.timeout(600)]


def test_composed_launches_cover_every_node_once():
    for key, groups in COMPOSITIONS.items():
        runs = launches([R3A], realtime=False, recorded=True, composed=key)
        hosted = [n for launch in runs for n in launch.runs()]
        assert sorted(hosted) == sorted(NODE_NAMES), key
    all_in_one = launches([R3A], realtime=False, recorded=True, composed='all')
    assert len(all_in_one) == 1 and all_in_one[0].executable == 'container'
    argv = list(all_in_one[0].argv)
    # the plant's own parameters (not on sim time; waits for the recorder) go to it alone
    assert '--param' in argv and 'plant_simulator:use_sim_time=false' in argv
    assert argv[argv.index('--ros-args') + 1:].count('use_sim_time:=true') == 1
    with pytest.raises(ValueError, match='composition'):
        launches([R3A], realtime=False, composed='nonsense')


@pytest.mark.parametrize('args, fragment', [
    (['--nodes', 'joint_controller,no_such_node'], "unknown node 'no_such_node'"),
    (['--nodes', 'joint_controller', '--param', 'plant_simulator:x=1'], 'NODE:NAME=VALUE'),
    (['--nodes', 'joint_controller,joint_controller'], 'named twice'),
])
def test_container_refuses_bad_arguments(args, fragment):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, '-m', 'coil_deploy.ros.container', *args,
                           '--ros-args', '-p', 'realtime:=false'], env=env,
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert fragment in proc.stderr


@pytest.fixture(scope='module')
def separate_and_composed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('composition')
    files = [R3A, duration_file(tmp, 1.0)]
    separate = bringup(tmp / 'separate', files, None, '--no-report')
    composed = bringup(tmp / 'composed', files, None, '--no-report', '--composed')
    return tmp, separate, composed


def test_composed_lockstep_records_the_same_bag(separate_and_composed):
    tmp, separate, composed = separate_and_composed
    assert separate.returncode == 0, separate.stderr
    assert composed.returncode == 0, composed.stderr
    summary = json.loads((tmp / 'composed' / 'summary.json').read_text())
    assert summary['outcome'] == 'completed'
    assert summary['processes'] == {'container': list(NODE_NAMES)}
    assert set(summary['exit_codes']) == {'container'}      # one process, stopped cleanly
    assert not unclean_exits(summary['exit_codes']), summary['exit_codes']
    # every node reported its own counts, and nothing published was lost
    by_node = summary['published_messages']['nodes']['container']['by_node']
    assert sorted(by_node) == sorted(NODE_NAMES)
    assert by_node['joint_controller']['/catheter/tendon_torque_cmd'] == 501
    assert summary['messages_lost'] == {}
    diffs = compare(tmp / 'separate' / 'bag', tmp / 'composed' / 'bag',
                    [t.name for t in TOPICS if t.name != '/diagnostics'])
    bad = [d.line() for d in diffs if not d.equal]
    assert not bad, '\n'.join(bad)
    assert all(d.count_a > 0 for d in diffs if d.topic != '/safety/reset'), diffs
    # one process instead of six: less resident memory in all
    rss = json.loads((tmp / 'separate' / 'summary.json').read_text())['resident_mb']
    assert summary['resident_mb']['total'] < rss['total']


def test_launch_file_composes_the_same_way():
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        'bringup_launch', ROOT / 'src' / 'coil_deploy' / 'launch' / 'bringup.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.composition('true') == 'all' and module.composition('false') is None
    with pytest.raises(ValueError, match='composed'):
        module.composition('sometimes')
    for key in COMPOSITIONS:
        got = module.node_arguments([R3A], False, True, 0, key)
        want = [(launch.executable.split('_')[0] if launch.nodes else launch.executable,
                 list(launch.argv[1:])) for launch in launches([R3A], False, True, 0, key)]
        assert [(e, a[-len(w):]) for (e, a), (_, w) in zip(got, want)] == want, key
