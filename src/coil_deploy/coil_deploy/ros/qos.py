"""QoS, chosen in one place (design.md): each topic's profile from its role in
contract/topics.py, the liveliness leases of lockstep, and the recorder's readers."""

from __future__ import annotations

import os

from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from coil_deploy.contract.topics import (BY_NAME, DEPTH, DURABLE, LATCHED, LIVELY_TOPICS,
                                         REALTIME_DEPTH)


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
    (realtime runs use none: the leases cost latency there, topics.py). Realtime keeps
    REALTIME_DEPTH samples, not DEPTH (topics.py says why)."""
    profile = qos(BY_NAME[name].role)
    if realtime:
        profile.depth = min(profile.depth, REALTIME_DEPTH)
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


def reader_qos(node, name: str) -> QoSProfile:
    """The QoS of a graph node's reader of ``name``: node_qos, except that in realtime it is
    best effort and volatile on every stream but the latched safety state (topics.py
    REALTIME_READERS says why). It matches the same reliable writers: a bystander
    asking for reliable delivery still gets it."""
    return realtime_reader(node_qos(node, name), BY_NAME[name].role,
                           getattr(node, 'realtime', False))


def realtime_reader(profile: QoSProfile, role: str, realtime: bool) -> QoSProfile:
    """A reader's ``profile`` made best effort and volatile in realtime, but for the
    latched safety state (the graph's readers and the recorder's)."""
    if realtime and role != LATCHED:
        profile.reliability = ReliabilityPolicy.BEST_EFFORT
        profile.durability = DurabilityPolicy.VOLATILE
    return profile


def recorder_qos(role: str, realtime: bool) -> QoSProfile:
    """The recorder's reader of a topic of ``role``: keep-all (a recorder that stalls for
    a moment queues, it does not drop), no lease (it accepts any writer). Realtime: best
    effort on every stream but the latched safety state, so that a recorder that falls
    behind never holds a writer back (ros/nodes/recorder.py says what that cost)."""
    profile = qos(role)
    profile.history = HistoryPolicy.KEEP_ALL
    return realtime_reader(profile, role, realtime)


# Fast DDS 2.x (the Jazzy wheels and packages) reads its default XML profiles from here
DDS_PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'


# use_dds_profiles with the loopback profile: the discovery range asked for (LOCALHOST),
# kept here while rmw_fastrtps is handed SYSTEM_DEFAULT (fastdds_profiles_localhost.xml
# says why); child processes inherit both
REQUESTED_RANGE_ENV = 'COIL_DEPLOY_DISCOVERY_RANGE'
RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


def requested_discovery_range() -> str:
    """The discovery range asked for: COIL_DEPLOY_DISCOVERY_RANGE once use_dds_profiles
    took over the loopback set-up, else ROS_AUTOMATIC_DISCOVERY_RANGE (ROS_LOCALHOST_ONLY=1
    counts as LOCALHOST when that is unset, as rcl reads them)."""
    return (os.environ.get(REQUESTED_RANGE_ENV) or os.environ.get(RANGE_ENV)
            or ('LOCALHOST' if os.environ.get('ROS_LOCALHOST_ONLY') == '1' else ''))


def dds_profiles_file(discovery_range: str | None = None) -> str:
    """The packaged profiles for a discovery range: fastdds_profiles_localhost.xml (one
    transport, UDP bound to 127.0.0.1, no shared memory) when DDS stays on this machine,
    fastdds_profiles.xml otherwise (a graph over containers or hosts must not announce
    127.0.0.1). ``discovery_range``: default requested_discovery_range()."""
    from importlib.resources import files
    if discovery_range is None:
        discovery_range = requested_discovery_range()
    name = ('fastdds_profiles_localhost.xml' if discovery_range.upper() == 'LOCALHOST'
            else 'fastdds_profiles.xml')
    return str(files('coil_deploy.ros') / name)


def use_dds_profiles() -> str:
    """Point Fast DDS at coil_deploy's profiles (dds_profiles_file: 30 start-up
    announcements, a 50 ms reliable heartbeat; for LOCALHOST the loopback-only transport)
    unless the user has named a file of their own; returns the file in use. With the
    loopback profile, rmw_fastrtps gets ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, so
    that it takes the profile's transports as they are instead of adding its shared-memory
    one (LOCALHOST mode does), and COIL_DEPLOY_DISCOVERY_RANGE keeps LOCALHOST; DDS stays
    on 127.0.0.1 either way (tested). Called before the process's first rclpy.init (Fast
    DDS reads the file once, at its first participant; rcl reads the range there);
    child processes inherit all three."""
    path = os.environ.get(DDS_PROFILES_ENV)
    if not path:
        path = os.environ[DDS_PROFILES_ENV] = dds_profiles_file()
    if path == dds_profiles_file('LOCALHOST'):
        os.environ[REQUESTED_RANGE_ENV] = 'LOCALHOST'
        os.environ[RANGE_ENV] = 'SYSTEM_DEFAULT'
        os.environ.pop('ROS_LOCALHOST_ONLY', None)   # rcl would force LOCALHOST mode
    return path
