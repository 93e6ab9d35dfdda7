"""The plant: patient and robot. Integrates the dynamics, grows the coil, moves the base,
and models the sensors (FBG bends, fluoroscopic w) with their rates, latency and noise.

Time is an integer tick k (t = k h); nothing here reads a clock.
"""

from __future__ import annotations

import ctypes
import math
import random
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple
from typing import Any, Mapping

from coil_deploy.core.plant import kernel
from coil_deploy.core.model.dynamics import contact, rk4_step
from coil_deploy.core.growth.rate import CoilGrowth
from coil_deploy.core.model.catheter import Model
from coil_deploy.core.params.views import params


@dataclass(frozen=True)
class SensorSchedule:
    """A sensor sampling every ``period`` ticks, published ``latency`` ticks later."""

    period: int
    latency: int
    noise: float
    gap: tuple[int, int] = (0, 0)     # a dropout: samples of ticks in [gap) are not taken

    @classmethod
    def from_rate(cls, rate: float, latency: float, noise: float, h: float,
                  dropout: tuple[float, float] = (0.0, 0.0)) -> 'SensorSchedule':
        start = int(round(dropout[0] / h))
        return cls(period=max(1, int(round(1.0 / (rate * h)))),
                   latency=int(round(latency / h)), noise=noise,
                   gap=(start, start + int(round(dropout[1] / h))))

    def takes(self, tick: int) -> bool:
        """Whether a sample is taken at ``tick``."""
        return tick % self.period == 0 and not self.gap[0] <= tick < self.gap[1]

    def latest_published(self, tick: int) -> int | None:
        """Tick of the newest sample published at or before ``tick`` (None: none yet)."""
        s = tick - self.latency
        if s < 0:
            return None
        s -= s % self.period
        if self.gap[0] <= s < self.gap[1]:          # in a dropout: the last one before
            s = self.gap[0] - 1
            if s < 0:
                return None
            s -= s % self.period
        return s


class Sample(NamedTuple):
    """A sensor sample: the tick it describes and its values."""

    tick: int
    values: tuple[float, ...]


class Plant:
    """State x = (q1, q2, qc, q1d, q2d, qcd), base displacement w, coil growth."""

    def __init__(self, model: Model, growth: CoilGrowth, q_init: tuple[float, float],
                 w0: float, h: float, fbg: SensorSchedule, fluoro: SensorSchedule,
                 seed: int = 1) -> None:
        self.model, self.growth, self.h = model, growth, h
        t_c = growth.state.t_c
        self.x = (q_init[0], q_init[1], model.dl0 + 0.5 * t_c, 0.0, 0.0, 0.0)  # Table 3-1
        self.w = w0
        self.tick = 0
        self.fbg, self.fluoro = fbg, fluoro
        self._rng = random.Random(seed)
        self._pending: dict[str, deque] = {'fbg': deque(), 'fluoro': deque()}
        self.tau = (0.0, 0.0)
        self.wdot = 0.0
        self.injection = 0.0
        self.stopped = False    # the break: no injection, no base motion
        p = model
        self._kernel_params = (ctypes.c_double * 15)(
            p.q0, p.x0, p.y0, p.l, p.m, p.k, p.d, p.g, p.k_c, p.d_c, p.dl0, p.k_e,
            p.delta_max, p.xe, p.ye)
        self._xs = (ctypes.c_double * 6)()
        self._qs = (ctypes.c_double * 4)()
        self._io = (ctypes.c_double * 17)()      # plant_steps_io: x, w, growth, inputs
        self._sensors = (('fbg', self.fbg, self._pending['fbg']),
                         ('fluoro', self.fluoro, self._pending['fluoro']))

    # Inputs, held until the next command (zero-order hold)
    def command(self, tau: tuple[float, float] | None = None, wdot: float | None = None,
                injection: float | None = None) -> None:
        if tau is not None:
            self.tau = tau
        if wdot is not None:
            self.wdot = wdot
        if injection is not None:
            self.injection = injection

    def stop(self) -> None:
        """The break: coil injection and base motion stop at once."""
        self.stopped = True

    def sense(self) -> dict[str, Sample]:
        """Sensor samples to publish at the current tick (taken now, or earlier by latency).

        Samples are drawn when taken, so noise depends only on the seed and the tick.
        """
        k = self.tick
        out = {}
        for name, sched, q in self._sensors:
            if k % sched.period == 0 and not sched.gap[0] <= k < sched.gap[1]:  # takes(k)
                q.append(Sample(k, self._measure(name, sched.noise)))
            if q and q[0].tick + sched.latency <= k:
                out[name] = q.popleft()
        return out

    def _measure(self, name: str, noise: float) -> tuple[float, ...]:
        if name == 'fbg':
            q1, q2 = self.x[0], self.x[1]
            vals = (q1 - self.model.q0, q2 - q1)      # relative bends, as FBGs measure
        else:
            vals = (self.w,)
        if noise > 0.0:
            vals = tuple(v + self._rng.gauss(0.0, noise) for v in vals)
        return vals

    def truth(self) -> dict[str, Any]:
        """Ground truth at the current tick: contact force and tip position."""
        return contact(self.model, self.x, self.growth.state.t_c, self.w)

    def advance(self, n: int) -> None:
        """Advance n ticks with held inputs: RK4 (Eq. 2-14), then the quasi-static w
        (Eq. 4-3) and growth (Eq. 2-34). The growth rate is set once for the n ticks (a
        zero-order hold, as the estimator does); n never crosses a control tick.

        Uses the compiled kernel when available (bitwise the same numbers).
        """
        g = self.growth
        st = g.state
        inj = 0.0 if self.stopped else self.injection
        wdot = 0.0 if self.stopped else self.wdot
        g.set_rate(inj)
        h = self.h
        fn = kernel.load()
        if fn is not None:
            io = self._io                        # kept, not rebuilt every call
            io[:] = (*self.x, self.w, st.t_c, st.m_c, st.injected, h, self.tau[0],
                     self.tau[1], wdot, st.r_t, st.r_m, inj)
            fn.io(self._kernel_params, io, n)
            self.x = tuple(io[0:6])
            self.w, st.t_c, st.m_c, st.injected = io[6:10]
        else:
            m = self.model
            tau1, tau2 = self.tau
            for _ in range(n):
                self.x = rk4_step(m, self.x, h, tau1, tau2, st.t_c, st.m_c, self.w)
                self.w += wdot * h
                st.t_c += st.r_t * h
                st.m_c += st.r_m * h
                st.injected += inj * h
        self.tick += n

    def next_event(self, period: int) -> int:
        """Ticks until the next tick at which something happens (control tick or a sensor
        sample taken or published)."""
        k = self.tick
        n = period - k % period
        for name, sched in (('fbg', self.fbg), ('fluoro', self.fluoro)):
            n = min(n, sched.period - k % sched.period)
            pending = self._pending[name]
            if pending:
                due = pending[0].tick + sched.latency - k
                if due > 0:
                    n = min(n, due)
        return n

    def finite(self) -> bool:
        # a sum is NaN or inf when any term is (or when it overflows: also a failure)
        return math.isfinite(sum(self.x) + self.w)


def fbg_dropout(values: Mapping[str, Any]) -> tuple[float, float]:
    """(start, duration) of the FBG dropout fault (faults.*), (0, 0): none."""
    p = params(values)
    return p.faults.fbg_dropout_start, p.faults.fbg_dropout_duration


def plant_from_values(values: Mapping[str, Any], model: Model, growth: CoilGrowth) -> Plant:
    p = params(values)
    h = p.sim.time_step
    fbg = SensorSchedule.from_rate(p.sensors.fbg_rate, p.sensors.fbg_latency,
                                   p.sensors.fbg_noise, h, fbg_dropout(values))
    fluoro = SensorSchedule.from_rate(p.sensors.fluoro_rate,
                                      p.sensors.fluoro_latency,
                                      p.sensors.fluoro_noise, h)
    return Plant(model, growth, tuple(p.initial.joint_angles),
                 p.initial.base_displacement, h, fbg, fluoro, p.sensors.seed)
