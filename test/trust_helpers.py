"""Outside rclpy nodes for the trust and process-loss tests: an intruder that publishes on
the graph's topics (its own DDS participant, in the graph's domain, as test_faults.Probe),
and a watcher that timestamps arrivals (wall time, time.time, as the Probe does)."""

from __future__ import annotations

import math
import os
import threading
import time

from graph_helpers import override, teardown_deadline

FBG = '/fbg/joint_states'
COMMANDS = ('/catheter/tendon_torque_cmd', '/catheter/base_velocity_cmd',
            '/coil/injection_rate_cmd')

# Lockstep always; realtime (on SCHED_FIFO 50, as the README asks for realtime here, with
# REALTIME_VM below) with COIL_DEPLOY_REALTIME_TESTS=1. Before REALTIME_VM they passed 10 of
# 10 standalone on 2026-12-20 but 0 of 4 in that day's fresh-clone CI run (each broke on
# its own first, sensor_stale on FBG gaps of 0.11-0.12 s: README, "Realtime on this VM").
# With it (2026-12-24): the foreign-writer ones 11 of 11 (TwistStamped) and 10 of 11
# (republisher: once bringup.py exited 0 after a right foreign_publisher break, its
# orchestrator 2.4 s behind the graph, not explained yet), the process-loss ones 7 of 7
# (plant) and 6 of 7 (bringup.py: the post-kill stall); in a later session 38 of 40 in
# 10 rounds, then 36 of 36 (README, "Fault table rows"). Not enough to gate a fresh-clone
# CI run, so they stay opt-in. At normal priority the plant stalled or broke on its own in
# every realtime run of these tests (2026-12-17).
MODES = ['lockstep'] + (['realtime'] if os.environ.get('COIL_DEPLOY_REALTIME_TESTS') else [])
REALTIME_ARGS = ('--realtime', '--rt-priority', '50')
# What these tests check in realtime is writer identity and process loss, not sensor timing:
# on this VM a realtime graph's FBG deliveries stall for 0.1-0.36 s now and then (README,
# "Realtime on this VM"), and the default staleness limit (0.1 s) then broke the graph on its
# own, sensor_stale, before the fault under test (most realtime runs of these tests,
# 2026-12-20 and 2026-12-23). Their realtime runs allow such gaps; the staleness rule is
# tested on its own (test_faults.py, the realtime dropout). Still below heartbeat_timeout
# (1 s), whose rule it is not.
REALTIME_SENSOR_TIMEOUT_S = 0.8
REALTIME_VM = ('/**:\n  ros__parameters:\n    supervisor:\n'
               f'      sensor_timeout: {REALTIME_SENSOR_TIMEOUT_S}\n')


def realtime_allowance(tmp_path, realtime: bool) -> list:
    """The REALTIME_VM parameter file to layer last in a realtime run (none in lockstep)."""
    return [override(tmp_path, 'realtime_vm.yaml', REALTIME_VM)] if realtime else []


class OutsideNode:
    """An rclpy node in its own context on ``domain``, spun in a thread."""

    def __init__(self, domain: int, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = False
        self.matched = None
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_matched(self, readers: int = 1, timeout: float = 10.0) -> float | None:
        """Wait until ``self.pub`` has matched ``readers`` subscriptions: from then the
        graph can know the intruder (before, DDS discovery is still under way: measured
        up to ~200 ms here, and a message sent then reaches nobody). Returns that time
        (time.time, also ``self.matched``), or None."""
        deadline = time.monotonic() + timeout
        while self.pub.get_subscription_count() < readers:
            if time.monotonic() > deadline:
                return None
            time.sleep(0.001)
        self.matched = time.time()
        return self.matched

    def close(self) -> None:
        import rclpy
        self._stop = True
        self._thread.join(timeout=2.0)
        with teardown_deadline():
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.ctx)


class Republisher(OutsideNode):
    """The issue's intruder: republishes each genuine FBG sample with dq1 + 2 mrad, same
    stamp. ``created``: when its publisher was made; ``first_sent``: its first message;
    ``first_sent_matched``: its first message sent while matched with every reader of the
    topic in its graph (before that DDS discovery is under way: a reader it has not matched
    receives nothing from it)."""

    def __init__(self, domain: int, name: str = 'fbg_republisher', offset: float = 0.002):
        super().__init__(domain, name)
        from sensor_msgs.msg import JointState
        from coil_deploy.ros.qos import topic_qos
        self.offset, self.sent, self.first_sent, self.first_sent_matched = offset, 0, None, None
        self.sent_matched = 0
        self._done: set = set()
        self.created = time.time()
        self.pub = self.node.create_publisher(JointState, FBG, topic_qos(FBG))
        self.node.create_subscription(JointState, FBG, self._on_fbg, topic_qos(FBG))

    def _on_fbg(self, msg) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if key in self._done:
            return                          # our own copy coming back
        self._done.add(key)
        msg.position = [msg.position[0] + self.offset] + list(msg.position[1:])
        if self.first_sent is None:
            self.first_sent = time.time()
        # sent while matched with every reader of the topic in the graph (the recorder's
        # among them): only those are sure to be in the bag (a volatile topic)
        matched = self.pub.get_subscription_count() >= max(3, self.node.count_subscribers(FBG))
        if matched and self.first_sent_matched is None:
            self.first_sent_matched = time.time()
        self.pub.publish(msg)
        self.sent += 1
        self.sent_matched += matched


class Injector(OutsideNode):
    """Publishes one plausible message on ``topic`` (a TwistStamped command or a Bool)."""

    def __init__(self, domain: int, name: str, topic: str) -> None:
        super().__init__(domain, name)
        from coil_deploy.contract.topics import BY_NAME
        from coil_deploy.ros.inputs import message_class
        from coil_deploy.ros.qos import topic_qos
        self.topic = topic
        self.cls = message_class(BY_NAME[topic].type)
        self.created = time.time()
        self.pub = self.node.create_publisher(self.cls, topic, topic_qos(topic))
        self.first_sent = None

    def send(self, stamp: float = 0.0, value=0.0) -> None:
        msg = self.cls()
        if hasattr(msg, 'header'):
            sec = math.floor(stamp)
            msg.header.stamp.sec = int(sec)
            msg.header.stamp.nanosec = int(round((stamp - sec) * 1e9))
            msg.twist.linear.x = float(value)
        else:
            msg.data = bool(value)
        if self.first_sent is None:
            self.first_sent = time.time()
        self.pub.publish(msg)


class Bystander(OutsideNode):
    """Only subscribes (as ros2 topic echo does): never a writer."""

    def __init__(self, domain: int, topics=(FBG, '/safety/break')) -> None:
        super().__init__(domain, 'quiet_bystander')
        from coil_deploy.contract.topics import BY_NAME
        from coil_deploy.ros.inputs import message_class
        from coil_deploy.ros.qos import topic_qos
        self.received = {t: 0 for t in topics}
        for t in topics:
            self.node.create_subscription(message_class(BY_NAME[t].type), t,
                                          lambda m, t=t: self._count(t), topic_qos(t))

    def _count(self, topic: str) -> None:
        self.received[topic] += 1


class Watcher(OutsideNode):
    """When the commands, FBG samples and the plant's final report arrived here (time.time)
    and when they were sent (the writer's DDS source timestamp, on the same system clock):
    this process can fall behind a fast lockstep graph, and what arrives late here was
    sent earlier. Latencies count from the sending."""

    def __init__(self, domain: int, realtime: bool = False) -> None:
        super().__init__(domain, 'loss_watcher')
        from coil_deploy.contract.topics import BY_NAME
        from coil_deploy.ros.inputs import message_class
        from coil_deploy.ros.qos import qos
        self.arrivals: dict[str, list[float]] = {t: [] for t in COMMANDS + (FBG,)}
        self.sent: dict[str, list[float]] = {t: [] for t in self.arrivals}
        self.plant_final: tuple[float, dict] | None = None
        for t in self.arrivals:
            # no liveliness lease requested: matches lockstep and realtime writers
            self.node.create_subscription(message_class(BY_NAME[t].type), t,
                                          lambda m, info, t=t: self._on(t, info),
                                          qos(BY_NAME[t].role))
        from diagnostic_msgs.msg import DiagnosticArray
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      qos('status'))

    def _on_diag(self, msg, info) -> None:
        for st in msg.status:
            kv = {v.key: v.value for v in st.values}
            if st.name == 'plant_simulator' and kv.get('finished') == 'true' \
                    and self.plant_final is None:
                # when the plant sent it (source timestamp; see the class docstring)
                self.plant_final = (1e-9 * info['source_timestamp'], kv)

    def _on(self, topic: str, info) -> None:
        self.arrivals[topic].append(time.time())
        self.sent[topic].append(1e-9 * info['source_timestamp'])

    def last_after(self, topics, t0: float) -> float | None:
        """The latest arrival on ``topics`` after ``t0``, or None."""
        late = [a for t in topics for a in self.arrivals[t] if a > t0]
        return max(late) if late else None

    def last_sent_after(self, topics, t0: float) -> float | None:
        """The latest sending (source timestamp) on ``topics`` after ``t0``, or None."""
        late = [s for t in topics for s in self.sent[t] if s > t0]
        return max(late) if late else None


def wait_started(g, realtime: bool, t: float = 1.0) -> None:
    """The procedure has run t s: on the probe's FBG arrivals (realtime) or /clock."""
    if realtime:
        p = g.probe
        ok = p.wait(lambda: len(p.fbg_arrivals) > 1 and p.fbg_arrivals[-1][1]
                    - p.fbg_arrivals[0][1] >= t or g.proc.poll() is not None, 120.0)
        if not ok or g.proc.poll() is not None:
            g.fail(f'the realtime graph did not run {t} s')
    else:
        g.wait_clock(t)
