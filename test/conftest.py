"""Suite-wide set-up: each test module starts with no stale Fast DDS shared memory (a process
an earlier module killed may have left some that hangs every new participant:
test/shm_hygiene.py)."""

from __future__ import annotations

import pytest

from shm_hygiene import clean_stale_segments


@pytest.fixture(autouse=True, scope='module')
def _no_stale_shared_memory():
    clean_stale_segments()
    yield
