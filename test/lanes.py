"""Two lanes (`make test` runs `pytest -n 2 --dist loadgroup`, pytest-xdist): a module that
starts the node graph, or DDS processes whose timing it asserts, is marked `graph`
(``pytestmark = [pytest.mark.graph, ...]``); every such module runs in one worker, one test
after the other, at normal priority, as the whole suite did before. Every other test runs
in the second worker at nice 19, so it takes only the CPU the graph lane leaves idle (the
suite in one process used 1.2 of the 2 cores on average: 560 s of CPU in 461 s,
2026-12-23): the graph tests see little more load than when the suite ran alone, and the
suite takes about the graph lane's time.
Without -n (a single file, a debugger) nothing changes: one process, normal priority.

Which modules are the graph's: test_lanes.py checks that every module starting bringup.py,
a node executable, a container or an rclpy context carries the marker, but for
OTHER_LANE_WITH_DDS, whose DDS use asserts no timing."""

from __future__ import annotations

import os

import pytest

GRAPH_LANE = 'graph'
OTHER_LANE = 'other'
OTHER_LANE_NICE = 19        # the other lane runs on the CPU the graph lane leaves idle
# modules with rclpy contexts or node processes but no timing claim: the other lane
# (each node built with a bad parameter must refuse it; nothing there waits on a clock)
OTHER_LANE_WITH_DDS = frozenset({'test_parameters_table.py'})


def pytest_configure(config):
    config.addinivalue_line(
        'markers', 'graph: starts the node graph or DDS processes whose timing the test '
        'asserts; runs in the serial lane at normal priority (test/lanes.py)')


def _lane(item) -> str:
    return GRAPH_LANE if item.get_closest_marker('graph') else OTHER_LANE


@pytest.hookimpl(tryfirst=True)       # before xdist's own hook reads the groups
def pytest_collection_modifyitems(config, items):
    # --dist loadgroup sends all tests of one xdist_group to one worker
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_lane(item)))


@pytest.hookimpl(tryfirst=True)       # before any fixture of the test is set up
def pytest_runtest_protocol(item, nextitem):
    """Under xdist, this worker's niceness follows the lane of the test it runs (children,
    the graph's node processes among them, inherit it). Set absolutely: the suite runs as
    root here, which may lower a niceness again."""
    worker = getattr(item.config, 'workerinput', None)      # set in xdist workers only
    if worker is None or worker.get('workercount', 1) < 2:
        return None
    want = 0 if _lane(item) == GRAPH_LANE else OTHER_LANE_NICE
    if os.getpriority(os.PRIO_PROCESS, 0) != want:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, want)
        except PermissionError as e:
            raise pytest.UsageError(f'cannot set niceness {want} for the {_lane(item)} lane '
                                    'of the suite: run it with -n 0') from e
    return None
