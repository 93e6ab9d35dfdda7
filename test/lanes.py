"""The suite's two lanes (`make test` runs `pytest -n 2 --dist loadgroup`, pytest-xdist).

- The graph lane: a module that starts the node graph, a node process or a DDS
  participant is marked `graph` (``pytestmark = [pytest.mark.graph, ...]``). All its
  tests run in one worker, one after the other, at normal priority, as the whole suite
  did before.
- The other lane: every other test runs in the second worker under SCHED_IDLE. It takes
  only the CPU the graph lane leaves idle (the suite in one process used 1.2 of the 2
  cores on average: 560 s of CPU in 461 s, 2026-12-23).

A graph test that asserts a latency or a watchdog's timing is marked
`graph(alone=True)`. The lane runs those last, once the other lane has finished, so they
run as alone as in the serial suite. The reason: while the other lane ran, graph tests
took 1.35-1.5x their time alone, whatever its scheduling. At nice 19 and under
SCHED_IDLE alike: half beta 18.9 -> 26 s, the reset test 13.4 -> 17-20 s. Two busy vCPUs
of this VM are slower than one. One kill -9 test measured 1004 ms against its 1000 ms
bound in such a run. The graph tests without a timing claim (lockstep results, bags,
packaging, replay) run first, beside the other lane.

SCHED_IDLE rather than nice 19 for the other lane: a woken task preempts a SCHED_IDLE
one at once, while a running nice-19 task may keep the CPU to the end of its slice.

Without -n (a single file, a debugger) nothing changes: one process, collection order,
normal priority. test_lanes.py runs a synthetic suite through these hooks. It also
checks that every module starting bringup.py, a node executable, a container or an
rclpy context carries the marker, but for OTHER_LANE_WITH_DDS, whose DDS use asserts no
timing."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

GRAPH_LANE = 'graph'
OTHER_LANE = 'other'
OTHER_LANE_NICE = 19        # (its niceness, for ps/top; SCHED_IDLE is what counts)
# How long the graph lane waits for the other lane before its timing tests. It is
# bounded below the smallest pytest-timeout of a graph module (300 s): the wait counts
# against the first such test's timeout.
OTHER_LANE_WAIT_S = 200.0
# modules with rclpy contexts or node processes but no timing claim: the other lane
# (each node built with a bad parameter must refuse it; nothing there waits on a clock)
OTHER_LANE_WITH_DDS = frozenset({'test_parameters_table.py'})


_HAS_OTHER = pytest.StashKey[bool]()          # the session has other-lane tests
_state = {'ran_other': False, 'waited': False}   # this worker's


def pytest_configure(config):
    config.addinivalue_line(
        'markers', 'graph(alone=False): starts the node graph or a DDS process; runs in '
        "the serial lane at normal priority, with alone=True after the other lane's end "
        '(test/lanes.py)')


def _lane(item) -> str:
    return GRAPH_LANE if item.get_closest_marker('graph') else OTHER_LANE


def _alone(item) -> bool:
    mark = item.get_closest_marker('graph')       # a test's own mark before its module's
    return bool(mark is not None and mark.kwargs.get('alone', False))


def _workers(config) -> int:
    worker = getattr(config, 'workerinput', None)       # set in xdist workers only
    return 0 if worker is None else int(worker.get('workercount', 1))


def _other_lane_done_file(config) -> Path:
    return Path('/tmp') / f"coil_deploy_lanes_{config.workerinput['testrunuid']}.done"


@pytest.hookimpl(tryfirst=True)       # before xdist's own hook reads the groups
def pytest_collection_modifyitems(config, items):
    # --dist loadgroup sends all tests of one xdist_group to one worker
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_lane(item)))
    if _workers(config) >= 2:
        # the timing tests last (a stable sort: otherwise collection order). Every worker
        # collects and sorts the same way, as xdist requires.
        items.sort(key=_alone)
        config.stash[_HAS_OTHER] = any(_lane(i) == OTHER_LANE for i in items)


def _set_lane_scheduling(lane: str) -> None:
    """This process (and what it starts: children inherit the policy) on its lane's
    scheduling: SCHED_OTHER at nice 0 for the graph, SCHED_IDLE for the other lane."""
    policy, nice = ((os.SCHED_OTHER, 0) if lane == GRAPH_LANE else
                    (os.SCHED_IDLE, OTHER_LANE_NICE))
    if os.sched_getscheduler(0) != policy:
        os.sched_setscheduler(0, policy, os.sched_param(0))
    if os.getpriority(os.PRIO_PROCESS, 0) != nice:
        os.setpriority(os.PRIO_PROCESS, 0, nice)


def _wait_for_other_lane(config) -> None:
    done = _other_lane_done_file(config)
    t0 = time.monotonic()
    while not done.exists() and time.monotonic() - t0 < OTHER_LANE_WAIT_S:
        time.sleep(0.2)
    if done.exists():
        done.unlink(missing_ok=True)            # (read once; /tmp keeps no litter)
    else:
        print(f'\nwarning (test/lanes.py): the other lane had not finished after '
              f'{OTHER_LANE_WAIT_S:.0f} s; the timing tests of the graph run beside it',
              file=sys.stderr)


@pytest.hookimpl(tryfirst=True)       # before any fixture of the test is set up
def pytest_runtest_protocol(item, nextitem):
    """Under xdist, this worker's scheduling follows the lane of the test it runs. Set
    absolutely: the suite runs as root here, which may leave SCHED_IDLE and lower a
    niceness again. The graph lane's first timing test waits for the other lane's end."""
    if _workers(item.config) < 2:
        return None
    lane = _lane(item)
    try:
        _set_lane_scheduling(lane)
    except PermissionError as e:
        raise pytest.UsageError(f"cannot put this worker on the {lane} lane's scheduling: "
                                'run the suite with -n 0') from e
    if lane == OTHER_LANE:
        _state['ran_other'] = True
    elif _alone(item) and not _state['waited']:
        _state['waited'] = True
        if item.config.stash.get(_HAS_OTHER, False):
            _wait_for_other_lane(item.config)
    return None


def pytest_sessionfinish(session, exitstatus):
    """The other lane's worker says it is done (after its last test, passed or not)."""
    if _workers(session.config) >= 2 and _state['ran_other']:
        _other_lane_done_file(session.config).touch()
