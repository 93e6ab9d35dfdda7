"""summary.json: the outcome of a run and its figures of merit (design.md "Files").

Computed from plain arrays so that the in-process simulation (its trace) and the node
graph (its bag) are summarised by the same code.
"""

from __future__ import annotations

import json
import math
import platform
from pathlib import Path
from typing import Any, Sequence

import numpy as np


def settling_time(t: np.ndarray, y: np.ndarray, reference: float,
                  tolerance: float = 0.02) -> float | None:
    """Return the 2 % settling time: when `y` enters ``tolerance * |reference|`` for good.

    The settling time of a continuous response is the last time it leaves the band; the
    samples bracket that exit and it is interpolated linearly between them, so the value
    does not depend on the sample rate (a bag recorded at 500 Hz and the 1 kHz trace of the
    same run agree to far better than one sample period). NaN samples are skipped.

    Parameters
    ----------
    t, y : numpy.ndarray
        Times (s, increasing) and values.
    reference : float
        Reference value (non-zero), e.g. F* in N.
    tolerance : float
        Relative band half-width (0.02 for the 2 % settling time).

    Returns
    -------
    float or None
        The settling time (s); t[0] if `y` never leaves the band; None if `y` is outside
        the band at the last sample (never settles) or there are no samples.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    if t.size == 0:
        return None
    band = tolerance * abs(reference)
    error = np.abs(y - reference)
    outside = error > band
    if outside[-1]:
        return None
    if not outside.any():
        return float(t[0])
    k = int(np.flatnonzero(outside)[-1])
    e0, e1 = error[k], error[k + 1]
    fraction = (e0 - band) / (e0 - e1)          # e0 > band >= e1, so e0 > e1
    return float(t[k] + fraction * (t[k + 1] - t[k]))


def summarise(*, scenario: str, mode: str, completed: bool, break_time: float | None,
              break_reason: str, t: Sequence[float], f_e: Sequence[float],
              w: Sequence[float] = (), delta_w: Sequence[float] = (), wdot: Sequence[float] = (),
              tip: Sequence = (), target: Sequence = (), f_star: float = -0.1,
              f_max: float = -0.2, base_start: float = 5.0, wall_time: float = math.nan,
              extra: dict | None = None) -> dict[str, Any]:
    """The summary dictionary; every figure is computed from the arrays given."""
    t = np.asarray(t, dtype=float)
    f = np.asarray(f_e, dtype=float)
    out: dict[str, Any] = {'scenario': scenario, 'mode': mode,
                           'outcome': 'completed' if completed else 'break'}
    out['break'] = None if break_time is None else {'time': break_time, 'reason': break_reason}
    duration = float(t[-1]) if len(t) else 0.0
    out['simulated_time_s'] = duration
    if len(f):
        i_peak = int(np.argmin(f))
        contact = np.nonzero(f < 0.0)[0]
        out['force'] = {
            'final_N': float(f[-1]), 'peak_N': float(f[i_peak]),
            'peak_time_s': float(t[i_peak]),
            'max_abs_N': float(np.max(np.abs(f))),
            'exceeded_f_max': bool(np.any(np.abs(f) > abs(f_max))),
            'settling_time_2pct_s': settling_time(t, f, f_star),
            'first_contact_s': float(t[contact[0]]) if len(contact) else None,
            'f_star_N': f_star, 'f_max_N': f_max}
        grow = t >= base_start
        if grow.any() and duration > base_start + 1.0:
            dev = np.abs(f[grow] - f_star)
            j = int(np.argmax(dev))
            out['force']['max_deviation_after_start_pct'] = float(100 * dev[j] / abs(f_star))
            out['force']['max_deviation_time_s'] = float(t[grow][j])
    if len(tip) and len(target):
        tip_a, tg = np.asarray(tip, float), np.asarray(target, float)
        out['tip_error_final_m'] = float(np.hypot(*(tip_a[-1] - tg[-1])))
    dw = np.asarray(delta_w, dtype=float)
    if len(dw) and np.isfinite(dw).any():
        def max_abs(mask):
            sel = dw[mask & np.isfinite(dw)]
            return float(np.max(np.abs(sel))) if len(sel) else None
        out['delta_w'] = {'max_abs_after_start_m': max_abs(t >= base_start),
                          'max_abs_after_start_plus_1s_m': max_abs(t >= base_start + 1.0),
                          'final_m': float(dw[np.isfinite(dw)][-1])}
    if len(w):
        out['w_final_m'] = float(np.asarray(w, float)[-1])
    if len(wdot):
        out['wdot_max_abs_m_s'] = float(np.max(np.abs(np.asarray(wdot, float))))
    out['wall_time_s'] = wall_time
    out['real_time_factor'] = duration / wall_time if wall_time and wall_time > 0 else None
    out['machine'] = {'python': platform.python_version(), 'platform': platform.platform()}
    if extra:
        out.update(extra)
    return out


def force_error(summary: dict) -> float | None:
    """|F_e(T) - F*| / |F*| of a summary (T: the end of the procedure); None without one."""
    f = summary.get('force') or {}
    if f.get('final_N') is None or not f.get('f_star_N'):
        return None
    return abs(f['final_N'] - f['f_star_N']) / abs(f['f_star_N'])


def write_summary(summary: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(summary, indent=2, default=_jsonable) + '\n')


def _jsonable(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f'not JSON serialisable: {type(value)}')
