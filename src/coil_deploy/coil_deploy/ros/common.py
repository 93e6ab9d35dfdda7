"""What every coil_deploy node shares: parameters from the core's table, QoS, main().

Parameters are declared from core.params.SPECS with a ParameterDescriptor (description,
unit, range, read-only) and checked by the same rule the in-process simulation uses; a
bad value refuses to start with a message naming node, parameter, value and range.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from coil_deploy.core.params.table import SPECS, ScenarioError, check_consistency, coerce, specs_for
from coil_deploy.core.params.table import Scenario
from coil_deploy.contract.topics import BY_NAME, DEPTH, DURABLE, LIVELINESS_LEASE_S, LIVELY_TOPICS

from coil_deploy.contract.exit_codes import EXIT_INVALID


def qos(role: str) -> QoSProfile:
    """The QoS of a role (topics.py): reliable everywhere (lockstep must lose nothing);
    node outputs and the latched safety state are transient local, on both ends."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH[role],
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if role in DURABLE
                      else DurabilityPolicy.VOLATILE)


# The time mode of this process's node (declare_mode): leases only in lockstep
_REALTIME = False


def topic_qos(name: str) -> QoSProfile:
    """A topic's QoS: its role's, plus, for the watched node outputs in lockstep, an
    AUTOMATIC liveliness lease (topics.LIVELINESS_LEASE_S) on both ends."""
    profile = qos(BY_NAME[name].role)
    if name in LIVELY_TOPICS and not _REALTIME:
        profile.liveliness = LivelinessPolicy.AUTOMATIC
        profile.liveliness_lease_duration = Duration(seconds=LIVELINESS_LEASE_S)
    return profile


def _descriptor(spec) -> ParameterDescriptor:
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(description=f'{spec.description}{unit}; allowed '
                                        f'{spec.range_text()}', read_only=spec.read_only)
    if spec.kind == 'double' and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                     to_value=float(spec.high), step=0.0)]
    elif spec.kind == 'int' and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                        step=1)]
    return d


def declare_scenario_parameters(node: Node, node_name: str) -> dict[str, Any]:
    """Declare this node's parameters and return their validated values.

    Raises ScenarioError (naming node, parameter, value and range) for a wrong type, an
    out-of-range value or an inconsistent combination.
    """
    values: dict[str, Any] = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in specs_for(node_name):
        try:
            value = node.declare_parameter(spec.name, spec.default, _descriptor(spec)).value
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterException) as exc:
            given = overrides.get(spec.name)
            raw = given.value if given is not None else '?'
            coerce(spec, raw, node_name)        # raises the precise message where it can
            raise ScenarioError(f"{node_name}: parameter '{spec.name}' = {raw!r} refused "
                                f'({exc}); allowed {spec.range_text()}') from None
        values[spec.name] = coerce(spec, list(value) if spec.kind == 'double_array' else value,
                                   node_name)
    for spec in SPECS:                          # shared values a node does not declare
        values.setdefault(spec.name, spec.default)
    try:
        check_consistency(Scenario(values=values))
    except ScenarioError as exc:
        raise ScenarioError(f'{node_name}: {exc}') from None
    unknown = [n for n in overrides if n not in values and n not in ('use_sim_time',
                                                                     'realtime')]
    if unknown:
        raise ScenarioError(f"{node_name}: unknown parameter '{unknown[0]}' in the "
                            'parameter file (not one of the declared ones)')
    return values


def declare_mode(node: Node) -> bool:
    """The time mode: realtime (wall clock) or lockstep (the default)."""
    global _REALTIME
    _REALTIME = bool(node.declare_parameter(
        'realtime', False, ParameterDescriptor(
            description='true: wall-clock rates, commands held between arrivals; false: '
                        'lockstep on the plant\'s /clock (deterministic)',
            read_only=True)).value)
    return _REALTIME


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
            del self.by_tick[next(iter(self.by_tick))]

    def get(self, tick: int) -> Any:
        return self.by_tick.get(tick)

    def latest(self) -> Any:
        return None if self.latest_tick is None else self.by_tick[self.latest_tick]


def make_executor():
    """rclpy's EventsExecutor (about half the latency and CPU of the single-threaded one
    here); COIL_DEPLOY_EXECUTOR=single selects SingleThreadedExecutor."""
    import os
    if os.environ.get('COIL_DEPLOY_EXECUTOR', 'events') == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def run_node(name: str, factory: Callable[[], Node], args=None) -> int:
    """Jazzy main(): init, build (refuse bad parameters with exit 2), spin, clean shutdown
    on SIGINT/SIGTERM (rclpy's signal handlers raise ExternalShutdownException)."""
    return run_nodes(name, [factory], args)


def run_nodes(name: str, factories: Sequence[Callable[[], Node]], args=None) -> int:
    """run_node for one process holding several nodes (ros/container.py: composition),
    each its own rclpy Node, all on one executor; ``name`` names the process."""
    # rclpy's own handler shuts the context down on SIGINT/SIGTERM, which ends the spin
    # loop; Python's default KeyboardInterrupt on top of it would land inside whatever
    # callback runs at that moment (a 10 ms watchdog timer) and be logged as FATAL.
    stop = _stop_on_signals()
    # Every --params-file of the --ros-args sections, checked before rcl reads it: rcl
    # would raise an RCLError traceback for a missing or unparsable file.
    argv = list(sys.argv if args is None else args)
    in_ros, files = False, []
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    import yaml
    for path in files:
        problem = None
        try:
            with open(path, encoding='utf-8') as f:
                tree = yaml.safe_load(f)
            if tree is not None and not isinstance(tree, dict):     # empty: rcl takes it
                problem = "cannot be read: expected a mapping of node names to 'ros__parameters'"
        except FileNotFoundError:
            problem = 'does not exist'
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            problem = f'cannot be read: not valid YAML{where}: {what}'
        except (OSError, UnicodeDecodeError) as exc:
            problem = f'cannot be read: {exc}'
        if problem:
            print(f"{name}: refusing to start: parameter file '{path}' {problem}",
                  file=sys.stderr, flush=True)
            return EXIT_INVALID
    try:
        # rclpy's handlers would shut the context down at once, losing what is still
        # unacknowledged; ours end the spin loop, then flush_publishers() runs
        from rclpy.signals import SignalHandlerOptions
        from coil_deploy.ros.middleware import choose_transport
        choose_transport()                      # UDP, not shared memory (ros/middleware.py)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy.impl.implementation_singleton.rclpy_implementation.RCLError as exc:
        print(f'{name}: refusing to start: {exc}', file=sys.stderr, flush=True)
        return EXIT_INVALID
    nodes: list[Node] = []
    stopped = False
    counts = count_publications()
    try:
        try:
            for factory in factories:
                nodes.append(factory())
                nodes[-1].__dict__['stop_event'] = stop    # a lost orchestrator ends it
        except ScenarioError as exc:
            print(f'{name}: refusing to start: {exc}', file=sys.stderr, flush=True)
            return EXIT_INVALID
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        for node in nodes:
            apply_realtime(node)                # this thread spins the executor
        for node in nodes:
            start = getattr(node, 'on_start', None)
            if start:
                start()
        # what start-up built lives for the whole run: out of the collector's sight, so
        # that a full collection does not stop every callback (82 ms seen in a container)
        import gc
        gc.collect()
        gc.freeze()
        from coil_deploy.ros.log_cache import warm_caller_lookup
        warm_caller_lookup()                # rclpy's logger, warm (ros/log_cache.py)
        try:
            # spin_once in a loop: EventsExecutor.spin() of rclpy 7.1.6 in a process's main
            # thread neither delivers across processes nor returns on SIGINT (measured).
            while rclpy.ok() and not stop.is_set():
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown()
        for node in nodes:
            stop_loops = getattr(node, 'stop_loops', None)     # its own threads (the plant)
            if stop_loops:
                stop_loops()
        flush_publishers(nodes, counts)
        stopped = True
        return 0
    finally:
        for node in nodes:
            on_exit = getattr(node, 'on_exit', None)
            if on_exit:
                on_exit()

        def teardown():
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown()
        if not stopped:
            teardown()
        else:
            # Everything is delivered: tear DDS down (so other participants learn at once
            # that this one left), then leave without the interpreter's own finalisation
            # (1.8 s of DDS destructors). destroy_node hung, holding the GIL, in about 1 of
            # 50 stops here: faulthandler's C watchdog then prints where and exits (code 1)
            import faulthandler
            faulthandler.dump_traceback_later(3.0, exit=True)
            teardown()
            faulthandler.cancel_dump_traceback_later()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)


def apply_realtime(node: Node) -> None:
    """realtime.priority > 0: the calling thread (the one spinning the executor) on
    SCHED_FIFO, pinned to realtime.cpu if set, memory locked (ros/realtime.py); what the
    OS refuses: one warning, and the node runs on at normal priority."""
    if not node.has_parameter('realtime.priority'):
        return
    priority = node.get_parameter('realtime.priority').value
    if not priority:
        return
    if not (node.has_parameter('realtime') and node.get_parameter('realtime').value):
        # lockstep has no deadlines, and a graph busy computing on SCHED_FIFO is stopped
        # for 50 ms a second by the kernel's RT bandwidth limit (sched_rt_runtime_us):
        # that broke a composed lockstep run on heartbeat_lost (measured)
        node.get_logger().info(f'realtime.priority {priority}: not applied in lockstep '
                               '(no deadlines; normal scheduling)')
        return
    from coil_deploy.ros.realtime import configure_process, configure_thread, warning_once
    cpu = node.get_parameter('realtime.cpu').value if node.has_parameter('realtime.cpu') \
        else -1
    lock = node.get_parameter('realtime.lock_memory').value \
        if node.has_parameter('realtime.lock_memory') else True
    setup = configure_thread(priority, () if cpu < 0 else (cpu,), lock=lock)
    if setup.fifo:          # the middleware's threads too: they deliver every message
        setup.refused += configure_process(priority)
        from coil_deploy.ros.realtime import guard_process
        guard_process(node.get_logger().warning)
    warning = warning_once(setup)
    if warning:
        node.get_logger().warning(warning)
    elif not setup.refused:
        node.get_logger().info(f'executor thread: {setup.describe()}')


def _stop_on_signals():
    """SIGINT and SIGTERM set an event that ends the spin loop (between callbacks, never
    inside one)."""
    import signal
    import threading
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


class PublicationCounts(dict):
    """Messages a node published, per topic; re-sends (stall recovery) apart, because
    the recorder keeps one copy of a repeated message."""

    def __init__(self) -> None:
        super().__init__()
        self.repeats: dict[str, int] = {}
        self.repeating = False
        self.by_node: dict[str, dict[str, int]] = {}    # composed: node -> topic -> n


def count_publications() -> PublicationCounts:
    """Count every publish of every publisher this process creates from now on (before
    the node is built: a node publishes in its __init__ too)."""
    counts = PublicationCounts()
    create = Node.create_publisher

    def create_publisher(self, *args, **kwargs):
        pub = create(self, *args, **kwargs)
        topic, publish = pub.topic_name, pub.publish

        own = counts.by_node.setdefault(self.get_name(), {})

        def counted(msg):
            publish(msg)
            book = counts.repeats if counts.repeating else counts
            book[topic] = book.get(topic, 0) + 1
            if not counts.repeating:
                own[topic] = own.get(topic, 0) + 1
        pub.publish = counted
        return pub
    Node.create_publisher = create_publisher
    global _COUNTS
    _COUNTS = counts
    return counts


_COUNTS: PublicationCounts | None = None


class repeating:
    """``with repeating(node):`` publications inside are counted as re-sends."""

    def __init__(self, node: Node) -> None:
        self.counts = _COUNTS

    def __enter__(self):
        if self.counts is not None:
            self.counts.repeating = True

    def __exit__(self, *exc):
        if self.counts is not None:
            self.counts.repeating = False


def flush_publishers(node: Node | Sequence[Node], counts: PublicationCounts,
                     timeout: float = 2.0) -> None:
    """Before exiting: wait until every reliable reader (the recorder) has acknowledged
    what was published, so a stopped run loses nothing; then say what was published
    (one JSON line, which tests compare with the bag)."""
    import json
    import time
    from rclpy.duration import Duration
    unacked = []
    deadline = time.monotonic() + timeout      # shared: a reader that left never acks
    nodes = [node] if isinstance(node, Node) else list(node)
    for pub in (p for n in nodes for p in n.publishers):
        try:
            left = max(0.01, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                unacked.append(pub.topic_name)
        except Exception:                       # context already gone: nothing to wait for
            unacked.append(pub.topic_name)
    report = {'counts': dict(counts), 'repeats': counts.repeats,
              'unacknowledged': sorted(set(unacked))}
    if len(nodes) > 1:                          # composed: what each node published
        report['by_node'] = {n.get_name(): counts.by_node.get(n.get_name(), {})
                             for n in nodes}
    print('published messages: ' + json.dumps(report, sort_keys=True), flush=True)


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
    node.create_subscription(message_class(BY_NAME[topic].type), topic, callback,
                             topic_qos(topic), raw=True, **kwargs)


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
