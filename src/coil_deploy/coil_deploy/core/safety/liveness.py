"""When is a watched node lost? The policy, as a pure function of events and times.

The supervisor watches one output of every node (and the plant watches the
supervisor's verdicts: the dead-man switch). DDS tells when a writer's liveliness lease
is lost or regained; the carrier records when a message last arrived. On a loaded
2-core machine DDS misses a lease now and then while the writer is alive (measured:
lost and regained within about 1 ms at start-up, stalls of 50-150 ms mid-run), so a
lease lost alone is no proof. A writer counts as lost when all of these hold:

* its lease has been lost for at least ``grace`` (a starved reader's false loss is
  regained within ~1 ms);
* nothing has arrived from it for longer than ``silence`` (supervisor.node_silence);
* its output is due and missing (the lockstep tick waits for it), or the loss has
  lasted longer than ``silence`` anyway.

Without leases (realtime) a writer is lost once nothing has arrived from it for longer
than ``heartbeat_timeout``. Times are seconds on one monotonic clock, passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class WriterWatch:
    """The liveliness history of one watched writer."""

    seen_alive: bool = False              # its lease was asserted at least once
    lost_since: float | None = None       # lease lost at (None: alive or never seen)
    last_arrival: float | None = None     # last message at
    flaps: int = 0                        # leases lost and regained (not a loss)


@dataclass
class LivenessPolicy:
    grace: float                          # LIVELINESS_GRACE_S
    silence: float                        # supervisor.node_silence
    watches: dict[str, WriterWatch] = field(default_factory=dict)

    def watch(self, name: str) -> WriterWatch:
        return self.watches.setdefault(name, WriterWatch())

    def alive_changed(self, name: str, alive: bool, now: float) -> bool:
        """A liveliness event; returns True when a lost lease was regained (a flap)."""
        w = self.watch(name)
        if alive:
            flap = w.lost_since is not None
            w.flaps += flap
            w.seen_alive, w.lost_since = True, None
            return flap
        if w.seen_alive and w.lost_since is None:
            w.lost_since = now
        return False

    def first_flap(self, name: str, alive: bool, now: float) -> bool:
        """A liveliness event; True on the first lease regained after a loss (a lease
        missed under load: worth one warning, later ones are only counted)."""
        return self.alive_changed(name, alive, now) and self.watch(name).flaps == 1

    def arrived(self, name: str, now: float) -> None:
        self.watch(name).last_arrival = now

    def silent_for(self, name: str, now: float) -> float:
        w = self.watch(name)
        return 0.0 if w.last_arrival is None else now - w.last_arrival

    def lost(self, name: str, now: float, due: bool) -> bool:
        """Whether ``name`` is lost now; ``due``: its output is awaited and missing."""
        w = self.watches.get(name)
        if w is None or w.lost_since is None:
            return False
        lasted = now - w.lost_since
        if lasted < self.grace or self.silent_for(name, now) <= self.silence:
            return False
        return due or lasted > self.silence

    def candidates(self, now: float) -> list[str]:
        """Writers whose lease is lost beyond the grace and that are silent (they are
        lost once their output is due, see ``lost``)."""
        return [n for n, w in self.watches.items() if w.lost_since is not None
                and now - w.lost_since >= self.grace and self.silent_for(n, now) > self.silence]

    def gone(self, now: float) -> list[str]:
        """Candidates whose loss has lasted beyond ``silence``: lost whether due or not."""
        return [n for n in self.candidates(now) if now - self.watches[n].lost_since > self.silence]


def heartbeat_lost(last_arrival: float | None, now: float, timeout: float) -> bool:
    """Without leases: a writer that has delivered and then been silent beyond ``timeout``."""
    return last_arrival is not None and now - last_arrival > timeout


def output_overdue(delivered_before: bool, waited: float, heartbeat_timeout: float,
                   first_output_timeout: float) -> bool:
    """Lockstep: an output awaited for ``waited`` s is overdue (its node hung) after
    ``heartbeat_timeout`` if its stream has delivered before, after the longer
    ``first_output_timeout`` if not (a first message is slow at start-up; a graph that
    never gets going breaks with a reason instead of waiting for good)."""
    return waited > (heartbeat_timeout if delivered_before else first_output_timeout)


@dataclass
class LockstepWatchdog:
    """Lockstep: which outputs the next control tick k still waits for are overdue (their
    node hung, not dead: a dead one is found by its bond or lease first).

    The wait is measured on the wall clock from the arrival of tick k's sensors; while
    the plant is stuck on the tick before (its sensors of k do not come because a command
    of that tick never came), from the verdict of that tick, and then only node outputs
    can be the missing ones. Each output is overdue after ``output_overdue``'s timeout."""

    heartbeat_timeout: float              # supervisor.heartbeat_timeout
    first_output_timeout: float           # supervisor.first_output_timeout
    sensors: tuple[str, ...] = ('fbg', 'fluoro')     # the plant's streams, by label
    _tick: int = -1                       # the tick whose sensors arrived at _since
    _since: float | None = None

    def check(self, k: int, sensors_in: bool, missing: list[tuple[str, bool]], now: float,
              verdict_at: float) -> tuple[list[str], float] | None:
        """``missing``: (label 'name@tick', its stream has delivered before) of the inputs
        tick k lacks; ``verdict_at``: when the last verdict went out. Returns the overdue
        labels and how long they were waited for, or None."""
        if not sensors_in:
            self._since = None
            waited = now - verdict_at
            missing = [(m, d) for m, d in missing if m.split('@')[0] not in self.sensors]
        elif self._since is None or self._tick != k:
            self._tick, self._since = k, now          # tick k's sensors are in: from now
            return None
        else:
            waited = now - self._since
        overdue = [m for m, delivered in missing if output_overdue(
            delivered, waited, self.heartbeat_timeout, self.first_output_timeout)]
        return (overdue, waited) if overdue else None
