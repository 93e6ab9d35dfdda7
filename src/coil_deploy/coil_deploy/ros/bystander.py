"""bystander: a node that joins the domain mid-run, listens, and leaves.

    python -m coil_deploy.ros.bystander --topics /fbg/joint_states /diagnostics \\
        [--qos topic|echo|default|best_available|sensor_data] [--join-after S] [--stay S] \\
        [--repeat K --pause S [--until-idle | --while-pid PID]] [--poll-graph HZ] [--raw] \\
        [--name NAME]

What `ros2 topic echo`, rqt or a Foxglove bridge do to a running graph: a new DDS
participant appears (participant and endpoint discovery with every process of the graph),
subscribes, takes messages (deserialised, as those tools do, unless --raw), and leaves.
It sleeps ``--join-after`` s before rclpy.init, so the participant is created then, not at
process start; it listens ``--stay`` s once subscribed, then destroys its node and shuts its
context down (the participant's removal is discovery traffic too). ``--repeat K`` joins and
leaves K times, each time as a new participant, ``--pause`` s apart (``--until-idle``: until
a join finds no publisher of its topics after earlier ones did: the graph has gone;
``--while-pid``: while the process PID lives, e.g. the graph's bringup.py: a join on a
starved machine may discover nothing in its stay, which ends --until-idle early).

A topic may carry its own QoS as ``/topic:mode``; modes: ``topic`` its role's profile in
contract/topics.py (reliable; transient local for node outputs: the writer re-sends its
history to the newcomer; no liveliness lease requested, so it matches lockstep and
realtime writers), ``echo`` what ``ros2 topic echo`` does (sensor_data, made reliable /
transient local when every publisher discovered within 2 s of the join is), ``default``
rclpy's default (reliable, volatile, keep last 10), ``best_available`` rclpy's
qos_profile_best_available (resolved when the subscription is made: in a participant that
has just joined, before it has discovered the writers; the writers then refuse it,
incompatible LIVELINESS, and each logs a warning), ``sensor_data`` best effort. ``all``
subscribes every topic of design.md.

Prints its report as one JSON line on stdout after every join and once more at the end
(``final``: true; read the last line): per topic the messages received, the first and last stamp
(s; sim time in lockstep) and arrival (time.monotonic, comparable between processes of this
machine); per join, when it joined, subscribed and left (monotonic, and time.time as the
ROS log stamps), what it received and the stamps it saw. Exit 0; 2 for a bad option or a
topic whose type is neither in design.md nor seen on the graph in any join.
The domain is the environment's ROS_DOMAIN_ID: the same as the graph it watches.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

_T0 = time.monotonic()      # --join-after counts from here (the imports below take ~1 s)

from coil_deploy.contract.exit_codes import EXIT_COMPLETED, EXIT_INVALID  # noqa: E402
from coil_deploy.contract.topics import BY_NAME, TOPICS  # noqa: E402

QOS_MODES = ('topic', 'echo', 'default', 'best_available', 'sensor_data')
ECHO_DISCOVERY_S = 2.0       # how long 'echo' waits for a topic's publishers to be discovered


def parse_topics(items, default_mode: str) -> list[tuple[str, str]]:
    """``['/a', '/b:default', 'all']`` -> [(topic, qos mode)], in order, no repeats.
    Raises ValueError naming a bad entry."""
    out: dict[str, str] = {}
    for item in items:
        for part in item.split(','):          # '--topics a,b' as well as '--topics a b'
            part = part.strip()
            if not part:
                continue
            name, _, mode = part.partition(':')
            mode = mode or default_mode
            if mode not in QOS_MODES:
                raise ValueError(f"--topics: '{part}': QoS mode '{mode}' is not one of "
                                 f"{', '.join(QOS_MODES)}")
            names = [t.name for t in TOPICS] if name == 'all' else [name]
            for n in names:
                if not n.startswith('/'):
                    raise ValueError(f"--topics: '{part}': a topic name starts with '/'")
                out.setdefault(n, mode)
    if not out:
        raise ValueError('--topics: no topic given')
    return list(out.items())


def profile_for(topic: str, mode: str, publishers=()):
    """The rclpy QoS profile of a QoS mode for ``topic`` (module docstring); ``publishers``:
    the topic's discovered publishers (rclpy TopicEndpointInfo), for 'echo'."""
    from rclpy.qos import (DurabilityPolicy, QoSProfile, ReliabilityPolicy,
                           qos_profile_best_available, qos_profile_sensor_data)
    if mode == 'topic':
        from coil_deploy.ros.qos import qos
        role = BY_NAME[topic].role if topic in BY_NAME else 'status'
        return qos(role)                      # no lease: matches writers with or without
    if mode == 'default':
        return QoSProfile(depth=10)
    if mode == 'best_available':
        return qos_profile_best_available
    profile = QoSProfile(history=qos_profile_sensor_data.history,
                         depth=qos_profile_sensor_data.depth,
                         reliability=qos_profile_sensor_data.reliability,
                         durability=qos_profile_sensor_data.durability)
    if mode == 'echo' and publishers:
        # ros2topic's choose_qos: reliable / transient local when every publisher is
        pubs = [p.qos_profile for p in publishers]
        if all(q.reliability == ReliabilityPolicy.RELIABLE for q in pubs):
            profile.reliability = ReliabilityPolicy.RELIABLE
        if all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in pubs):
            profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return profile


def others_publishing(node, topic: str) -> int:
    """The publishers of ``topic`` that are not ``node``'s own."""
    me = (node.get_name(), node.get_namespace())
    return sum((p.node_name, p.node_namespace) != me
               for p in node.get_publishers_info_by_topic(topic))


def _publishers(node, topic: str, executor, deadline: float):
    """The topic's publishers as discovered until ``deadline`` (monotonic; 'echo' mode)."""
    while True:
        found = node.get_publishers_info_by_topic(topic)
        if found or time.monotonic() >= deadline:
            return found
        executor.spin_once(timeout_sec=0.05)


def _stamp_s(msg) -> float | None:
    """The stamp of a message in s: its header's, /clock's clock, a MarkerArray's first
    marker's; None if it has none."""
    stamp = getattr(getattr(msg, 'header', None), 'stamp', None)
    if stamp is None:
        stamp = getattr(msg, 'clock', None)
    if stamp is None and getattr(msg, 'markers', None):
        stamp = msg.markers[0].header.stamp
    return None if stamp is None else stamp.sec + 1e-9 * stamp.nanosec


class Tally:
    """What one topic delivered, over every join."""

    def __init__(self) -> None:
        self.count = 0
        self.first_stamp = self.last_stamp = None
        self.first_arrival = self.last_arrival = None

    def __call__(self, msg) -> None:
        now = time.monotonic()
        self.count += 1
        if self.first_arrival is None:
            self.first_arrival = now
        self.last_arrival = now
        s = None if isinstance(msg, bytes) else _stamp_s(msg)
        if s is not None:
            if self.first_stamp is None:
                self.first_stamp = s
            self.last_stamp = s

    def as_dict(self) -> dict:
        return {'count': self.count, 'first_stamp': self.first_stamp,
                'last_stamp': self.last_stamp, 'first_arrival': self.first_arrival,
                'last_arrival': self.last_arrival}


def _resolve_type(node, topic: str, executor, deadline: float) -> str | None:
    """The type name of a topic not in design.md, as the graph reports it (what rqt's
    topic monitor does), waiting for it until ``deadline`` (monotonic)."""
    while time.monotonic() < deadline:
        for name, types in node.get_topic_names_and_types():
            if name == topic and types:
                return types[0]
        executor.spin_once(timeout_sec=0.1)
    return None


def visit(topics, stay: float, raw: bool, poll_graph: float, name: str,
          tallies: dict[str, Tally], types: dict[str, str]) -> dict:
    """One join: a new context (a new DDS participant), a node, its subscriptions; listen
    for ``stay`` s; leave cleanly. Returns the join's record, with what it received.
    ``types``: the type names of topics outside design.md found so far (filled here)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from coil_deploy.ros.inputs import message_class
    record = {'joined': time.monotonic(), 'joined_wall': time.time()}
    mine = {t: Tally() for t, _ in topics}         # this visit's share of ``tallies``
    context = rclpy.Context()
    from coil_deploy.ros.qos import use_dds_profiles
    use_dds_profiles()
    rclpy.init(context=context)
    node = executor = None
    try:
        node = rclpy.create_node(name, context=context)
        # rclpy's default executor: what ros2 topic echo and rqt spin
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        unresolved = []
        # one wait for discovery per join, shared by the topics ('echo', other types)
        deadline = time.monotonic() + ECHO_DISCOVERY_S
        for topic, mode in topics:
            type_name = BY_NAME[topic].type if topic in BY_NAME else types.get(topic) or \
                _resolve_type(node, topic, executor, max(deadline, record['joined'] + stay))
            if type_name is None:
                unresolved.append(topic)
                continue
            types.setdefault(topic, type_name)

            def take(msg, _all=tallies[topic], _mine=mine[topic]):
                _all(msg)
                _mine(msg)
            pubs = _publishers(node, topic, executor, deadline) if mode == 'echo' else ()
            node.create_subscription(message_class(type_name), topic, take,
                                     profile_for(topic, mode, pubs), raw=raw)
        record['subscribed'] = time.monotonic()
        record['subscribed_wall'] = time.time()
        end = record['subscribed'] + stay
        next_poll = time.monotonic()
        while time.monotonic() < end and rclpy.ok(context=context):
            if poll_graph > 0 and time.monotonic() >= next_poll:
                node.get_topic_names_and_types()     # rqt_graph / ros2 topic list
                node.get_node_names_and_namespaces()
                next_poll += 1.0 / poll_graph
            executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))
        # publishers discovered per topic, this node's own (its /rosout) apart: a topic that
        # said nothing meanwhile (diagnostics come at start and end) was still seen; a
        # graph that has gone leaves none (--until-idle), although the own /rosout writer
        # made every join look busy once the graph discovered it in time (a soak of
        # 2026-12-20 whose bystanders never left)
        record['publishers'] = {t: others_publishing(node, t) for t, _ in topics}
        record['unresolved'] = unresolved
    finally:
        # Leave: destroy the node (its endpoints are unmatched at once), shut the context
        # down (the participant leaves). Bounded: a hang here must not outlive the caller
        import faulthandler
        faulthandler.dump_traceback_later(10.0, exit=True)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        faulthandler.cancel_dump_traceback_later()
        record['left'] = time.monotonic()
        record['left_wall'] = time.time()
    record['counts'] = {t: tl.count for t, tl in mine.items()}
    record['stamps'] = {t: [tl.first_stamp, tl.last_stamp] for t, tl in mine.items()
                        if tl.count and tl.first_stamp is not None}
    return record


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists (and is not a zombie: an exited child of another
    process counts as gone)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except (OSError, IndexError):
        return False


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--topics', nargs='+', required=True,
                    help="topics ('/name' or '/name:qos'), or 'all'")
    ap.add_argument('--qos', default='topic', choices=QOS_MODES,
                    help='QoS mode of topics without their own (default: topic)')
    ap.add_argument('--join-after', type=float, default=0.0,
                    help='s to wait before joining the domain (default 0)')
    ap.add_argument('--stay', type=float, default=2.0,
                    help='s to listen per join, once subscribed (default 2)')
    ap.add_argument('--repeat', type=int, default=1, help='joins, each a new participant')
    ap.add_argument('--until-idle', action='store_true',
                    help='stop repeating after a join that found no publisher of its topics '
                         'once an earlier one found some (the graph has gone)')
    ap.add_argument('--while-pid', type=int, default=None,
                    help='keep repeating only while the process PID lives (the graph\'s '
                         'bringup.py): joins until the graph has gone, however slow '
                         'discovery is')
    ap.add_argument('--pause', type=float, default=0.5, help='s between joins (default 0.5)')
    ap.add_argument('--poll-graph', type=float, default=0.0,
                    help='query the ROS graph this often, Hz (rqt_graph does); 0: never')
    ap.add_argument('--raw', action='store_true', help='take wire bytes, no deserialising')
    ap.add_argument('--name', default=None, help='node name (default bystander_<pid>)')
    return ap.parse_args(argv)


def main(argv=None) -> int:
    try:
        args = parse_args(argv)
    except SystemExit as exc:                  # argparse already said what is wrong
        return EXIT_INVALID if exc.code else EXIT_COMPLETED
    problems = [f'--{k.replace("_", "-")} = {v:g} must be >= 0'
                for k, v in (('join_after', args.join_after), ('stay', args.stay),
                             ('pause', args.pause), ('poll_graph', args.poll_graph))
                if not v >= 0]
    if args.repeat < 1:
        problems.append(f'--repeat = {args.repeat} must be >= 1')
    if args.while_pid is not None:
        if args.until_idle:
            problems.append('--while-pid and --until-idle: give one of them')
        elif not _alive(args.while_pid):
            problems.append(f'--while-pid {args.while_pid}: no such process')
    try:
        topics = parse_topics(args.topics, args.qos)
    except ValueError as exc:
        problems.append(str(exc))
    if problems:
        print('bystander: ' + '; '.join(problems), file=sys.stderr)
        return EXIT_INVALID
    name = args.name or f'bystander_{os.getpid()}'
    tallies = {t: Tally() for t, _ in topics}
    import rclpy  # noqa: F401  (imported before the wait: the join is then on time)
    import coil_deploy.ros.inputs  # noqa: F401  (likewise)
    started = _T0
    time.sleep(max(0.0, _T0 + args.join_after - time.monotonic()))   # then join: mid-run
    visits, types, interrupted = [], {}, False

    def report(final: bool) -> list[str]:
        """The report so far, as one JSON line on stdout (after every visit, and at the
        end with ``final``: a bystander whose DDS teardown hangs, and is ended by the
        faulthandler watchdog, has still said what it saw until then). Returns the topics
        never resolved (a join after the graph has gone finds nothing)."""
        unresolved = sorted({t for v in visits for t in v.get('unresolved', [])} - set(types))
        print(json.dumps({'bystander': name, 'pid': os.getpid(),
                          'domain_id': int(os.environ.get('ROS_DOMAIN_ID', '0')),
                          'started': started, 'final': final,
                          'visits': [{k: x for k, x in v.items() if k != 'unresolved'}
                                     for v in visits],
                          'qos': dict(topics), 'raw': args.raw, 'interrupted': interrupted,
                          'counts': {t: tl.count for t, tl in tallies.items()},
                          'topics': {t: tl.as_dict() for t, tl in tallies.items()},
                          'unresolved': unresolved}), flush=True)
        return unresolved
    try:
        for i in range(args.repeat):
            if i:
                time.sleep(args.pause)
            if args.while_pid is not None and not _alive(args.while_pid):
                break
            visits.append(visit(topics, args.stay, args.raw, args.poll_graph, name, tallies,
                                types))
            report(final=False)
            seen = [any(v.get('publishers', {}).values()) for v in visits]
            if args.until_idle and not seen[-1] and any(seen):
                break
    except KeyboardInterrupt:           # stopped from outside: the visit left; report
        interrupted = True
    unresolved = report(final=True)
    if unresolved:
        print(f'bystander: no type found for {", ".join(unresolved)} (not a design.md '
              'topic and not on the graph)', file=sys.stderr)
        return EXIT_INVALID
    return EXIT_COMPLETED


if __name__ == '__main__':
    sys.exit(main())
