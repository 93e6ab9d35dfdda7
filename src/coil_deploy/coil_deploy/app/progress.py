"""The one-line progress bar of simulate and bringup."""

from __future__ import annotations

import sys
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
