"""Process bonds: knowing at once, and for certain, that another process of the graph is gone.

Liveliness leases tell a dead writer from a live one only statistically: on this loaded
machine a live process misses a 30 ms lease now and then (ros/nodes/safety_supervisor.py),
and a plant that does not advance in lockstep looks the same as a dead one from its
samples. A socket does not guess: a process that serves an abstract Unix socket (Linux;
no file, the name is freed with the process) and the processes connected to it share a
connection the kernel closes when the server dies, kill -9 included; the client's
blocking read then returns EOF. A server that stops in order says so first (one byte,
BYE), so its clients can tell an orderly end from a loss.

The socket closes late, though: the kernel closes a dying process's files only after it
has unmapped its memory (exit_mm before exit_files), 5 ms per 50 MB here, 52 ms for
400 MB and 132 ms for 1.5 GB (measured 2026-12-24, idle machine); a realtime node locks
540 MB (mlockall), and bringup.py, killed beside SCHED_FIFO nodes, closed its bond 13-114 ms
after the kill. So the bond's first line is a robust, process-shared pthread mutex in a
memory page (memfd) the server hands each client over the socket (SCM_RIGHTS): a thread of
the server holds it for the server's life, each client waits to lock it. The kernel
releases a dead thread's robust mutexes at the start of its exit, before the memory goes
(the robust futex list): the client's lock returns EOWNERDEAD 0.2 ms after kill -9
(same measurement, any size). An orderly end unlocks it (the clients' locks return 0:
not a loss), then says BYE. Without the mutex (no glibc), the socket alone does it.

    server = BondServer(BOND_PLANT)          # in the plant
    watch = BondWatch(BOND_PLANT)            # in every node that needs the plant
    watch.poll()                             # from a timer: connects once it can
    watch.check()                            # a loop thread: the mutex asked now, no wait
    watch.lost_at                            # time.monotonic() of the loss, or None
    watch.lost_by                            # 'owner died' (the mutex) or 'socket closed'

Names are per ROS_DOMAIN_ID (bringup.py claims a free one per run), so concurrent graphs
on one machine never share a bond. Used by ros/control_node.py, ros/nodes/*.py and
app/orchestration.py (the orchestrator serves BOND_ORCHESTRATOR; it holds the recorder).
"""

from __future__ import annotations

import array
import ctypes
import errno
import mmap
import os
import socket
import threading
import time

from coil_deploy.ros.realtime import configure_thread

BYE = b'B'
HELLO = b'H'            # the server's first byte; then the client's slot, the memfd attached


def address(role: str, domain: str | None = None) -> str:
    """The abstract socket name of ``role`` in this process's ROS domain."""
    if not role or '/' in role:
        raise ValueError(f'bond role must be a plain name, not {role!r}')
    domain = os.environ.get('ROS_DOMAIN_ID', '0') if domain is None else domain
    return f'\0coil_deploy.bond.{domain}.{role}'


class DeathMutex:
    """SLOTS robust, process-shared pthread mutexes in one memfd page, all held by one thread
    of the process they stand for: a waiter's lock on its slot returns EOWNERDEAD once that
    process is gone (the kernel's robust futex list, processed at the start of exit). One
    slot per client: glibc wakes only one waiter of a dead owner's mutex, and the next one
    (ENOTRECOVERABLE) did not always wake a third here (measured), so waiters never share."""

    SLOT = 64                   # >= sizeof(pthread_mutex_t): 40 on x86_64, 48 on aarch64
    SLOTS = 64                  # clients per server before slots are shared (a graph: < 12)
    _libc = None

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.map = mmap.mmap(fd, self.SLOT * self.SLOTS)
        self._view = (ctypes.c_char * (self.SLOT * self.SLOTS)).from_buffer(self.map)
        self._base = ctypes.addressof(self._view)       # (the view keeps it mapped)
        self._next = 0
        # made once: check() asks a slot every 1 ms pass of the plant's realtime loop
        self._ptrs = [ctypes.c_void_p(self._base + self.SLOT * i) for i in range(self.SLOTS)]

    def ptr(self, slot: int) -> ctypes.c_void_p:
        return self._ptrs[slot % self.SLOTS]

    @classmethod
    def libc(cls):
        """glibc's pthread functions (None where they are missing: the socket alone)."""
        if cls._libc is None:
            try:
                lib = ctypes.CDLL(None)
                for name in ('pthread_mutexattr_init', 'pthread_mutexattr_setpshared',
                             'pthread_mutexattr_setrobust', 'pthread_mutex_init',
                             'pthread_mutex_lock', 'pthread_mutex_trylock',
                             'pthread_mutex_unlock'):
                    getattr(lib, name).argtypes = [ctypes.c_void_p] + (
                        [ctypes.c_int] if name.endswith(('pshared', 'robust')) else
                        [ctypes.c_void_p] if name == 'pthread_mutex_init' else [])
                cls._libc = lib
            except (OSError, AttributeError):
                cls._libc = False
        return cls._libc or None

    @classmethod
    def create(cls) -> 'DeathMutex | None':
        """New mutexes, locked by a holder thread of this process (None: unavailable)."""
        lib = cls.libc()
        if lib is None or not hasattr(os, 'memfd_create'):
            return None
        fd = os.memfd_create('coil_deploy.bond', os.MFD_CLOEXEC)
        os.ftruncate(fd, cls.SLOT * cls.SLOTS)
        self = cls(fd)
        attr = ctypes.create_string_buffer(16)      # >= sizeof(pthread_mutexattr_t)
        if (lib.pthread_mutexattr_init(attr) or lib.pthread_mutexattr_setpshared(attr, 1)
                or lib.pthread_mutexattr_setrobust(attr, 1)
                or any(lib.pthread_mutex_init(self.ptr(i), attr) for i in range(cls.SLOTS))):
            os.close(fd)
            return None
        self._release = threading.Event()
        held = threading.Event()
        # the owner is this thread: it must live as long as the process and unlock itself
        self._holder = threading.Thread(target=self._hold, args=(held,), daemon=True,
                                        name='bond-death-mutex')
        self._holder.start()
        held.wait(5.0)
        return self if held.is_set() else None

    def _hold(self, held: threading.Event) -> None:
        lib = self.libc()
        if any(lib.pthread_mutex_lock(self.ptr(i)) for i in range(self.SLOTS)):
            return
        held.set()
        self._release.wait()
        for i in range(self.SLOTS):
            lib.pthread_mutex_unlock(self.ptr(i))

    @property
    def holder_tid(self) -> int:
        """The holder thread's id: a process killed with -9 releases the mutexes in that
        thread's own exit."""
        return self._holder.native_id

    def next_slot(self) -> int:
        """The slot for the next client (the server's accept thread only)."""
        slot, self._next = self._next, (self._next + 1) % self.SLOTS
        return slot

    def release(self) -> None:
        """An orderly end: unlocked by its holder (the waiters' locks return 0)."""
        self._release.set()
        self._holder.join(2.0)

    def wait_owner_death(self, slot: int) -> bool:
        """Block (the GIL released) until the holder unlocks ``slot`` (False) or its
        process dies (True: EOWNERDEAD)."""
        lib = self.libc()
        rc = lib.pthread_mutex_lock(self.ptr(slot))
        if rc in (0, errno.EOWNERDEAD):
            lib.pthread_mutex_unlock(self.ptr(slot))    # (its only waiter: nobody needs it)
        return rc != 0

    def owner_dead_now(self, slot: int) -> bool:
        """Without waiting: has the holder's process died? (EBUSY while it lives; a waiter
        that took the dead owner's lock first leaves it ENOTRECOVERABLE.)"""
        lib = self.libc()
        rc = lib.pthread_mutex_trylock(self.ptr(slot))
        if rc in (0, errno.EOWNERDEAD):
            lib.pthread_mutex_unlock(self.ptr(slot))    # (0: an orderly end, not a loss)
        return rc in (errno.EOWNERDEAD, errno.ENOTRECOVERABLE)


class BondServer:
    """Serve ``role``: accept every client and keep its connection open until exit."""

    def __init__(self, role: str, domain: str | None = None) -> None:
        self.role = role
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.sock.bind(address(role, domain))
        except OSError as exc:
            self.sock.close()
            raise RuntimeError(f"bond '{role}' of domain "
                               f"{domain or os.environ.get('ROS_DOMAIN_ID', '0')} is served "
                               f'by another process already ({exc}): two graphs share a '
                               'ROS_DOMAIN_ID') from None
        self.sock.listen(64)
        self.clients: list[socket.socket] = []
        self.closed = False
        self._lock = threading.Lock()
        self.death = DeathMutex.create()
        threading.Thread(target=self._accept, daemon=True, name=f'bond-{role}').start()

    def _accept(self) -> None:
        while not self.closed:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with self._lock:
                if self.closed:
                    conn.close()
                    return
                if self.death is not None:
                    try:
                        socket.send_fds(conn, [HELLO + bytes([self.death.next_slot()])],
                                        [self.death.fd])
                    except OSError:
                        pass                # the client left at once; nothing to watch
                self.clients.append(conn)

    def prioritise(self, priority: int) -> str | None:
        """Realtime graphs: the death mutex's holder thread on SCHED_FIFO ``priority``
        (ros/realtime.py configure_thread). It only sleeps; but a process killed with -9
        releases the mutexes in the holder's own exit, which at normal priority waits for
        a CPU behind every SCHED_FIFO thread of the machine. What was refused, or None."""
        if self.death is None:
            return None                 # (the socket alone: it closes when the kernel does)
        setup = configure_thread(priority, lock=False, tid=self.death.holder_tid)
        if setup.refused:
            return (f'bond holder thread: SCHED_FIFO {priority} refused '
                    f'({"; ".join(setup.refused)})')
        return None

    def close(self) -> None:
        """An orderly end: every client is told (BYE) before the connection closes."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self.death is not None:
                self.death.release()        # first: the clients' waits return 0, no loss
            for conn in self.clients:
                try:
                    conn.sendall(BYE)
                    conn.close()
                except OSError:
                    pass
        self.sock.close()


class BondWatch:
    """A client of ``role``'s bond. ``poll()`` connects when the server exists (a node
    starts before the process it watches may have bound); afterwards a reader thread
    waits for BYE or EOF and a second one on the server's death mutex. ``lost_at``:
    monotonic time of a loss (the mutex's owner died, or EOF without BYE), else None;
    ``ended``: the server said BYE."""

    def __init__(self, role: str, domain: str | None = None) -> None:
        self.role, self.domain = role, domain
        self.connected = False
        self.connected_at: float | None = None
        self.lost_at: float | None = None
        self.lost_wall: float | None = None     # the same, time.time() (for reports)
        self.lost_by = ''                       # 'owner died' (the mutex), 'socket closed'
        self.ended = False
        self.armed = False                      # the death mutex is being waited on
        self.socket_closed_at: float | None = None    # the socket's EOF (monotonic), if any
        self._loss = threading.Lock()
        self.sock: socket.socket | None = None
        self._death: tuple[DeathMutex, int] | None = None   # the mutex and slot waited on

    def poll(self) -> bool:
        """Try to connect (cheap: one syscall); True once connected."""
        if self.connected:
            return True
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.connect(address(self.role, self.domain))
        except OSError:
            sock.close()
            return False
        self.sock, self.connected, self.connected_at = sock, True, time.monotonic()
        threading.Thread(target=self._read, daemon=True, name=f'bond-watch-{self.role}').start()
        return True

    def _read(self) -> None:
        try:
            data, fds = self._receive()
            if data[:1] == HELLO:
                if fds and len(data) == 2:
                    threading.Thread(target=self._wait_death, args=(fds[0], data[1]),
                                     daemon=True, name=f'bond-death-{self.role}').start()
                data = self.sock.recv(1)
            else:
                for fd in fds:
                    os.close(fd)
        except OSError:
            data = b''
        if data == BYE:
            self.ended = True
        else:
            self.socket_closed_at = time.monotonic()
            self._lost('socket closed')

    def _receive(self) -> tuple[bytes, list[int]]:
        """The server's first message (HELLO and a slot, or BYE, or nothing) and any file
        descriptors with it, close-on-exec (socket.recv_fds of Python 3.11 drops its flags
        argument)."""
        fds = array.array('i')
        data, ancillary, _, _ = self.sock.recvmsg(2, socket.CMSG_LEN(fds.itemsize),
                                                  getattr(socket, 'MSG_CMSG_CLOEXEC', 0))
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
                fds.frombytes(payload[:len(payload) - len(payload) % fds.itemsize])
        for fd in fds:
            os.set_inheritable(fd, False)
        return data, list(fds)

    def _wait_death(self, fd: int, slot: int) -> None:
        try:
            mutex = DeathMutex(fd)          # (mmap holds its own, non-inheritable, copy)
        except (OSError, ValueError):
            return
        finally:
            os.close(fd)
        self._death = (mutex, slot)
        self.armed = True
        if mutex.wait_owner_death(slot):
            self._lost('owner died')

    def _lost(self, how: str) -> None:
        """The first line to see the loss sets it (the mutex, else the socket); after an
        orderly end (BYE) nothing is a loss."""
        with self._loss:
            if self.lost_at is None and not self.ended:
                self.lost_at, self.lost_wall, self.lost_by = time.monotonic(), time.time(), how

    @property
    def lost(self) -> bool:
        return self.lost_at is not None

    def check(self) -> bool:
        """``lost``, with the death mutex also asked now, without waiting: for a realtime
        loop thread, which runs every 1 ms at the top priority, while the waiting thread
        needs a CPU and the GIL before it can report (beside SCHED_FIFO threads)."""
        death = self._death
        if self.lost_at is None and death is not None and death[0].owner_dead_now(death[1]):
            self._lost('owner died')
        return self.lost_at is not None
