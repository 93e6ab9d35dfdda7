"""The lockstep schedule shared by the nodes (the contract of core/loop/simulation.py).

At control tick k every node uses the plant's newest sensor samples published by k and
the other nodes' outputs of tick k - P; the plant applies the outputs of tick k. This
module says, for a tick, which stamps a node must hold before it may compute.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from coil_deploy.core.plant.physics import SensorSchedule, fbg_dropout
from coil_deploy.core.params.views import params


@dataclass(frozen=True)
class Schedule:
    h: float
    period: int                 # physics ticks per control tick, P
    fbg: SensorSchedule
    fluoro: SensorSchedule

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> 'Schedule':
        p = params(v)
        h = p.sim.time_step
        return cls(h=h, period=int(round(1.0 / (p.control.rate * h))),
                   fbg=SensorSchedule.from_rate(p.sensors.fbg_rate, p.sensors.fbg_latency,
                                                0.0, h, fbg_dropout(v)),
                   fluoro=SensorSchedule.from_rate(p.sensors.fluoro_rate,
                                                   p.sensors.fluoro_latency, 0.0, h))

    @property
    def h_ns(self) -> int:
        return int(round(self.h * 1e9))

    def fbg_tick(self, k: int) -> int | None:
        """Stamp tick of the newest FBG sample published by tick k."""
        return self.fbg.latest_published(k)

    def fluoro_tick(self, k: int) -> int | None:
        return self.fluoro.latest_published(k)

    def sensors_at(self, k: int) -> bool:
        """Whether the controllers had both sensor streams at tick k (and so published)."""
        return (k >= 0 and self.fbg.latest_published(k) is not None
                and self.fluoro.latest_published(k) is not None)

    def previous(self, k: int) -> int | None:
        """The tick whose node outputs are used at tick k (None at the first tick)."""
        return k - self.period if k > 0 else None
