"""QoS, chosen in one place (design.md): each topic's profile from its role in
contract/topics.py, the liveliness leases of lockstep, and the recorder's readers."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from coil_deploy.contract.topics import (BY_NAME, DEPTH, DURABLE, LATCHED, LIVELINESS_LEASE_S,
                                         LIVELY_TOPICS)


def qos(role: str) -> QoSProfile:
    """The QoS of a role (topics.py): reliable everywhere (lockstep must lose nothing);
    node outputs and the latched safety state are transient local, on both ends."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH[role],
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if role in DURABLE
                      else DurabilityPolicy.VOLATILE)


def topic_qos(name: str, realtime: bool = False) -> QoSProfile:
    """A topic's QoS: its role's, plus, for the watched node outputs in lockstep, an
    AUTOMATIC liveliness lease (topics.LIVELINESS_LEASE_S) on both ends (realtime runs use
    none: the leases cost latency there, topics.py)."""
    profile = qos(BY_NAME[name].role)
    if name in LIVELY_TOPICS and not realtime:
        profile.liveliness = LivelinessPolicy.AUTOMATIC
        profile.liveliness_lease_duration = Duration(seconds=LIVELINESS_LEASE_S)
    return profile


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
