"""ros/monitor.py start_plant: the orchestrator's /plant/start call says why a run did not
start (refused, with the plant's answer; unanswered while nothing moves), and a plant that
runs although its answers were lost counts as started (a realtime soak run of 2026-12-19
ended as 'the plant refused to start' while the plant ran)."""

from __future__ import annotations

import os
import threading

import pytest
from std_srvs.srv import Trigger

from coil_deploy.app.orchestration import claim_domain_id
from coil_deploy.ros.monitor import Monitor

pytestmark = pytest.mark.graph(alone=True)      # timing: after the other lane (test/lanes.py)


@pytest.fixture
def graph():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=claim_domain_id())
    monitor = Monitor(ctx, use_sim_time=True)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(monitor)
    stop = threading.Event()
    thread = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.05)
                                              for _ in iter(lambda: stop.is_set(), True)],
                              daemon=True)
    thread.start()
    yield ctx, executor, monitor
    stop.set()
    thread.join(timeout=5)
    executor.shutdown()
    rclpy.try_shutdown(context=ctx)


def _plant(ctx, executor, success: bool, message: str):
    import rclpy
    node = rclpy.create_node('plant_simulator', context=ctx)

    def answer(request, response):
        response.success, response.message = success, message
        return response
    node.create_service(Trigger, '/plant/start', answer)
    executor.add_node(node)
    return node


def test_a_refusal_is_reported_with_the_plants_answer(graph):
    ctx, executor, monitor = graph
    _plant(ctx, executor, False, 'not active (lifecycle): activate first')
    assert monitor.start_plant(timeout=10.0) == \
        'the plant refused to start: not active (lifecycle): activate first'


def test_a_started_plant_and_a_repeated_request_are_started(graph):
    ctx, executor, monitor = graph
    _plant(ctx, executor, False, 'already started')
    assert monitor.start_plant(timeout=10.0) is None


def test_unanswered_and_no_progress_says_so(graph):
    _, _, monitor = graph
    assert monitor.start_plant(timeout=1.0) == \
        '/plant/start unanswered: 1 request in 1 s, and the plant shows no progress'


def test_unanswered_but_running_counts_as_started(graph):
    _, _, monitor = graph
    monitor.sim_time = 0.002                 # /clock has moved: the plant runs
    assert monitor.start_plant(timeout=1.0) is None
