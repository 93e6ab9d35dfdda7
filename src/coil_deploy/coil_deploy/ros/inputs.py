"""What a node receives: subscriptions through writer identity (ros/writers.py) taking
wire bytes, the few fields decoded from them (contract/cdr.py), and the samples kept by
tick for the lockstep contract."""

from __future__ import annotations

import math
from typing import Any

from rclpy.node import Node

from coil_deploy.contract.topics import BY_NAME
from coil_deploy.ros.qos import reader_qos


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def tick_of(ns: int, h_ns: int) -> int:
    return (ns + h_ns // 2) // h_ns


class TickInputs:
    """Messages of one topic kept by tick, so a lockstep node finds the sample of exactly
    the tick it needs even when a newer one has already arrived."""

    def __init__(self, keep: int = 64) -> None:
        self.by_tick: dict[int, Any] = {}
        self.latest_tick: int | None = None
        self.keep = keep

    def put(self, tick: int, value: Any) -> None:
        self.by_tick[tick] = value
        if self.latest_tick is None or tick > self.latest_tick:
            self.latest_tick = tick
        while len(self.by_tick) > self.keep:         # oldest first (insertion order)
            old = next(iter(self.by_tick))
            kept = self.by_tick.pop(old)
            if old == self.latest_tick:
                # the newest stays: it arrived before more than ``keep`` older samples (a
                # late burst; realtime, the supervisor taking every writer's samples after a
                # foreign-writer break). Evicted, latest() raised KeyError and the
                # supervisor died with exit 1 (2026-12-24, realtime republisher test)
                self.by_tick[old] = kept

    def get(self, tick: int) -> Any:
        return self.by_tick.get(tick)

    def latest(self) -> Any:
        return None if self.latest_tick is None else self.by_tick[self.latest_tick]


def message_class(type_name: str):
    """The rclpy message class of a 'pkg/msg/Name' type."""
    import importlib
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def subscribe(node: Node, topic: str, callback, on_liveliness=None) -> None:
    """Subscribe with the topic's type and QoS, taking the wire bytes (raw): the node
    decodes the few fields it needs (cdr.read_*), cheaper than rclpy message objects.
    ``on_liveliness(topic, event)``: called when a writer's liveliness changes."""
    # Writer identity (ros/writers.py): a sample is used only while every publisher of
    # the topic is one the wiring allows; the matched event re-reads the graph at once
    from rclpy.event_handler import SubscriptionEventCallbacks
    from coil_deploy.ros.writers import guard_of
    guard = guard_of(node)
    guard.add(topic)
    events = {'matched': lambda event: guard.matched(topic, event)}
    if on_liveliness is not None:
        events['liveliness'] = lambda event: on_liveliness(topic, event)
    kwargs = {'event_callbacks': SubscriptionEventCallbacks(**events)}
    if on_liveliness is not None:
        import time
        arrivals = node.__dict__.setdefault('last_arrival', {})   # topic -> monotonic
        inner = callback

        def callback(data, _inner=inner):
            arrivals[topic] = time.monotonic()
            _inner(data)
    trusted = callback

    def callback(data, _inner=trusted):
        if guard.admit(topic):
            _inner(data)
    sub = node.create_subscription(message_class(BY_NAME[topic].type), topic, callback,
                                   reader_qos(node, topic),
                                   raw=True, **kwargs)
    # activation waits until these readers have matched their writers (ros/managed.py)
    node.__dict__.setdefault('input_subscriptions', {})[topic] = sub


def _present(node: Node, expect: str) -> set[str]:
    """The nodes whose wired endpoints are waited for: every node of the graph ('wiring'),
    or those this node's graph shows ('present')."""
    from coil_deploy.contract.graph import NODE_NAMES
    return ({name for name, _ in node.get_node_names_and_namespaces()}
            if expect == 'present' else set(NODE_NAMES))


def _gap(topic: str, qos, names: list[str], shown_infos, have: int, what: str,
         writer_side: bool) -> str | None:
    """One endpoint's unmatched peers, readable (None if none): it should have matched
    ``names`` and every peer shown with a QoS the pair can match (a bystander's that it
    cannot is not waited for); ``have`` is its own matched count."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible
    shown = [i for i in shown_infos
             if qos_check_compatible(*((qos, i.qos_profile) if writer_side
                                       else (i.qos_profile, qos)))[0]
             != QoSCompatibility.ERROR]
    want = max(len(names), len(shown))
    if have >= want:
        return None
    return (f'{topic} ({have} of {want} {what} matched'
            + (f': {", ".join(names)}' if names else '') + ')')


def unmatched_readers(node: Node, subscriptions: dict, expect: str = 'wiring') -> list[str]:
    """The inputs among ``subscriptions`` (topic -> Subscription) whose reader has not yet
    matched every writer it should hear, readable; [] when all have.

    DDS discovery is not symmetric: the orchestrator's graph (and the writer's side) can
    show a pair matched while the reader has not matched the writer yet, and a volatile
    sample sent meanwhile is lost for it (a lockstep graph hung at tick 0 that way, CI
    2026-12-19). So the count is the reader's own (Subscription.get_publisher_count).
    A reader should hear every writer its graph shows with a QoS it can match, and also
    (``expect``, lifecycle.await_writers) 'wiring': every writer the wiring names for the
    topic (the graph run: a node's own graph can lag behind DDS by a second, not even
    showing the plant's node, measured); 'present': those whose node its graph shows (a
    node run alone, fed by a bag replayer); 'shown': none beyond the graph (the recorder,
    whose graph the orchestrator has checked against the wiring for the time mode)."""
    from coil_deploy.contract.sros2_policy import edges
    table, present = edges(), _present(node, expect)
    gaps = (_gap(topic, sub.qos_profile,
                 [] if expect == 'shown' else
                 [n for n in table.get(topic, ((), ()))[0] if n in present],
                 node.get_publishers_info_by_topic(topic), sub.get_publisher_count(),
                 'writers', writer_side=False)
            for topic, sub in subscriptions.items())
    return [g for g in gaps if g]


def unmatched_subscribers(node: Node, expect: str = 'wiring', recorder: bool = False
                          ) -> list[str]:
    """The outputs of ``node`` whose writer has not yet matched every reader it should
    reach, readable; [] when all have: the writer's side of what unmatched_readers checks
    on the reader's (a volatile sample is sent only to the readers its writer has matched).
    Counted on the writer's own side (Publisher.get_subscription_count) against the
    wiring's readers of the topic ('wiring'; 'present': those whose node is on the domain),
    the recorder (``recorder``, lifecycle.await_recorder) and any reader its graph shows
    with a QoS the writer can serve."""
    from coil_deploy.contract.sros2_policy import RECORDER_NODE, edges
    table, present = edges(), _present(node, expect)
    gaps = (_gap(pub.topic_name, pub.qos_profile,
                 [n for n in table.get(pub.topic_name, ((), ()))[1] if n in present]
                 + ([RECORDER_NODE] if recorder else []),
                 node.get_subscriptions_info_by_topic(pub.topic_name),
                 pub.get_subscription_count(), 'readers', writer_side=True)
            for pub in node.publishers
            # (not rclpy's own: /rosout, /parameter_events, the transition events)
            if pub.topic_name in BY_NAME)
    return [g for g in gaps if g]


def joint_values(data: bytes, names: tuple[str, ...], field: int = 2) -> tuple[int, tuple]:
    """(stamp ns, values in ``names`` order) of a JointState; ``field`` 2 position,
    3 velocity, 4 effort. Unnamed entries are taken in order; a malformed message gives
    NaN values (the supervisor breaks on them) and stamp -1 if unreadable."""
    from coil_deploy.contract import cdr
    try:
        ns, got_names, *fields = cdr.read_joint_state(data)
    except (ValueError, IndexError, UnicodeDecodeError, __import__('struct').error):
        return -1, tuple(math.nan for _ in names)
    vals = fields[field - 2]
    if got_names and all(n in got_names for n in names):
        idx = [got_names.index(n) for n in names]
    else:
        idx = list(range(len(names)))
    return ns, tuple(vals[i] if i < len(vals) else math.nan for i in idx)


def vector_values(data: bytes, n: int) -> tuple[int, tuple]:
    """(stamp ns, n doubles after the header) of a Point/Twist/WrenchStamped."""
    from coil_deploy.contract import cdr
    try:
        return cdr.read_stamped_vector(data, n)
    except (ValueError, IndexError, UnicodeDecodeError, __import__('struct').error):
        return -1, tuple(math.nan for _ in range(n))


def bool_value(data: bytes) -> bool:
    """The value of a std_msgs/Bool in wire bytes (4-byte CDR header, one byte)."""
    return len(data) > 4 and data[4] != 0


def status_broken(data: bytes) -> tuple[int, bool]:
    """(stamp ns, broken) of the supervisor's /safety/status."""
    from coil_deploy.contract import cdr
    ns, statuses = cdr.read_diagnostic_array(data)
    return ns, any(vals.get('broken') == 'true' for *_, vals in statuses)
