"""Suite-wide set-up: each test module starts with no stale Fast DDS shared memory (a process
an earlier module killed may have left some that hangs every new participant:
test/shm_hygiene.py); the test process's own participants (probes, watchers, intruders)
use the graph's Fast DDS profiles.

The profiles make a participant announce itself 30 times at 100 ms when it starts
(ros/fastdds_profiles.xml). A probe with Fast DDS's 5 was found by a composed graph that
started after its announcements only at its next periodic one, 3 s later: the graph's
/clock never reached it and a 3 s run ended unseen (fresh-clone CI, 2026-12-20, 2 of 10
composed runs). Fast DDS reads the file at a process's first participant: set here,
before any test makes one.

The suite's two lanes (`make test`: pytest-xdist -n 2) are test/lanes.py's hooks."""

from __future__ import annotations

import pytest

from coil_deploy.ros.qos import use_dds_profiles
from lanes import (pytest_collection_modifyitems, pytest_configure,  # noqa: F401 (hooks)
                   pytest_runtest_protocol, pytest_sessionfinish)
from shm_hygiene import clean_stale_segments

use_dds_profiles()


@pytest.fixture(autouse=True, scope='module')
def _no_stale_shared_memory():
    clean_stale_segments()
    yield
