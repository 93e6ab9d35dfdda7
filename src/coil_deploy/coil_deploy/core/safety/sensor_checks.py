"""Plausibility of a sensor stream, sample by sample: the supervisor's input guard.

Every sample of /fbg/joint_states and /fluoro/base_displacement is checked on arrival,
whoever published it, before any control law uses it: finite values, values inside
physics, no jump larger than a limit between consecutive samples, stamps that move
forward (a stale or repeated stamp means an old or duplicated measurement), no more
samples than the sensor's rate allows (a burst), and no gap longer than a timeout (a
stale stream). Each failure is a reason with a stable code word, as in core.supervisor.
ROS-free: times are plain seconds, values plain floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from coil_deploy.core.params.views import params

# A re-sent sample (same stamp, same values as one of the last RECENT samples: the plant
# repeats a tick's samples when the lockstep stalls) is harmless; more copies of one sample
# than the plant may re-send (resends_allowed, plus one for a duplicate on the way) are a
# burst. MAX_REPEATS: the limit where no parameters say otherwise.
MAX_REPEATS = 3
RECENT = 8

isfinite = math.isfinite


@dataclass(frozen=True)
class StreamLimits:
    """What a plausible stream looks like (thresholds are validated parameters)."""

    topic: str
    names: tuple[str, ...]          # value names, for the reason text
    bound: float                    # |value| <= bound (physics)
    max_jump: float                 # |value - previous| <= max_jump per sample
    min_interval: float             # s: consecutive stamps at least this far apart
    timeout: float                  # s: longest gap between samples
    max_copies: int = MAX_REPEATS   # copies of one sample beyond the first that are re-sends


class SensorStream:
    """The history one stream's checks need: the previous sample and its arrival."""

    def __init__(self, limits: StreamLimits) -> None:
        self.limits = limits
        self.stamp: float | None = None
        self.values: tuple[float, ...] | None = None
        self.arrival: float | None = None
        self.recent: dict[tuple, int] = {}     # (stamp, values) of recent samples: copies

    def sample(self, stamp: float, values: Sequence[float],
               arrival: float | None = None) -> str | None:
        """Check one sample (stamp in s, values) and keep it; the reason it is implausible,
        or None. ``arrival``: receive time on the clock used by ``stale`` (wall time in
        realtime), recorded for the staleness check."""
        lim, values = self.limits, tuple(values)
        key = (stamp, values)
        if key in self.recent:                 # a copy of a recent sample, even if newer
            self.recent[key] += 1              # ones arrived meanwhile: not stale, a re-send
            if self.recent[key] > lim.max_copies:
                return (f'sensor_burst: {lim.topic} repeated the sample stamped '
                        f'{stamp:.4f} s {self.recent[key]} times (more than '
                        f'{lim.max_copies})')
            return None
        reason = None if self._plausible(stamp, values) else self._reason(stamp, values)
        self.stamp, self.values = stamp, values
        self.recent[key] = 0
        while len(self.recent) > RECENT:
            del self.recent[next(iter(self.recent))]
        self.arrival = arrival if arrival is not None else stamp
        return reason

    def _check(self, stamp: float, values: tuple[float, ...]) -> str | None:
        """The reason of one sample, without keeping it (``sample`` does the same inline)."""
        if self._plausible(stamp, values):
            return None
        return self._reason(stamp, values)

    def _plausible(self, stamp: float, values: tuple[float, ...]) -> bool:
        """True where _reason certainly finds nothing: each of its tests passes (the
        common case, checked in one pass); False: ask _reason."""
        lim = self.limits
        n = len(lim.names)
        if len(values) < n or not (isfinite(stamp) and stamp >= 0.0):
            return False
        if len(values) > n:
            values = values[:n]             # (the names' values only, as _reason)
        bound = lim.bound
        for v in values:
            if not (isfinite(v) and abs(v) <= bound):
                return False
        previous = self.stamp
        if previous is None:
            return True
        if not stamp > previous or stamp - previous < lim.min_interval:
            return False
        jump = lim.max_jump
        for v, p in zip(values, self.values):
            if abs(v - p) > jump:
                return False
        return True

    def _reason(self, stamp: float, values: tuple[float, ...]) -> str | None:
        lim = self.limits
        for name, v in zip(lim.names, values):
            if not math.isfinite(v):
                return f'non_finite_input: {lim.topic} {name} = {v}'
        if len(values) < len(lim.names):
            return (f'non_finite_input: {lim.topic} carries {len(values)} values, '
                    f'{len(lim.names)} expected ({", ".join(lim.names)})')
        if not math.isfinite(stamp) or stamp < 0.0:
            return f'stale_stamp: {lim.topic} sample has an invalid stamp {stamp}'
        for name, v in zip(lim.names, values):
            if abs(v) > lim.bound:
                return (f'sensor_out_of_range: {lim.topic} {name} = {v:.5g} outside '
                        f'[-{lim.bound:.5g}, {lim.bound:.5g}]')
        if self.stamp is None:
            return None
        if stamp <= self.stamp:
            return (f'stale_stamp: {lim.topic} sample stamped {stamp:.4f} s is not newer '
                    f'than the previous one ({self.stamp:.4f} s)')
        if stamp - self.stamp < lim.min_interval:
            return (f'sensor_burst: {lim.topic} samples {1e3 * (stamp - self.stamp):.3f} ms '
                    f'apart, faster than the sensor rate allows (>= '
                    f'{1e3 * lim.min_interval:.3f} ms)')
        for name, v, p in zip(lim.names, values, self.values):
            if abs(v - p) > lim.max_jump:
                return (f'sensor_jump: {lim.topic} {name} jumped by {abs(v - p):.5g} '
                        f'between samples (limit {lim.max_jump:.5g})')
        return None

    def stale(self, now: float, clock: str = 'sim time') -> str | None:
        """No sample for longer than the timeout at ``now`` (same clock as the arrivals);
        a stream that never delivered is not stale yet (start-up)."""
        if self.arrival is None:
            return None
        gap = now - self.arrival
        if gap > self.limits.timeout + 1e-9:        # (1e-9: times are sums of steps)
            return (f'sensor_stale: no {self.limits.topic} sample for {gap:.3f} s '
                    f'({clock}; limit {self.limits.timeout:.3f} s)')
        return None


def resends_allowed(values) -> int:
    """How often the lockstep plant may re-send one stalled tick's samples: as often as
    lockstep.stall_recovery fits into supervisor.heartbeat_timeout (a stall longer than
    that is the watchdog's), at least 2 (2 x stall_recovery <= heartbeat_timeout is checked
    at load). Copies are counted, not timed: a delivery stall hands the supervisor several
    re-sends at once (seen in a soak: 4 copies within 100 ms of each other)."""
    p = params(values)
    return max(2, int(p.supervisor.heartbeat_timeout / p.lockstep.stall_recovery + 1e-9))


def limits_from_values(values, topic: str) -> StreamLimits:
    """The limits of /fbg/joint_states or /fluoro/base_displacement from the parameters."""
    v = params(values)                    # typed (core/params/views.py)
    copies = resends_allowed(v) + 1        # (+1: a duplicate on the way is no burst)
    if topic == '/fbg/joint_states':
        return StreamLimits(topic, ('dq1', 'dq2'), math.pi, v.supervisor.max_bend_jump,
                            0.5 / v.sensors.fbg_rate, v.supervisor.sensor_timeout,
                            copies)
    if topic == '/fluoro/base_displacement':
        return StreamLimits(topic, ('w',), v.supervisor.max_base_displacement,
                            v.supervisor.max_base_jump, 0.5 / v.sensors.fluoro_rate,
                            v.supervisor.sensor_timeout, copies)
    raise ValueError(f'no sensor limits for {topic}')


class WatchStall:
    """Whether a periodic staleness watch may judge now (realtime supervisor).

    A watch pass that comes more than ``max_gap`` after the previous one means the
    watching process itself did not run meanwhile (starved or busy in another callback):
    the samples that arrived in that time are still queued, so the silence it would
    measure is its own. That verdict is put off once; the next pass, after the queued
    samples were taken, judges whatever it finds, so a real dropout is still caught one
    pass later and a process that stalls every pass cannot put it off for good."""

    def __init__(self, max_gap: float) -> None:
        self.max_gap = max_gap
        self.last: float | None = None
        self.deferred = 0                   # verdicts put off (counted for the log)
        self.late_by = 0.0                  # s since the previous pass, at the last one
        self._just_deferred = False

    def may_judge(self, now: float) -> bool:
        self.late_by = 0.0 if self.last is None else now - self.last
        late = self.late_by > self.max_gap
        self.last = now
        if late and not self._just_deferred:
            self._just_deferred = True
            self.deferred += 1
            return False
        self._just_deferred = False
        return True

