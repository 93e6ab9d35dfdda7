"""Progress on a terminal: the one-line bar of simulate and bringup (Progress) and the
sample counts of a study (SampleProgress)."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

WIDTH = 30


class Progress:
    """A one-line progress bar on a terminal; silent otherwise (logs, pipes, tests).

    Parameters
    ----------
    label : str
        Shown before the bar (the scenario name).
    total : float
        The value that fills the bar: 1.0 for a fraction, the scenario duration for a
        sim time in s.
    unit : str
        '' shows the percentage; 's' shows the value as a sim time, ``t = 1.23 s``.
    stream : TextIO or None
        Where to draw (default sys.stderr).
    """

    def __init__(self, label: str, total: float = 1.0, unit: str = '',
                 stream: TextIO | None = None) -> None:
        self.label, self.total, self.unit = label, total, unit
        self.stream = sys.stderr if stream is None else stream
        self.enabled = self.stream.isatty() and total > 0

    def __call__(self, value: float) -> None:
        """Draw the bar at `value` (of `total`)."""
        if not self.enabled:
            return
        fraction = min(1.0, value / self.total)
        n = int(WIDTH * fraction)
        tail = f't = {value:6.2f} s' if self.unit == 's' else f'{100 * fraction:5.1f}%'
        self.stream.write(f'\r{self.label} [{"#" * n}{"." * (WIDTH - n)}] {tail}')
        self.stream.flush()

    def done(self) -> None:
        """End the bar's line."""
        if self.enabled:
            self.stream.write('\n')


class SampleProgress:
    """done / failed / remaining, rate and time left: one rewritten line on a terminal,
    a plain line every ``every`` seconds (and at the end) otherwise."""

    def __init__(self, total: int, stream=sys.stderr, every: float = 5.0) -> None:
        self.total, self.stream, self.every = total, stream, every
        self.tty = hasattr(stream, 'isatty') and stream.isatty()
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self.last = -math.inf

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += failed
        now = time.monotonic()
        if self.tty or now - self.last >= self.every or self.done == self.total:
            self.last = now
            self.show(now)

    def show(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = f'{left / rate:.0f} s' if rate > 0 else '?'
        line = (f'samples: {self.done - self.failed} done, {self.failed} failed, {left} '
                f'remaining | {rate:.2f}/s | ETA {eta}')
        if self.tty:
            self.stream.write('\r' + line.ljust(78))
            if left == 0:
                self.stream.write('\n')
        else:
            self.stream.write(line + '\n')
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.total - self.done:
            self.stream.write('\n')
            self.stream.flush()
