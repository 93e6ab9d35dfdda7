"""COIL_DEPLOY_PROFILE=1: where a node's time goes, per stage of a control tick (how long
after the tick's samples went out each command arrived, how long each publish took),
printed at the end of the run as 'profile <stage>: median .., p90 .., max .. ms' (the
max: one blocked publish is a stall of the whole loop). Off, every call
is one attribute test. (How the README's timing tables were found.)"""

from __future__ import annotations

import os
import time


def enabled() -> bool:
    return bool(os.environ.get('COIL_DEPLOY_PROFILE'))


class TickProfile:
    def __init__(self) -> None:
        self.on = enabled()
        self.samples: dict[str, list[float]] = {}
        self._t_tick = time.perf_counter()

    def add(self, stage: str, seconds: float) -> None:
        if self.on:
            self.samples.setdefault(stage, []).append(seconds)

    def since_tick(self, stage: str) -> None:
        """``stage`` happened now: its time since the tick's samples went out."""
        if self.on:
            self.add(stage, time.perf_counter() - self._t_tick)

    def new_tick(self) -> None:
        """A new control tick's samples go out (the time since the last one: 'publish')."""
        if self.on:
            self.since_tick('publish')
            self._t_tick = time.perf_counter()

    def timed(self, pub, name: str):
        """``pub`` with each publish timed as stage 'pub <name>'."""
        if not self.on:
            return pub
        publish = pub.publish

        def timed_publish(data):
            t0 = time.perf_counter()
            publish(data)
            self.add('pub ' + name, time.perf_counter() - t0)
        pub.publish = timed_publish
        return pub

    def report(self) -> list[str]:
        import numpy as np
        lines = []
        for stage, xs in self.samples.items():
            a = 1e3 * np.asarray(xs)
            lines.append(f'profile {stage}: median {np.median(a):.3f} ms, p90 '
                         f'{np.percentile(a, 90):.3f} ms, max {a.max():.3f} ms (n {a.size})')
        return lines


def realtime_report(lateness_ms, latencies_ms) -> list[str]:
    """The realtime loop's ten worst wake-ups and the first command latencies."""
    import numpy as np
    lag = np.asarray(lateness_ms)
    worst = np.argsort(lag)[-10:]
    return ['profile worst loop passes (pass, lateness ms): ' + ', '.join(
                f'{i}: {lag[i]:.1f}' for i in sorted(worst)),
            'profile first latencies (ms): ' + ', '.join(f'{x:.1f}' for x in latencies_ms[:40])]
