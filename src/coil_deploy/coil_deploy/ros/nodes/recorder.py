"""recorder: records every design.md topic into a rosbag2 MCAP bag (rosbags).

Subscriptions take the wire bytes (raw=True) and write them as they arrive, with the
receive time on the ROS clock (sim time under use_sim_time) as log time. Runs inside
launch_scripts/bringup.py, or alone: ``ros2 run coil_deploy recorder --ros-args -p
bag:=DIR [-p realtime:=true]``. The bag is closed on shutdown, so an interrupted run leaves
a readable bag.

Lockstep: reliable, keep-all readers (the bag loses nothing; the plant waits for the
recorder, /recorder/progress). Realtime: best-effort readers on every stream but the latched
safety state. A reliable keep-all reader that falls behind holds its writers back: once
the writer's keep-last history (depth 1000, 2 s at 500 Hz) is full of samples the recorder
has not acknowledged, each publish() blocks for Fast DDS's max_blocking_time (100 ms). A
recorder 2-3 s behind on a loaded machine stalled the plant's FBG stream for 100 ms at
t = 3.5-3.8 s and broke 3 of 6 realtime R4-A runs on sensor_stale (measured; none of 3
without the recorder). The control loop must never wait for the bag: what the recorder
could not keep up with is lost from the bag and counted (summary.json messages_lost).
"""

from __future__ import annotations

import threading
from collections import deque

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from coil_deploy.bag.writer import BagWriter
from coil_deploy.ros.inputs import message_class
from coil_deploy.ros.qos import qos, recorder_qos
from coil_deploy.ros.runner import run_node
from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from coil_deploy.contract.topics import RECORDER_PROGRESS, TOPICS


# Topics whose messages carry no stamp: only a repeat of the very last one is dropped.
UNSTAMPED = ('/safety/break',)



class Recorder(Node):
    def __init__(self, bag_path: str | None = None, topics=TOPICS, context=None,
                 use_sim_time: bool | None = None, realtime: bool | None = None) -> None:
        overrides = [] if use_sim_time is None else [Parameter('use_sim_time',
                                                               value=use_sim_time)]
        super().__init__('recorder', context=context, parameter_overrides=overrides)
        path = bag_path or self.declare_parameter(
            'bag', 'bag', ParameterDescriptor(description='output bag directory (new)',
                                              read_only=True)).value
        if realtime is None:
            realtime = self.declare_parameter(
                'realtime', False, ParameterDescriptor(
                    description='true: best-effort readers (never hold a realtime graph '
                                'back); false: reliable keep-all (lockstep)',
                    read_only=True)).value
        self.realtime = bool(realtime)
        self.bag = BagWriter(path, topics)
        self.lock = threading.Lock()
        self.counts = {t.name: 0 for t in topics}
        self.duplicates = 0
        self.last_clock_ns = -1             # newest /clock written (drain check)
        self.closed = False
        self.progress = self.create_publisher(Header, RECORDER_PROGRESS.name,
                                              qos(RECORDER_PROGRESS.role))
        self.subscriptions_by_topic = {}
        for topic in topics:
            # realtime: best effort, never back-pressuring a writer (module docstring)
            profile = recorder_qos(topic.role, self.realtime)
            self.subscriptions_by_topic[topic.name] = self.create_subscription(
                message_class(topic.type), topic.name, self._writer_for(topic.name), profile,
                raw=True)

    def _writer_for(self, name: str):
        is_clock = name == '/clock'
        window = 1 if name in UNSTAMPED else 16     # a Bool repeats legitimately
        recent: deque = deque(maxlen=window)        # the messages written last

        def write(data: bytes) -> None:
            now = self.get_clock().now().nanoseconds
            with self.lock:
                if self.closed:
                    return
                # A lockstep node repeats its last outputs when it waited a second
                # (stall recovery); the bag keeps each sample once. Stamped messages
                # carry their stamp in their bytes, so equal bytes are the same sample.
                if data in recent:
                    self.duplicates += 1
                    return
                recent.append(data)
                self.bag.write(name, now, data)
                self.counts[name] += 1
                if is_clock:
                    self.last_clock_ns = (int.from_bytes(data[4:8], 'little', signed=True)
                                          * 1_000_000_000
                                          + int.from_bytes(data[8:12], 'little'))
                if is_clock and self.counts[name] % 25 == 1:
                    # tell the lockstep plant how far the bag is (flow control)
                    self.progress.publish(Header(stamp=Time(
                        sec=int.from_bytes(data[4:8], 'little', signed=True),
                        nanosec=int.from_bytes(data[8:12], 'little')), frame_id='recorder'))
        return write

    def close(self) -> None:
        with self.lock:
            if not self.closed:
                self.closed = True
                self.bag.close()

    on_exit = close        # run_node calls it at exit (not the lifecycle on_shutdown)


def main(args=None) -> int:
    return run_node('recorder', Recorder, args)


if __name__ == '__main__':
    raise SystemExit(main())
