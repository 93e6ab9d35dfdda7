#!/usr/bin/env python3
"""Play a recorded bag into the graph: what `ros2 bag play --clock` does.

    python launch_scripts/replay.py BAG [--topics T ...] [--rate R] [--loop]

Publishes the recorded messages (wire bytes as recorded) with each topic's QoS role
(topics.py: reliable; node outputs and the safety state transient local) in stamp
order, and /clock from the recorded stamps, so any node can be driven by a recording
instead of the plant. --rate 2 plays twice as fast as recorded (sim time per wall
time); --rate 0 as fast as possible. Stops at the end of the bag, or loops with --loop.
A missing, truncated or corrupt bag gets a one-line error naming the file (exit 2).
Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; uses ROS_DOMAIN_ID as given (or claims
a free one and prints it).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from coil_deploy.contract.exit_codes import EXIT_COMPLETED, EXIT_INVALID


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bag', help='rosbag2 directory (or its .mcap file)')
    ap.add_argument('--topics', nargs='+', default=None, help='only these topics')
    ap.add_argument('--rate', type=float, default=1.0,
                    help='sim seconds per wall second (0: as fast as possible; such a burst '
                         'can outrun a slow reader: prefer a finite rate)')
    ap.add_argument('--loop', action='store_true', help='start again at the end')
    ap.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    ap.add_argument('--wait-subscribers', type=float, default=10.0,
                    help='wait up to this long (s) for a subscriber on every played topic')
    return ap.parse_args(argv)


def load(bag: Path, topics):
    """[(stamp ns, topic, raw bytes)] sorted by stamp (stable: bag order within a stamp)."""
    from coil_deploy.bag.compare import read_messages
    from coil_deploy.bag.reader import read_bag
    read_bag(bag)                          # validates: BagReadError names file and fault
    msgs = read_messages(bag)
    out = []
    for topic, items in msgs.items():
        if topics is not None and topic not in topics:
            continue
        for stamp, raw, _ in items:
            out.append((stamp, topic, raw))
    order = {t: i for i, t in enumerate(msgs)}
    out.sort(key=lambda m: (m[0], order[m[1]]))
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from coil_deploy.app.orchestration import claim_domain_id
    given = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id(int(given) if given else None))
    if not given:
        print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}', flush=True)
    from coil_deploy.bag.reader import BagReadError
    bag = Path(args.bag)
    try:
        messages = load(bag, set(args.topics) if args.topics else None)
    except BagReadError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_INVALID
    except Exception as exc:              # rosbags refusing a damaged file
        print(f'error: {bag}: cannot be read ({type(exc).__name__}: {exc})', file=sys.stderr)
        return EXIT_INVALID
    if not messages:
        print(f'error: {bag}: no messages on the requested topics', file=sys.stderr)
        return EXIT_INVALID
    import rclpy
    from coil_deploy.contract import wire
    from coil_deploy.ros.qos import qos, topic_qos
    from coil_deploy.contract.topics import BY_NAME
    from coil_deploy.ros.nodes.recorder import message_class
    from coil_deploy.contract.topics import BY_NAME, CLOCK
    from coil_deploy.ros.qos import use_dds_profiles
    use_dds_profiles()
    rclpy.init()
    node = rclpy.create_node('bag_replay')
    topics = sorted({t for _, t, _ in messages})
    pubs = {}
    for t in topics:
        info = BY_NAME.get(t)
        if info is None:
            continue
        # topic_qos: the watched outputs offer their liveliness lease, as the nodes do
        pubs[t] = node.create_publisher(message_class(info.type), t,
                                        topic_qos(t) if t in BY_NAME else qos(info.role))
    clock = None
    if not args.no_clock and '/clock' not in pubs:
        from rosgraph_msgs.msg import Clock
        clock = node.create_publisher(Clock, '/clock', qos(CLOCK))
    deadline = time.monotonic() + args.wait_subscribers
    while time.monotonic() < deadline and not all(p.get_subscription_count() > 0
                                                  for p in pubs.values()):
        time.sleep(0.05)
    time.sleep(0.5)                        # let the readers match
    try:
        while True:
            t0_wall, t0_sim = time.monotonic(), messages[0][0]
            last_clock = None
            for stamp, topic, raw in messages:
                if args.rate > 0:
                    due = t0_wall + (stamp - t0_sim) * 1e-9 / args.rate
                    pause = due - time.monotonic()
                    if pause > 0:
                        time.sleep(pause)
                if clock is not None and stamp != last_clock:
                    clock.publish(wire.clock(stamp))
                    last_clock = stamp
                pub = pubs.get(topic)
                if pub is not None:
                    pub.publish(raw)
            if not args.loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        # a reliable writer destroyed before its readers acknowledged loses the rest
        from rclpy.duration import Duration
        for pub in list(pubs.values()) + ([clock] if clock else []):
            pub.wait_for_all_acked(Duration(seconds=30))
        print(f'played {len(messages)} messages on {len(pubs)} topics from {bag}', flush=True)
        # a DDS teardown can hang after all was acknowledged: then exit 0 all the same,
        # after the nodes' lifecycle.teardown_timeout (ros/exit_watchdog.py)
        from coil_deploy.ros.exit_watchdog import ExitDeadline, teardown_timeout_default
        with ExitDeadline(teardown_timeout_default(), code=EXIT_COMPLETED):
            node.destroy_node()
            rclpy.try_shutdown()
    return EXIT_COMPLETED


if __name__ == '__main__':
    from coil_deploy.ros.exit_watchdog import exit_now
    exit_now(main())        # every message is published and acknowledged
