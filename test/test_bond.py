"""ros/bond.py: a process bond sees its server's death at the start of the server's exit
(the robust death mutex), before the kernel has unmapped the dead process's memory and
closed its socket; an orderly end (close) is never a loss. Servers run in subprocesses
(no DDS)."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time

import pytest

from coil_deploy.ros.bond import BondWatch, address

_names = itertools.count()

SERVER = """
import sys, time
from coil_deploy.ros.bond import BondServer
server = BondServer('node', domain={domain!r})
big = bytearray({mb} << 20)
big[::4096] = b'\\1' * len(big[::4096])          # touched: the kernel must unmap it
print('ready', server.death is not None, flush=True)
for line in sys.stdin:                          # 'close': an orderly end; then 'exit'
    if line.strip() == 'close':
        server.close()
        print('closed', flush=True)
    elif line.strip() == 'exit':
        break
"""


def _domain() -> str:
    return f'test{os.getpid()}_{next(_names)}'


def _server(domain: str, mb: int = 1) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, '-c', SERVER.format(domain=domain, mb=mb)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().split() == ['ready', 'True']
    return proc


def _watch(domain: str) -> BondWatch:
    watch = BondWatch('node', domain=domain)
    deadline = time.monotonic() + 10.0
    while not (watch.poll() and watch.armed):
        assert time.monotonic() < deadline, 'bond not connected and armed within 10 s'
        time.sleep(0.005)
    return watch


def _until(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


def test_kill_9_is_seen_from_the_death_mutex_before_the_socket_closes():
    domain = _domain()
    proc = _server(domain, mb=300)
    watch = _watch(domain)
    t_kill = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    assert _until(lambda: watch.socket_closed_at is not None)
    proc.wait()
    assert watch.lost and watch.lost_by == 'owner died', (watch.lost_by, watch.lost_at)
    # measured here (idle): the mutex 0.1 ms after the kill, the socket 24 ms (300 MB)
    assert t_kill <= watch.lost_at <= watch.socket_closed_at


def test_every_client_learns_of_the_death():
    domain = _domain()
    proc = _server(domain, mb=300)      # its socket closes ~24 ms after the kill: the
    watches = [_watch(domain) for _ in range(3)]    # mutex's chain of waiters is first
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _until(lambda: all(w.lost for w in watches))
    # the first waiter gets EOWNERDEAD, the others ENOTRECOVERABLE: all by the mutex
    assert {w.lost_by for w in watches} == {'owner died'}


def test_check_asks_the_death_mutex_without_waiting():
    # BondWatch.check (a realtime loop's question each pass) answers from a trylock; on a
    # slot no thread waits on it alone can see the death (EBUSY while the server lives)
    domain = _domain()
    proc = _server(domain, mb=300)      # its socket closes ~24 ms after the kill: the
    watch = _watch(domain)              # mutex is first (1 MB: the socket won once in CI)
    mutex, slot = watch._death
    spare = (slot + 1) % mutex.SLOTS            # no client of this test holds it
    assert not any(watch.check() or mutex.owner_dead_now(spare) for _ in range(200))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _until(lambda: mutex.owner_dead_now(spare), timeout=2.0)
    assert _until(watch.check, timeout=2.0)
    assert watch.lost_by == 'owner died'


def test_the_holder_thread_can_be_put_on_sched_fifo():
    # a realtime orchestrator puts its holder thread on SCHED_FIFO (app/orchestration.py),
    # so a kill releases the mutex without waiting for a CPU
    from coil_deploy.ros.bond import BondServer
    policy = os.sched_getscheduler(0)       # (a test lane may run at SCHED_IDLE)
    server = BondServer('node', domain=_domain())
    try:
        tid = server.death._holder.native_id
        assert os.sched_getscheduler(tid) == policy             # inherited, until asked
        refused = server.prioritise(1)
        if refused is None:
            assert os.sched_getscheduler(tid) == os.SCHED_FIFO
            assert os.sched_getparam(tid).sched_priority == 1
        else:                               # a machine that forbids it: said, by name
            assert 'SCHED_FIFO 1 refused' in refused
            assert os.sched_getscheduler(tid) == policy
        assert os.sched_getscheduler(0) == policy     # this thread: untouched
    finally:
        server.close()


@pytest.mark.parametrize('then', ['kill', 'exit'])
def test_an_orderly_end_is_not_a_loss(then):
    domain = _domain()
    proc = _server(domain)
    watch = _watch(domain)
    proc.stdin.write('close\n')
    proc.stdin.flush()
    assert proc.stdout.readline().strip() == 'closed'
    assert _until(lambda: watch.ended)
    if then == 'kill':
        os.kill(proc.pid, signal.SIGKILL)
    else:
        proc.stdin.write('exit\n')
        proc.stdin.flush()
    proc.wait()
    time.sleep(0.2)
    assert not watch.check()            # the holder unlocked: the trylock takes it, no loss
    assert watch.ended and not watch.lost, (watch.lost_by, watch.lost_at)


def test_a_server_without_the_death_mutex_is_still_watched_by_its_socket():
    # a plain socket server (no HELLO, no mutex: what the bond falls back to without glibc)
    domain = _domain()
    code = ('import socket, time; s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM); '
            f's.bind({address("node", domain)!r}); s.listen(4); print("ready", flush=True); '
            'c, _ = s.accept(); time.sleep(60)')
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ready'
    watch = BondWatch('node', domain=domain)
    assert _until(watch.poll)
    time.sleep(0.2)
    assert not watch.armed
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _until(lambda: watch.lost)
    assert watch.lost_by == 'socket closed'


def test_the_death_mutex_fd_is_not_inherited_by_children():
    domain = _domain()
    proc = _server(domain)
    try:
        _watch(domain)
        mine = {os.readlink(f'/proc/self/fd/{fd}') for fd in os.listdir('/proc/self/fd')
                if os.path.exists(f'/proc/self/fd/{fd}')}
        assert any('memfd:coil_deploy.bond' in m for m in mine), mine
        child = subprocess.run(['ls', '-l', '/proc/self/fd/'], capture_output=True, text=True,
                               close_fds=False)
        assert 'memfd:coil_deploy.bond' not in child.stdout, child.stdout
    finally:
        proc.kill()
        proc.wait()


def test_a_killed_process_counts_as_exiting_until_it_is_reaped():
    # app/orchestration.py waits for such processes before it counts the lost nodes: the
    # death mutex lets a run end before the dead process can be reaped
    from coil_deploy.app.orchestration import _exiting
    proc = subprocess.Popen([sys.executable, '-c', 'import time; big = bytearray(200 << 20); '
                             'big[::4096] = b"\\1" * len(big[::4096]); print(1, flush=True); '
                             'time.sleep(60)'], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == '1'
    assert not _exiting(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    assert _until(lambda: _exiting(proc.pid), 5.0)      # exiting, then a zombie: both count
    proc.wait()
    assert not _exiting(proc.pid)                       # reaped: gone
