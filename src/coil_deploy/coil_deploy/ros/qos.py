"""QoS, chosen in one place (design.md): each topic's profile from its role in
contract/topics.py, the liveliness leases of lockstep, and the recorder's readers."""

from __future__ import annotations

import os

from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from coil_deploy.contract.topics import BY_NAME, DEPTH, DURABLE, LATCHED, LIVELY_TOPICS


def qos(role: str) -> QoSProfile:
    """The QoS of a role (topics.py): reliable everywhere (lockstep must lose nothing);
    node outputs and the latched safety state are transient local, on both ends."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH[role],
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if role in DURABLE
                      else DurabilityPolicy.VOLATILE)


def topic_qos(name: str, realtime: bool = False, lease: float = 0.0) -> QoSProfile:
    """A topic's QoS: its role's, plus, for the watched node outputs in lockstep with
    ``lease`` > 0 (graph.liveliness_lease), an AUTOMATIC liveliness lease on both ends
    (realtime runs use none: the leases cost latency there, topics.py)."""
    profile = qos(BY_NAME[name].role)
    if lease > 0 and name in LIVELY_TOPICS and not realtime:
        profile.liveliness = LivelinessPolicy.AUTOMATIC
        profile.liveliness_lease_duration = Duration(seconds=lease)
    return profile


def node_lease(node) -> float:
    """graph.liveliness_lease of a node (0 when it has none)."""
    values = getattr(node, 'values', None) or {}
    return float(values.get('graph.liveliness_lease', 0.0))


def node_qos(node, name: str) -> QoSProfile:
    """topic_qos of ``name`` for a node of the graph: its time mode, its lease."""
    return topic_qos(name, getattr(node, 'realtime', False), node_lease(node))


def recorder_qos(role: str, realtime: bool) -> QoSProfile:
    """The recorder's reader of a topic of ``role``: keep-all (a recorder that stalls for
    a moment queues, it does not drop), no lease (it accepts any writer). Realtime: best
    effort on every stream but the latched safety state, so that a recorder that falls
    behind never holds a writer back (ros/nodes/recorder.py says what that cost)."""
    profile = qos(role)
    profile.history = HistoryPolicy.KEEP_ALL
    if realtime and role != LATCHED:
        profile.reliability = ReliabilityPolicy.BEST_EFFORT
        profile.durability = DurabilityPolicy.VOLATILE
    return profile


# Fast DDS 2.x (the Jazzy wheels and packages) reads its default XML profiles from here
DDS_PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def use_dds_profiles() -> str:
    """Point Fast DDS at coil_deploy's profiles (ros/fastdds_profiles.xml: a 50 ms reliable
    heartbeat) unless the user has named a file of their own; returns the file in use.
    Called before the process's first rclpy.init (Fast DDS reads the file once, at its
    first participant); child processes inherit it."""
    if os.environ.get(DDS_PROFILES_ENV):
        return os.environ[DDS_PROFILES_ENV]
    from importlib.resources import files
    path = str(files('coil_deploy.ros') / 'fastdds_profiles.xml')
    os.environ[DDS_PROFILES_ENV] = path
    return path
