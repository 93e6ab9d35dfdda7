"""test/shm_hygiene.py removes only the Fast DDS shared-memory files no live process holds."""

from __future__ import annotations

import mmap
import os

import pytest

from shm_hygiene import SHM, clean_stale_segments


@pytest.mark.skipif(not SHM.is_dir(), reason='no /dev/shm on this machine')
def test_only_unheld_fast_dds_files_are_removed():
    tag = f'hygiene_test_{os.getpid()}'
    stale = SHM / f'fastrtps_{tag}_stale'
    stale_sem = SHM / f'sem.fastrtps_{tag}_mutex'
    opened = SHM / f'fastrtps_{tag}_opened'
    mapped = SHM / f'fastrtps_{tag}_mapped'
    other = SHM / f'other_{tag}'
    for p in (stale, stale_sem, opened, mapped, other):
        p.write_bytes(b'\0' * mmap.PAGESIZE)
    fd = os.open(opened, os.O_RDONLY)
    with open(mapped, 'r+b') as f:
        view = mmap.mmap(f.fileno(), mmap.PAGESIZE)
    try:
        removed = clean_stale_segments()
        assert stale.name in removed and stale_sem.name in removed
        assert not stale.exists() and not stale_sem.exists()
        assert opened.exists() and mapped.exists() and other.exists()
    finally:
        view.close()
        os.close(fd)
        for p in (opened, mapped, other):
            p.unlink(missing_ok=True)
