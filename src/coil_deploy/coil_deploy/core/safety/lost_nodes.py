"""Which watched node is lost (dead, not hung), as the supervisor judges it: a pure function
of what it observed and when (times: seconds on one monotonic clock, passed in).

Three lines, in the order they are checked (the hung node, alive but silent, is the
lockstep watchdog's: core/safety/liveness.py LockstepWatchdog):

1. its process bond (ros/bond.py) closed without a goodbye: gone, at once;
2. realtime (no leases: they cost latency here): nothing from it for longer than
   ``heartbeat_timeout`` (a live node stalls ~100 ms here);
3. lockstep, only for a node whose bond never connected (one on another host): its lease
   is lost by the lost-node policy (LivenessPolicy) and its output is due and missing,
   or the loss has lasted beyond supervisor.node_silence; armed once the run is under
   way (``arm_tick``: the first ticks are slow). A lease lost while the bond holds is a
   stall, not a death.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from coil_deploy.core.safety.liveness import LivenessPolicy, heartbeat_lost

BOND_CLOSED = 'its process is gone (bond closed)'


@dataclass(frozen=True)
class NodeLoss:
    """What was found: ``outputs``, lockstep: the missing outputs as 'name@tick'; realtime:
    the silent outputs' names. ``since``: s since the last message of the longest silent.
    ``how``: the bond line's wording, None for the lease line (lockstep) or the silence
    line (realtime, ``silence`` True)."""

    outputs: tuple[str, ...]
    since: float
    how: str | None = None
    silence: bool = False


@dataclass
class LostNodeJudge:
    policy: LivenessPolicy                  # the lease grace, supervisor.node_silence
    watched: Mapping[str, tuple[str, ...]]  # topic -> the output names it carries
    heartbeat_timeout: float                # supervisor.heartbeat_timeout
    arm_tick: int                           # the lease line is armed from this tick on
    period: int                             # control period, ticks
    realtime: bool

    def liveliness(self, topic: str, alive: bool, now: float) -> bool:
        """A liveliness event of a watched writer; True on its first lease regained after
        a loss (a lease missed under load: worth one warning)."""
        return self.policy.first_flap(topic, alive, now)

    def judge(self, now: float, k: int, end_tick: int, *, bonds_lost: set[str],
              bonds_connected: set[str], silent: set[str],
              last_arrival: Mapping[str, float],
              due: Callable[[], Sequence[str]]) -> NodeLoss | None:
        """``k``: the next control tick (lockstep); ``bonds_lost`` / ``bonds_connected``:
        the watched topics whose node's bond closed / holds; ``silent``: output names
        already declared lost; ``last_arrival``: topic -> when its last message came;
        ``due()``: the outputs tick k lacks ('name@tick') from streams that have delivered
        (asked only when a lease line candidate exists)."""
        first = {t: names[0] for t, names in self.watched.items()}
        dead = [t for t in self.watched if t in bonds_lost and first[t] not in silent]
        if dead and not k > end_tick:
            since = max(now - last_arrival.get(t, now) for t in dead)
            if self.realtime:
                return NodeLoss(tuple(first[t] for t in dead), since, BOND_CLOSED)
            if k > 0:
                return NodeLoss(tuple(f'{first[t]}@{k - self.period}' for t in dead), since,
                                BOND_CLOSED)
            return None
        if self.realtime:
            overdue = [t for t in self.watched
                       if heartbeat_lost(last_arrival.get(t), now, self.heartbeat_timeout)]
            if not overdue:
                return None
            return NodeLoss(tuple(first[t] for t in overdue),
                            max(now - last_arrival[t] for t in overdue), silence=True)
        if k < self.arm_tick:
            return None
        for topic in self.watched:
            if topic in last_arrival:
                self.policy.arrived(topic, last_arrival[topic])
        lost = [t for t in self.policy.candidates(now)
                if t in self.watched and t not in bonds_connected]
        if not lost or k > end_tick or k == 0:
            return None
        gone = self.policy.gone(now)
        names = {name: t for t in lost for name in self.watched[t]}
        found = [m for m in due() if m.split('@')[0] in names]
        found += [f'{first[t]}@{k - self.period}' for t in gone if t in lost
                  and not any(m.split('@')[0] in self.watched[t] for m in found)]
        if not found:
            return None
        since = max(self.policy.silent_for(names[m.split('@')[0]], now) for m in found)
        return NodeLoss(tuple(found), since)


def lost_text(names: Sequence[str], t: float | None = None, waited: float | None = None,
              since: float | None = None, how: str | None = None, lease: float = 0.0
              ) -> str:
    """The break reason for lost outputs ``names``: of the tick at ``t`` s (lockstep),
    found by the watchdog after ``waited`` s, by the bond (``how``) or by the lease
    (neither); ``since``: s since the last message."""
    when = '' if t is None else f' for t = {t:.3f} s'
    how = how or (f'its writer lost liveliness (lease {lease * 1e3:.0f} ms)'
                  if waited is None else f'within {waited * 1e3:.0f} ms')
    if since is not None:
        how += f', {since * 1e3:.0f} ms after its last message'
    return f'heartbeat_lost: no {", ".join(names)}{when}: {how} (a node stopped publishing)'
