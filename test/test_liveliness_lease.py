"""graph.liveliness_lease: off by default (no lease on any writer or reader, so Fast DDS
never asserts liveliness from its event thread: that assertion deadlocked a participant
for good when a remote writer left meanwhile, gdb traces of 2026-12-20); when set, the
watched node outputs carry it in lockstep on both ends, never in realtime, and the
parameter table refuses a node_silence the lease could not beat."""

import pytest
from rclpy.duration import Duration
from rclpy.qos import LivelinessPolicy

from coil_deploy.contract.topics import LIVELY_TOPICS
from coil_deploy.core.params.table import SPEC_BY_NAME, ScenarioError
from coil_deploy.ros.qos import node_lease, topic_qos

def _lease_ns(profile) -> int:
    d = profile.liveliness_lease_duration
    return d.nanoseconds if hasattr(d, 'nanoseconds') else Duration.from_msg(d).nanoseconds


def test_no_lease_by_default():
    assert SPEC_BY_NAME['graph.liveliness_lease'].default == 0.0
    for topic in LIVELY_TOPICS:
        profile = topic_qos(topic)
        assert profile.liveliness != LivelinessPolicy.AUTOMATIC or _lease_ns(profile) == 0, topic
        assert _lease_ns(profile) == 0, topic


def test_a_lease_when_set_on_the_watched_outputs_in_lockstep_only():
    for topic in LIVELY_TOPICS:
        profile = topic_qos(topic, realtime=False, lease=0.03)
        assert profile.liveliness == LivelinessPolicy.AUTOMATIC
        assert _lease_ns(profile) == 30_000_000
        assert _lease_ns(topic_qos(topic, realtime=True, lease=0.03)) == 0
    assert _lease_ns(topic_qos('/fbg/joint_states', lease=0.03)) == 0    # not watched


def test_a_node_reads_its_lease_from_its_parameters():
    class Node:
        values = {'graph.liveliness_lease': 0.05}
    assert node_lease(Node()) == 0.05
    assert node_lease(object()) == 0.0


def test_node_silence_must_outlast_the_lease(tmp_path):
    from coil_deploy.core.params.table import load_scenario
    from graph_helpers import CONFIG
    over = tmp_path / 'lease.yaml'
    over.write_text('/**:\n  ros__parameters:\n    graph:\n      liveliness_lease: 0.1\n'
                    '    supervisor:\n      node_silence: 0.08\n')
    with pytest.raises(ScenarioError, match="'supervisor.node_silence' = 0.08 s is not longer"):
        load_scenario([CONFIG / 'r4a_deployment.yaml', over])
    over.write_text('/**:\n  ros__parameters:\n    graph:\n      liveliness_lease: 0.03\n')
    assert load_scenario([CONFIG / 'r4a_deployment.yaml', over]).values[
        'graph.liveliness_lease'] == 0.03
