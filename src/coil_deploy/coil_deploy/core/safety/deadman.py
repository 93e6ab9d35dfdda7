"""The plant's dead-man switch: when is the supervisor gone, so that the plant must stop
injection and base motion on its own? The rules, as pure functions of what the plant
observed and when (times: seconds on one monotonic clock, passed in).

Three lines, in the order they are checked:

1. the supervisor's process bond (ros/bond.py) closed without a goodbye: its process is
   gone, at once;
2. no bond ever connected (a supervisor of another make) and its verdicts' writer lost
   liveliness: gone by the lost-node policy (core/safety/liveness.py), armed once the run
   is under way (``arm_tick``); in realtime, once no verdict has come for
   ``heartbeat_timeout``. A lease lost while the bond holds is a stall, not a death;
3. alive but silent (hung): the verdict awaited for longer than ``silent_factor`` x
   ``heartbeat_timeout`` (lockstep: 2 x, so that the supervisor's own watchdog, one
   timeout, names a lost node first; README timeout table row 6), or, in realtime, no
   verdict for one ``heartbeat_timeout``. Armed once the supervisor has spoken.
"""

from __future__ import annotations

from dataclasses import dataclass

from coil_deploy.core.safety.liveness import LivenessPolicy, heartbeat_lost

SUPERVISOR = '/safety/status'


@dataclass
class DeadmanSwitch:
    policy: LivenessPolicy                # supervisor.node_silence, the lease grace
    heartbeat_timeout: float              # supervisor.heartbeat_timeout
    arm_tick: int                         # the liveliness line's arming tick
    lease: float                          # the verdicts' liveliness lease (for the reason)
    realtime: bool

    def liveliness(self, alive: bool, now: float) -> bool:
        """A liveliness event of the verdicts' writer; True on the first lease regained
        after a loss (a lease missed under load: worth one warning)."""
        return self.policy.first_flap(SUPERVISOR, alive, now)

    def gone(self, now: float, *, bond_lost: bool, bond_connected: bool,
             last_verdict: float | None, latest_verdict_tick: int | None,
             verdict_missing: bool) -> str | None:
        """Lines 1 and 2: why the supervisor's process is gone, or None.
        ``last_verdict``: when its last verdict arrived; ``latest_verdict_tick``: the
        newest tick it gave a verdict for; ``verdict_missing``: the plant waits for the
        verdict of its control tick (lockstep)."""
        if bond_lost:
            since = 0.0 if last_verdict is None else now - last_verdict
            return (f'its process is gone (bond closed), {since * 1e3:.0f} ms after its '
                    'last message')
        if bond_connected:
            return None
        watch = self.policy.watch(SUPERVISOR)
        if watch.lost_since is None or (latest_verdict_tick or 0) < self.arm_tick:
            return None
        if last_verdict is not None:
            self.policy.arrived(SUPERVISOR, last_verdict)
        since = self.policy.silent_for(SUPERVISOR, now)
        if self.realtime:       # a live supervisor can stall ~100 ms here: no lease verdict
            lost = heartbeat_lost(last_verdict, now, self.heartbeat_timeout)
        else:
            lost = self.policy.lost(SUPERVISOR, now, verdict_missing)
        if not lost:
            return None
        return (f'its writer lost liveliness (lease {self.lease * 1e3:.0f} ms), '
                f'{since * 1e3:.0f} ms after its last message')

    def silent(self, now: float, *, waiting_since: float | None, spoken: bool) -> str | None:
        """Line 3: why a supervisor that has spoken (``spoken``) is taken as hung, or None.
        ``waiting_since``: lockstep, since when the verdict of the waiting tick has been
        awaited (None: it is in); realtime, when the last verdict arrived."""
        if not spoken or waiting_since is None:
            return None
        limit = self.heartbeat_timeout * (1.0 if self.realtime else 2.0)
        if now - waiting_since > limit:
            return f'none within {1e3 * limit:.0f} ms'
        return None

    def reason(self, how: str, t: float) -> str:
        """The break reason the plant reports (summary.json, /diagnostics)."""
        return (f'supervisor_lost: no /safety/status after t = {t:.3f} s: {how}: '
                'injection and base motion stopped by the plant')
