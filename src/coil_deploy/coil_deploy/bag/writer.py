"""rosbag2 (MCAP, version 9) writing with rosbags, for the simulation and the recorder.

Bags carry the design.md topics with their QoS roles in metadata.yaml, so ``ros2 bag
play`` offers the same QoS. The writer is closed in ``finally`` blocks by its users: an
interrupted run still leaves a bag that opens.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from coil_deploy.bag.encoders import encode
from coil_deploy.bag.markers import RosbagsBackend
from coil_deploy.contract.topics import BY_NAME, DEPTH, DURABLE, TOPICS

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
# Bounded chunks: a writer killed with -9 leaves its complete chunks on disk (written and
# flushed to the OS, which keeps them); only the pending one is lost, at most this much
# wall time or this many bytes of messages. ``python -m coil_deploy.bag repair DIR``
# (bag/repair.py) recovers the complete chunks of such a bag.
CHUNK_WALL_S = 0.1
CHUNK_BYTES = 256 * 1024
_ZERO = QosTime(sec=0, nsec=0)
_INF = QosTime(sec=9223372036, nsec=854775807)


def qos_for(role: str) -> Qos:
    durable = role in DURABLE
    return Qos(history=QosHistory.KEEP_LAST, depth=DEPTH[role],
               reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL if durable else QosDurability.VOLATILE,
               deadline=_INF, lifespan=_INF, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=_INF, avoid_ros_namespace_conventions=False)


class BagWriter:
    """A rosbag2 MCAP bag with one connection per design.md topic."""

    def __init__(self, path: str | Path, topics=TOPICS) -> None:
        self.path = Path(path)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns = {}
        for topic in topics:
            self._conns[topic.name] = self._writer.add_connection(
                topic.name, topic.type, typestore=TYPESTORE,
                offered_qos_profiles=[qos_for(topic.role)])
        self.count = 0
        self.closed = False
        self._chunk_wall = time.monotonic()

    def write(self, topic: str, log_ns: int, data: bytes) -> None:
        self._writer.write(self._conns[topic], log_ns, data)
        self.count += 1
        # rosbags 0.11.9's MCAP storage (pinned) closes a chunk at 1 MiB only and keeps it
        # in memory until then: close it sooner, and hand it to the OS
        storage = self._writer.storage
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and (chunk.bio.tell() > CHUNK_BYTES or
                                  time.monotonic() - self._chunk_wall > CHUNK_WALL_S):
            storage.close_chunk()
            storage.bio.flush()
            self._chunk_wall = time.monotonic()

    def write_msg(self, topic: str, log_ns: int, msg: Any) -> None:
        """Serialize a rosbags message (for the low-rate, complex types)."""
        self.write(topic, log_ns, bytes(TYPESTORE.serialize_cdr(msg, BY_NAME[topic].type)))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()


class SimulationSink:
    """Turns the in-process simulation's outputs into bag messages (log time = stamp),
    through the per-topic encoders the nodes publish with (bag/encoders.py)."""

    def __init__(self, bag: BagWriter, h: float, q0: float | None = None) -> None:
        self.bag = bag
        self.h_ns = int(round(h * 1e9))
        self.backend = RosbagsBackend(TYPESTORE)

    def emit(self, topic: str, tick: int, payload: Any) -> None:
        ns = tick * self.h_ns
        data = encode(topic, ns, payload, self.backend)
        if isinstance(data, (bytes, bytearray)):
            self.bag.write(topic, ns, data)
        else:
            self.bag.write_msg(topic, ns, data)
