"""Managed start-up (ros/managed.py): activation waits until each input's reader has matched
its writers from the reader's own side (ros.inputs.unmatched_readers), refuses after
lifecycle.match_timeout naming the input; in the graph (lifecycle.await_writers 'wiring')
it waits for every writer the wiring names, a node run alone ('present') for nobody.

A reader that never matches is made here with a writer of incompatible QoS (best effort
against the reliable reader): the graph shows the writer, DDS never pairs them, as with a
reader whose discovery lags (the tick-0 hang of CI 2026-12-19)."""

from __future__ import annotations

import os
import time

import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from coil_deploy.app.orchestration import claim_domain_id
from coil_deploy.ros.inputs import subscribe, unmatched_readers
from coil_deploy.ros.managed import ManagedNode
from coil_deploy.ros.qos import topic_qos

pytestmark = pytest.mark.graph(alone=True)      # timing: after the other lane (test/lanes.py)

FBG = '/fbg/joint_states'


class Listener(ManagedNode):
    """The smallest managed node with one input (named as the FBG's wired reader)."""

    def __init__(self, context, match_timeout: float, expect: str = 'present') -> None:
        super().__init__('joint_controller', context=context)
        self.values = {'lifecycle.match_timeout': match_timeout,
                       'lifecycle.await_writers': expect}
        self.errors: list[str] = []

    def configure_endpoints(self) -> None:
        subscribe(self, FBG, lambda data: None)


@pytest.fixture
def context():
    import rclpy
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=claim_domain_id())
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _until(cond, timeout: float = 10.0) -> bool:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            return False
        time.sleep(0.01)
    return True


def _state(node) -> str:
    return node._state_machine.current_state[1]


def test_a_node_alone_activates_at_once(context):
    node = Listener(context, match_timeout=5.0)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert unmatched_readers(node, node.input_subscriptions, 'present') == []
        t0 = time.monotonic()
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert time.monotonic() - t0 < 1.0 and node.active
    finally:
        node.destroy_node()


def test_activation_waits_for_the_reader_side_and_refuses_after_the_timeout(context):
    import rclpy
    node = Listener(context, match_timeout=0.5)
    plant = rclpy.create_node('plant_simulator', context=context)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        never = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        bad = plant.create_publisher(JointState, FBG, never)
        # the graph shows the plant's writer, the reader never matches it
        assert _until(lambda: node.count_publishers(FBG) == 1)
        left = unmatched_readers(node, node.input_subscriptions, 'present')
        assert left == [f'{FBG} (0 of 1 writers matched: plant_simulator)']
        t0 = time.monotonic()
        assert node.trigger_activate() != TransitionCallbackReturn.SUCCESS
        took = time.monotonic() - t0
        assert 0.5 <= took < 5.0, took
        assert not node.active and _state(node) == 'inactive'       # a retry can activate
        # a writer the reader does match: the retry activates
        plant.destroy_publisher(bad)
        plant.create_publisher(JointState, FBG, topic_qos(FBG))
        assert _until(lambda: node.input_subscriptions[FBG].get_publisher_count() == 1)
        assert unmatched_readers(node, node.input_subscriptions, 'present') == []
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert node.active and _state(node) == 'active'
    finally:
        plant.destroy_node()
        node.destroy_node()


def test_a_wired_writer_whose_node_is_on_the_domain_is_waited_for(context):
    """The plant's node is there but its writer not shown yet (the graph lags): the reader
    still waits for it (one wiring writer of /fbg/joint_states)."""
    import rclpy
    node = Listener(context, match_timeout=1.0)
    plant = rclpy.create_node('plant_simulator', context=context)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert _until(lambda: 'plant_simulator' in node.get_node_names())
        assert node.count_publishers(FBG) == 0
        assert unmatched_readers(node, node.input_subscriptions, 'present') == [
            f'{FBG} (0 of 1 writers matched: plant_simulator)']
    finally:
        plant.destroy_node()
        node.destroy_node()


def test_a_bystander_writer_the_reader_cannot_match_is_not_waited_for(context):
    """A foreign writer of incompatible QoS (not in the wiring) must not hold start-up
    back; a compatible one is waited for (it will be judged by writer identity)."""
    import rclpy
    node = Listener(context, match_timeout=1.0)
    other = rclpy.create_node('bystander', context=context)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        other.create_publisher(JointState, FBG,
                               QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        assert _until(lambda: node.count_publishers(FBG) == 1)
        assert unmatched_readers(node, node.input_subscriptions, 'present') == []
        other.create_publisher(JointState, FBG, topic_qos(FBG))
        assert _until(lambda: node.count_publishers(FBG) == 2)
        assert _until(lambda: unmatched_readers(node, node.input_subscriptions, 'present') == [])
        assert node.input_subscriptions[FBG].get_publisher_count() == 1
    finally:
        other.destroy_node()
        node.destroy_node()


def test_in_the_graph_a_wired_writer_is_awaited_even_before_its_node_is_seen(context):
    """'wiring' (the default, the graph): the plant's FBG writer is awaited although this
    node's graph shows neither it nor its node (a graph lagging behind DDS, measured: a
    base controller activated before its graph showed the plant, then waited 10 s for a
    tick-0 sample sent before its reader matched); refused with the way out named."""
    import rclpy
    node = Listener(context, match_timeout=0.3, expect='wiring')
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert unmatched_readers(node, node.input_subscriptions, 'wiring') == [
            f'{FBG} (0 of 1 writers matched: plant_simulator)']
        logged = []
        node.get_logger().error = logged.append         # what the refusal says
        assert node.trigger_activate() != TransitionCallbackReturn.SUCCESS
        assert not node.active
        assert len(logged) == 1 and FBG in logged[0] and 'plant_simulator' in logged[0]
        assert 'lifecycle.await_writers:=present' in logged[0]
        plant = rclpy.create_node('plant_simulator', context=context)
        plant.create_publisher(JointState, FBG, topic_qos(FBG))
        assert _until(lambda: node.input_subscriptions[FBG].get_publisher_count() == 1)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        plant.destroy_node()
    finally:
        node.destroy_node()


# --- the writer's side (ros.inputs.unmatched_subscribers) ------------------------------------

class Talker(ManagedNode):
    """The smallest managed node with one output (named as the FBG's wired writer)."""

    def __init__(self, context, match_timeout: float, recorder: bool) -> None:
        super().__init__('plant_simulator', context=context)
        self.values = {'lifecycle.match_timeout': match_timeout,
                       'lifecycle.await_writers': 'present',
                       'lifecycle.await_recorder': recorder}

    def configure_endpoints(self) -> None:
        self.create_publisher(JointState, FBG, topic_qos(FBG))


def test_activation_waits_for_the_recorder_on_the_writer_side_and_refuses_after_it(context):
    """lifecycle.await_recorder: the output's writer must have matched the recorder's
    reader (a volatile first sample sent before would be missing from the bag)."""
    import rclpy
    from coil_deploy.ros.inputs import unmatched_subscribers
    from rclpy.qos import DurabilityPolicy
    node = Talker(context, match_timeout=0.5, recorder=True)
    other = rclpy.create_node('recorder', context=context)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert unmatched_subscribers(node, 'present', recorder=True) == [
            f'{FBG} (0 of 1 readers matched: recorder)']
        assert unmatched_subscribers(node, 'present', recorder=False) == []
        # a reader the writer cannot serve (transient local asked of a volatile writer) is
        # shown in the graph but neither counted nor waited for
        durable = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        other.create_subscription(JointState, FBG, lambda m: None, durable)
        assert _until(lambda: node.count_subscribers(FBG) == 1)
        assert unmatched_subscribers(node, 'present', recorder=False) == []
        t0 = time.monotonic()
        assert node.trigger_activate() != TransitionCallbackReturn.SUCCESS
        assert 0.5 <= time.monotonic() - t0 < 5.0
        assert not node.active and _state(node) == 'inactive'
        # the recorder's reader: the writer matches it, the retry activates
        other.create_subscription(JointState, FBG, lambda m: None, topic_qos(FBG))
        pub = next(p for p in node.publishers if p.topic_name == FBG)
        assert _until(lambda: pub.get_subscription_count() == 1)
        assert unmatched_subscribers(node, 'present', recorder=True) == []
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert node.active
    finally:
        other.destroy_node()
        node.destroy_node()


def test_the_writer_waits_for_every_wired_reader_whose_node_is_on_the_domain(context):
    """'present': the joint controller's node is on the domain, its reader not shown yet:
    the plant's FBG writer waits for it."""
    import rclpy
    from coil_deploy.ros.inputs import unmatched_subscribers
    node = Talker(context, match_timeout=1.0, recorder=False)
    joint = rclpy.create_node('joint_controller', context=context)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert _until(lambda: 'joint_controller' in node.get_node_names())
        assert unmatched_subscribers(node, 'present') == [
            f'{FBG} (0 of 1 readers matched: joint_controller)']
        joint.create_subscription(JointState, FBG, lambda m: None, topic_qos(FBG))
        assert _until(lambda: unmatched_subscribers(node, 'present') == [])
    finally:
        joint.destroy_node()
        node.destroy_node()
