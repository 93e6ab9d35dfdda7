"""The DDS transport of the graph's own processes: UDP on loopback, not shared memory.

Fast DDS (rmw_fastrtps, the Jazzy default) sends between processes of one host through
shared-memory ports guarded by interprocess mutexes. A process that ends abruptly (kill -9,
the orchestrator's kill at stop, os._exit after teardown) can leave a port in a state that
its peers do not recover from. Measured here with the PyPI wheels (Fast DDS 2.14):
bringup.py hung for 10 minutes after a realtime run, its main thread blocked in
SharedMemManager::Port::regenerate_port (interprocess_mutex::lock, py-spy --native); and in
one realtime run two nodes spun at 100 % of a CPU for 25 s (the behaviour of eProsima/
Fast-DDS#2398, "explosive cpu usage using share memory transport" after a peer is killed).
The kill tests of issue 15 end processes abruptly on purpose, so the graph uses UDPv4
only (FASTDDS_BUILTIN_TRANSPORTS, Fast DDS >= 2.13): a dead peer is a socket nobody reads.

UDP costs nothing measurable here: lockstep R4-A 0.40x real time with UDPv4 against 0.32x
with the default transports in back-to-back runs (load 7), bags identical at zero
tolerance. Outside tools on the domain (ros2 topic echo, rqt, a bystander) keep their
default transports and reach the graph over UDP. A user who sets
FASTDDS_BUILTIN_TRANSPORTS keeps their choice.
"""

from __future__ import annotations

import os

TRANSPORT_VARIABLE = 'FASTDDS_BUILTIN_TRANSPORTS'
GRAPH_TRANSPORT = 'UDPv4'


def choose_transport(environ=os.environ) -> str:
    """Before rclpy.init of a graph process: UDPv4 unless the user chose; the choice."""
    return environ.setdefault(TRANSPORT_VARIABLE, GRAPH_TRANSPORT)
