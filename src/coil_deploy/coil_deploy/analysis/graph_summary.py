"""summary.json of a graph run, computed from its bag (same figures as in-process)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from coil_deploy.analysis.metrics import summarise
from coil_deploy.core.params.views import params


def _at(t_ref: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x sampled at t_ref: the newest sample at or before each reference time."""
    if len(t) == 0:
        return np.full((len(t_ref),) + x.shape[1:], np.nan)
    i = np.clip(np.searchsorted(t, t_ref + 1e-12, side='right') - 1, 0, len(t) - 1)
    return x[i]


def summary_from_bag(bag: Path, values: Mapping[str, Any], mode: str, wall_time: float,
                     outcome: str, extra: dict, seen_break: dict | None = None) -> dict:
    """The summary of a recorded graph run. ``seen_break`` ({'time': s on the bag's clock,
    'reason'}): the break as the orchestrator saw it live, used when the bag lacks it (a
    realtime recorder reads best effort and can miss the verdict that carried it)."""
    from coil_deploy.bag.reader import read_bag
    p = params(values)
    run = read_bag(bag)
    cf = run.contact_force
    t = cf.stamp if cf is not None else np.zeros(0)
    t0 = t[0] if len(t) and mode == 'realtime' else 0.0
    t = t - t0

    def series(ts, field):
        if ts is None:
            return np.zeros(0)
        return _at(t, ts.stamp - t0, np.asarray(ts[field]))
    brk = None
    for rec in run.diagnostics or []:
        if rec.name == 'safety_supervisor' and rec.values.get('broken') == 'true':
            brk = (rec.stamp - t0, rec.values.get('reason', rec.message))
            break
    if brk is None:               # the plant's dead-man switch (supervisor lost)
        for rec in run.diagnostics or []:
            if rec.name == 'plant_simulator' and rec.values.get('reason'):
                brk = (rec.stamp - t0, rec.values['reason'])
    if brk is None and seen_break is not None:
        brk = (seen_break['time'] - t0, seen_break['reason'])
    completed = outcome == 'completed'
    result = summarise(
        scenario=p.scenario.name, mode=mode, completed=completed,
        break_time=brk[0] if brk else None, break_reason=brk[1] if brk else '',
        t=t, f_e=cf['F_e'] if cf is not None else [],
        w=series(run.base_displacement, 'w'),
        delta_w=series(run.centre_line_error, 'delta_w'),
        wdot=series(run.base_velocity_cmd, 'wdot'),
        tip=series(run.tip_position, 'xy'), target=series(run.tip_target, 'xy'),
        f_star=p.force.target, f_max=p.force.max,
        base_start=p.base.start_time, wall_time=wall_time,
        extra={**extra, 'messages': int(sum(run.message_counts.values())),
               'missing_topics': list(run.missing_topics)})
    if outcome not in ('completed', 'break'):      # interrupted, unknown: say so
        result['outcome'] = outcome
    return result
