"""A node process's main(), as Jazzy's are: init, build (bad parameters refuse to start
with exit 2), spin, a clean shutdown on SIGINT/SIGTERM; one node (``ros2 run``) or several
on one executor (ros/container.py); realtime priority for the spinning thread."""

from __future__ import annotations

import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from coil_deploy.contract.exit_codes import EXIT_INVALID
from coil_deploy.core.params.table import ScenarioError
from coil_deploy.ros.parameters import check_parameter_files
from coil_deploy.ros.publications import count_publications, flush_publishers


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
    # the parameter files, read before rcl reads them (ros/parameters.py)
    problem = check_parameter_files(list(sys.argv if args is None else args))
    if problem:
        print(f'{name}: refusing to start: {problem}', file=sys.stderr, flush=True)
        return EXIT_INVALID
    try:
        # rclpy's handlers would shut the context down at once, losing what is still
        # unacknowledged; ours end the spin loop, then flush_publishers() runs
        from rclpy.signals import SignalHandlerOptions
        from coil_deploy.ros.qos import use_dds_profiles
        use_dds_profiles()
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
            # (1.8 s of DDS destructors). destroy_node can hang holding the GIL (about 1 in
            # 50 stops here): ExitDeadline prints where and still exits 0, from C
            from coil_deploy.ros.exit_watchdog import ExitDeadline, exit_now
            with ExitDeadline(_teardown_timeout(nodes), code=0):
                teardown()
            exit_now(0)


def _teardown_timeout(nodes: Sequence[Node]) -> float:
    """lifecycle.teardown_timeout of the process (the longest of its nodes')."""
    values = [n.get_parameter('lifecycle.teardown_timeout').value for n in nodes
              if n.has_parameter('lifecycle.teardown_timeout')]
    if values:
        return float(max(values))
    from coil_deploy.ros.exit_watchdog import teardown_timeout_default
    return teardown_timeout_default()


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
