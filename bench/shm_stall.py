#!/usr/bin/env python3
"""The post-kill publish stall, reproduced outside the graph (README, "The post-kill stall").

A reader process, a writer that floods the reader's topic (the victim) and this process,
a second writer to the same reader that times each of its publishes. The victim is killed
with SIGKILL while it floods; if it died inside Fast DDS's push into the reader's
shared-memory port, it left that port's interprocess mutex locked, and the next publish of
every other writer to that reader waits for Fast DDS's 1 s lock timeout, with the GIL held.
Repeated ``--kills`` times per profile; one JSON object per profile on stdout (and in
``--out``): the worst publish time after each kill and how many exceeded 100 ms.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/shm_stall.py \
        --kills 60 --profiles packaged shared-memory --out runs/bench/shm_stall.json

``packaged`` is ros/fastdds_profiles_localhost.xml, what every process here loads (user
data over loopback UDP); ``shared-memory`` is ros/fastdds_profiles.xml, the same without
its locator list (Fast DDS's default locators: shared memory between the processes of one
machine; what the graph loaded before 2026-12-24). Not part of ``make test`` (minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

_ROLE = r'''
import sys, time, rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
role = sys.argv[1]
rclpy.init()
node = Node(f'stall_{role}')
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)   # the graph's sensors
if role == 'reader':
    node.create_subscription(JointState, '/flood', lambda m: None, qos)
    print('READY', flush=True)
    rclpy.spin(node)
else:                                    # the victim: floods until killed
    pub = node.create_publisher(JointState, '/flood', qos)
    msg = JointState(name=['q1', 'q2'], position=[0.1, 0.2])
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    print('READY', flush=True)
    while True:
        pub.publish(msg)
'''


def _start(role: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, '-c', _ROLE, role], stdout=subprocess.PIPE,
                            text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    if not ready or 'READY' not in proc.stdout.readline():
        proc.kill()
        raise RuntimeError(f'the {role} process did not start')
    return proc


def measure(kills: int, flood_s: float = 0.3, watch_s: float = 1.5) -> list[float]:
    """Worst publish time [ms] of this process's writer after each kill of the victim."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = Node('stall_timer')
    pub = node.create_publisher(JointState, '/flood',
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    msg = JointState(name=['q1', 'q2'], position=[0.1, 0.2])
    reader = _start('reader')
    worst_ms = []
    try:
        for _ in range(kills):
            victim = _start('victim')
            until = time.monotonic() + flood_s
            while time.monotonic() < until:
                pub.publish(msg)
                time.sleep(0.0005)
            os.kill(victim.pid, signal.SIGKILL)
            worst, until = 0.0, time.monotonic() + watch_s
            while time.monotonic() < until:
                t0 = time.perf_counter()
                pub.publish(msg)
                worst = max(worst, time.perf_counter() - t0)
                time.sleep(0.0005)
            victim.wait()
            worst_ms.append(round(1e3 * worst, 2))
    finally:
        reader.kill()
        reader.wait()
        node.destroy_node()
        rclpy.shutdown()
    return worst_ms


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--kills', type=int, default=60)
    ap.add_argument('--profiles', nargs='+', default=['packaged', 'shared-memory'],
                    choices=['packaged', 'shared-memory'])
    ap.add_argument('--out', type=Path)
    ap.add_argument('--child', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:                          # one profile in a fresh process (one DDS setup)
        print(json.dumps(measure(args.kills)))
        return 0
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST':
        ap.error('set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (discovery stays on this machine)')
    from coil_deploy.app.orchestration import claim_domain_id
    from coil_deploy.ros.qos import dds_profiles_file
    paths = {'packaged': dds_profiles_file('LOCALHOST'),
             'shared-memory': dds_profiles_file('SUBNET')}
    results = []
    for name in args.profiles:
        env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=paths[name],
                   ROS_DOMAIN_ID=str(claim_domain_id()))
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, __file__, '--kills', str(args.kills),
                               '--child', name], env=env, capture_output=True, text=True,
                              timeout=60 + 20 * args.kills)
        if proc.returncode != 0:
            raise RuntimeError(f'{name}: {proc.stderr[-500:]}')
        worst = json.loads(proc.stdout.strip().splitlines()[-1])
        results.append({'profile': name, 'kills': len(worst),
                        'stalls_over_100ms': sum(w > 100 for w in worst),
                        'worst_publish_ms': max(worst),
                        'median_worst_publish_ms': sorted(worst)[len(worst) // 2],
                        'worst_publish_ms_per_kill': worst,
                        'wall_s': round(time.monotonic() - t0, 1)})
        print(json.dumps({k: v for k, v in results[-1].items()
                          if k != 'worst_publish_ms_per_kill'}), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
