"""Process bonds: knowing at once, and for certain, that another process of the graph is gone.

Liveliness leases tell a dead writer from a live one only statistically: on this loaded
machine a live process misses a 30 ms lease now and then (ros/nodes/safety_supervisor.py),
and a plant that does not advance in lockstep looks the same as a dead one from its
samples. A socket does not guess: a process that serves an abstract Unix socket (Linux;
no file, the name is freed with the process) and the processes connected to it share a
connection the kernel closes when the server dies, kill -9 included; the client's
blocking read then returns EOF within microseconds. A server that stops in order says
so first (one byte, BYE), so its clients can tell an orderly end from a loss.

    server = BondServer(BOND_PLANT)          # in the plant
    watch = BondWatch(BOND_PLANT)            # in every node that needs the plant
    watch.poll()                             # from a timer: connects once it can
    watch.lost_at                            # time.monotonic() of the EOF, or None

Names are per ROS_DOMAIN_ID (bringup.py claims a free one per run), so concurrent graphs
on one machine never share a bond. Used by ros/control_node.py, ros/nodes/*.py and
app/orchestration.py (the orchestrator serves BOND_ORCHESTRATOR; it holds the recorder).
"""

from __future__ import annotations

import os
import socket
import threading
import time

BYE = b'B'


def address(role: str, domain: str | None = None) -> str:
    """The abstract socket name of ``role`` in this process's ROS domain."""
    if not role or '/' in role:
        raise ValueError(f'bond role must be a plain name, not {role!r}')
    domain = os.environ.get('ROS_DOMAIN_ID', '0') if domain is None else domain
    return f'\0coil_deploy.bond.{domain}.{role}'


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
                self.clients.append(conn)

    def close(self) -> None:
        """An orderly end: every client is told (BYE) before the connection closes."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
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
    waits for EOF. ``lost_at``: monotonic time of a loss (EOF without BYE), else None;
    ``ended``: the server said BYE."""

    def __init__(self, role: str, domain: str | None = None) -> None:
        self.role, self.domain = role, domain
        self.connected = False
        self.connected_at: float | None = None
        self.lost_at: float | None = None
        self.lost_wall: float | None = None     # the same, time.time() (for reports)
        self.ended = False
        self.sock: socket.socket | None = None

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
            data = self.sock.recv(1)
        except OSError:
            data = b''
        if data == BYE:
            self.ended = True
        else:
            self.lost_at, self.lost_wall = time.monotonic(), time.time()

    @property
    def lost(self) -> bool:
        return self.lost_at is not None
