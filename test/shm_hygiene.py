"""Remove Fast DDS shared-memory files that no live process holds (what `fastdds shm
clean` does; that CLI is not in the PyPI wheels).

Why: a process killed by SIGKILL (the kill tests; the orchestrator killing a node that
would not stop) can leave a port segment in /dev/shm half made or its mutex held. Every
later participant that opens that port then hangs in Fast DDS for good (py-spy here:
SharedMemTransport::OpenInputChannel -> SharedSegment -> managed_open_or_create spin_wait,
inside rclpy's Node.__init__; a CI run: after the kill tests, the next four graphs' nodes
hung before their first log line). Fast DDS 2.14 of the wheels ignores
FASTDDS_BUILTIN_TRANSPORTS (measured: a node still opens its ports), so the transport
cannot simply be switched off for those tests. A file that no process has open or mapped
is one nobody uses: removing it is safe, and the next participant makes it anew.
"""

from __future__ import annotations

import os
from pathlib import Path

SHM = Path('/dev/shm')
# port and data segments, their lock files, and the ports' named semaphores (mutexes)
PREFIXES = ('fastrtps_', 'sem.fastrtps_')


def _held() -> set[str]:
    """Names of /dev/shm files some live process has open or mapped."""
    held: set[str] = set()
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            for fd in os.listdir(f'/proc/{pid}/fd'):
                try:
                    target = os.readlink(f'/proc/{pid}/fd/{fd}')
                except OSError:
                    continue
                if target.startswith('/dev/shm/'):
                    held.add(target[len('/dev/shm/'):].split(' ')[0])
            with open(f'/proc/{pid}/maps') as maps:
                for line in maps:
                    i = line.find('/dev/shm/')
                    if i >= 0:
                        held.add(line[i + len('/dev/shm/'):].split(' ')[0].strip())
        except OSError:                 # gone meanwhile, or not ours to read
            continue
    return held


def clean_stale_segments() -> list[str]:
    """Remove every Fast DDS file of /dev/shm no live process holds; their names."""
    if not SHM.is_dir():
        return []
    candidates = [p for p in SHM.iterdir() if p.name.startswith(PREFIXES)]
    if not candidates:
        return []
    held = _held()
    removed = []
    for p in candidates:
        if p.name not in held:
            try:
                p.unlink()
                removed.append(p.name)
            except OSError:
                pass
    return removed
