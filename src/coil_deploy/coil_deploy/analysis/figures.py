"""Thesis-style figures and a summary of one run, from its bag.

``python -m coil_deploy.report BAG --out DIR`` reads BAG (see
:func:`coil_deploy.bag.reader.read_bag`), draws the figures of the thesis
that its topics allow into DIR and writes ``DIR/report_summary.json``:

==========================  ===============  ===========================================
file                        thesis           needs
==========================  ===============  ===========================================
contact_force.png           Fig. 3-5 / 4-9   /plant/contact_force or /contact/force_estimate
tip_position.png            Fig. 3-6 / 4-10  /plant/tip_position
joint_bends.png             Fig. 3-7 / 4-11  /fbg/joint_states
base_displacement.png       Fig. 4-12        /fluoro/base_displacement or
                                             /constraints/centre_line_error
base_velocity.png           Fig. 4-13        /catheter/base_velocity_cmd
deployment_snapshots.png    Fig. 4-15        /visualization/markers or /fbg/joint_states
==========================  ===============  ===========================================

A figure whose topics are missing is skipped and the summary says which
topics were missing. Where the bag has no markers, the snapshots are drawn with the run's
own geometry (core's Model and kinematics): from ``--scenario``, else from
``DIR/scenario.yaml`` beside ``DIR/bag`` (simulate and bringup write it), else from the
Table 3-1 defaults of the parameter table, with a logged note.
:func:`plot_beta_sweep` overlays Delta_w of several runs (Fig. 4-14).

Sign convention (errata 4): F_e < 0 is compression; F* = -0.1 N and
F_e,max = -0.2 N by default.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from coil_deploy.analysis.metrics import settling_time
from coil_deploy.bag.reader import (
    BagReadError,
    MarkerScene,
    RunData,
    TimeSeries,
    read_bag,
    read_marker_scenes,
)
from coil_deploy.contract.exit_codes import EXIT_COMPLETED, EXIT_FAILURE, EXIT_INVALID
from coil_deploy.core.control.constraints import wall_region
from coil_deploy.core.model.catheter import Model, model_from_values
from coil_deploy.core.model.kinematics import link_points, tip_position
from coil_deploy.core.params.resolved import FILE_NAME as SCENARIO_FILE
from coil_deploy.core.params.views import params
from coil_deploy.core.params.table import (
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_for_node,
    validate_values,
)

__all__ = [
    'ReportParameterError',
    'SceneModel',
    'break_info',
    'infer_base',
    'main',
    'peak_value',
    'deployment_snapshots',
    'find_scene_model',
    'plot_beta_sweep',
    'summarize',
    'write_report',
]

SUMMARY_NAME = 'report_summary.json'

DEFAULT_GEOMETRY = 'Table 3-1 defaults (parameter table)'

log = logging.getLogger(__name__)

# Colours: ground truth / actual in solid, references dashed, one hue per quantity.
_C_ACTUAL = '#1f4e9c'
_C_SECOND = '#c0392b'
_C_ESTIMATE = '#e08a00'
_C_REF = '#333333'
_C_LIMIT = '#b00020'
_C_EVENT = '#7f7f7f'
_C_BREAK = '#6a3d9a'


class ReportParameterError(ValueError):
    """An option of the report is out of range (the message names it)."""


@dataclass(frozen=True)
class SceneModel:
    """The run's geometry, drawn in the snapshots where the bag has no markers.

    Parameters
    ----------
    model : Model
        The plant's model (:func:`~coil_deploy.core.model.catheter.model_from_values`):
        q0, base point (x0, y0), link length l, C_wall, contact point e, delta_max, k_e.
    coil_length : float
        Coil helix length t_c(0), m, drawn when /coil/growth is missing.
    source : str
        Where the geometry comes from (a scenario file, or DEFAULT_GEOMETRY).
    infer_base : bool
        Estimate (x0, y0) from /plant/tip_position and /fbg/joint_states (see
        :func:`infer_base`); only for the defaults, a run's scenario knows its base.
    """

    model: Model
    coil_length: float
    source: str
    infer_base: bool = False

    @classmethod
    def from_scenario(cls, scenario: Scenario, source: str = 'scenario') -> SceneModel:
        """The geometry the plant of `scenario` simulates (its own section included)."""
        values = scenario_for_node(scenario, 'plant_simulator')
        return cls(model_from_values(values), params(values).growth.initial_helix_length, source)

    @classmethod
    def defaults(cls) -> SceneModel:
        """Table 3-1 (corrected): the defaults of the parameter table."""
        values = validate_values({})
        return cls(model_from_values(values), params(values).growth.initial_helix_length,
                   DEFAULT_GEOMETRY, infer_base=True)

    def overridden(self, q0: float | None = None, base: Sequence[float] | None = None,
                   link_length: float | None = None) -> SceneModel:
        """The same geometry with the options given (None: keep) replaced."""
        changes: dict[str, float] = {}
        if q0 is not None:
            changes['q0'] = float(q0)
        if base is not None:
            changes['x0'], changes['y0'] = float(base[0]), float(base[1])
        if link_length is not None:
            changes['l'] = float(link_length)
        if not changes:
            return self
        return replace(self, model=replace(self.model, **changes),
                       infer_base=self.infer_base and base is None,
                       source=f'{self.source}, with ' + ', '.join(sorted(changes)) + ' given')


def find_scene_model(bag: Path | None) -> SceneModel:
    """The geometry of the run whose bag is `bag`: DIR/scenario.yaml beside DIR/bag.

    Returns the Table 3-1 defaults (:meth:`SceneModel.defaults`) when there is none.

    Raises
    ------
    ScenarioError
        If DIR/scenario.yaml exists but cannot be used (the message names it).
    """
    if bag is not None:
        bag = Path(bag)
        folder = bag if bag.is_dir() else bag.parent
        candidate = folder.parent / SCENARIO_FILE
        if candidate.is_file():
            return SceneModel.from_scenario(load_scenario([candidate]), str(candidate))
    return SceneModel.defaults()


# ---------------------------------------------------------------------------
# Signal measures (pure functions, tested on known signals).


def _finite(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = np.isfinite(t) & np.isfinite(y)
    return t[keep], y[keep]


def peak_value(t: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """Return ``(y, t)`` at the largest ``|y|`` (the most compressive F_e), or None."""
    t, y = _finite(np.asarray(t, dtype=float), np.asarray(y, dtype=float))
    if t.size == 0:
        return None
    k = int(np.argmax(np.abs(y)))
    return float(y[k]), float(t[k])


def _max_abs_after(t: np.ndarray, y: np.ndarray, t_from: float) -> float | None:
    t, y = _finite(t, y)
    keep = t >= t_from
    return float(np.max(np.abs(y[keep]))) if keep.any() else None


def _interp(t_query: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.interp(t_query, t, y) if t.size else np.full_like(t_query, np.nan)


# ---------------------------------------------------------------------------
# Events: time origin, growth, break.


_TIMED = ('contact_force', 'force_estimate', 'joint_states', 'base_displacement',
          'tip_position', 'centre_line_error', 'coil_growth', 'clock')


def _stamp_range(run: RunData) -> tuple[float, float]:
    """(first, last) stamp over the time series of the run; (0, 0) without any."""
    series = [s for s in (getattr(run, name) for name in _TIMED) if s is not None and len(s)]
    if not series:
        return 0.0, 0.0
    return min(float(s.stamp[0]) for s in series), max(float(s.stamp[-1]) for s in series)


def _time_origin(run: RunData) -> float:
    """0 for sim time; the first stamp when stamps look like wall-clock epoch time."""
    first = _stamp_range(run)[0]
    return first if first > 1e6 else 0.0


def _growth_interval(run: RunData) -> tuple[float | None, float | None]:
    """Return (start, stop) of coil growth from /coil/growth (or the injection rate)."""
    growth = run.coil_growth
    if growth is not None and len(growth):
        rate = growth.r_t
        active = np.isfinite(rate) & (rate > 0.0)
        if not active.any():
            # No rate published: fall back on t_c increasing.
            t_c = growth.t_c
            active = np.isfinite(t_c) & (t_c > t_c[0] + 1e-9)
            active = np.concatenate([active[1:], [False]]) | active
        if active.any():
            index = np.flatnonzero(active)
            return float(growth.stamp[index[0]]), float(growth.stamp[index[-1]])
        return None, None
    injection = run.injection_rate_cmd
    if injection is not None and len(injection):
        index = np.flatnonzero(np.isfinite(injection.tau_in) & (injection.tau_in > 0.0))
        if index.size:
            return float(injection.stamp[index[0]]), float(injection.stamp[index[-1]])
    return None, None


def break_info(run: RunData) -> dict[str, Any]:
    """Return whether, when and why the supervisor issued the break.

    The time is the log time of the first True on /safety/break; without
    it, the stamp of the first ERROR status on /diagnostics. The reason is
    the ``reason`` value (else the message) of the first ERROR status of the
    supervisor (a status whose name mentions 'supervisor' or 'safety', else
    any ERROR status).

    Parameters
    ----------
    run : RunData
        The run.

    Returns
    -------
    dict
        ``issued`` (bool), ``time`` (s or None), ``time_source`` (topic or
        None), ``reason`` (str or None).
    """
    info: dict[str, Any] = {'issued': False, 'time': None, 'time_source': None, 'reason': None}
    if run.safety_break is not None:
        first = run.safety_break.first_true()
        if first is not None:
            info.update(issued=True, time=first, time_source='/safety/break')
    errors = [r for r in (run.diagnostics or []) if r.level >= 2]
    own = [r for r in errors if 'supervisor' in r.name.lower() or 'safety' in r.name.lower()]
    chosen = (own or errors)[:1]
    if chosen:
        record = chosen[0]
        info['reason'] = record.values.get('reason') or record.message or None
        if not info['issued']:
            info.update(issued=True, time=record.stamp, time_source='/diagnostics')
    return info


@dataclass(frozen=True)
class _Events:
    origin: float
    end: float
    growth_start: float | None
    growth_stop: float | None
    break_time: float | None


def _events(run: RunData) -> _Events:
    origin = _time_origin(run)
    start, stop = _growth_interval(run)
    brk = break_info(run)['time']

    def rel(t: float | None) -> float | None:
        return None if t is None else t - origin

    return _Events(origin, _stamp_range(run)[1] - origin, rel(start), rel(stop), rel(brk))


# ---------------------------------------------------------------------------
# Summary.


def _validate(f_star: float, f_max: float, eps: float | None) -> None:
    for name, value in (('f_star', f_star), ('f_max', f_max)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value < 0.0):
            raise ReportParameterError(f'{name} = {value!r}: must be a negative force in N '
                                       '(compression is negative, errata 4)')
    if eps is not None and not (math.isfinite(eps) and eps > 0.0):
        raise ReportParameterError(f'eps = {eps!r}: must be a positive length in m')


def summarize(run: RunData, f_star: float = -0.1, f_max: float = -0.2) -> dict[str, Any]:
    """Compute the outcome figures of a run (whatever its topics allow).

    Parameters
    ----------
    run : RunData
        The run.
    f_star : float
        Force reference F*, N (negative).
    f_max : float
        Force limit F_e,max, N (negative).

    Returns
    -------
    dict
        JSON-ready values; None where a topic needed is missing. Times are
        relative to the run's time origin (sim time 0).
    """
    ev = _events(run)
    out: dict[str, Any] = {
        'bag': str(run.path) if run.path is not None else None,
        'f_star': f_star, 'f_max': f_max,
        'time_origin': ev.origin, 'end_time': ev.end,
        'growth_start_time': ev.growth_start, 'growth_stop_time': ev.growth_stop,
    }
    keys = ('final_F_e', 'final_F_e_time', 'peak_F_e', 'peak_F_e_time', 'overshoot_percent',
            'settling_time_2pct', 'first_contact_time', 'exceeded_f_max',
            'max_F_e_deviation_percent_during_growth', 'max_F_e_deviation_time',
            'final_F_e_estimate', 'max_abs_estimate_error')
    out.update(dict.fromkeys(keys))
    force = run.contact_force
    if force is not None and len(force):
        t, f_e = force.stamp - ev.origin, force.F_e
        out['final_F_e'], out['final_F_e_time'] = float(f_e[-1]), float(t[-1])
        peak = peak_value(t, f_e)
        if peak is not None:
            out['peak_F_e'], out['peak_F_e_time'] = peak
            # Overshoot beyond F* in the direction of F* (0 if the peak stays short of it).
            out['overshoot_percent'] = max(0.0, (peak[0] - f_star) / f_star * 100.0)
        out['settling_time_2pct'] = settling_time(t, f_e, f_star, 0.02)
        contact = np.flatnonzero(f_e < 0.0)
        out['first_contact_time'] = float(t[contact[0]]) if contact.size else None
        out['exceeded_f_max'] = bool(np.any(f_e < f_max))
        if ev.growth_start is not None:
            t_end = ev.break_time if ev.break_time is not None else ev.end
            during = (t >= ev.growth_start) & (t <= t_end)
            if during.any():
                deviation = np.abs(f_e[during] - f_star) / abs(f_star) * 100.0
                k = int(np.nanargmax(deviation))
                out['max_F_e_deviation_percent_during_growth'] = float(deviation[k])
                out['max_F_e_deviation_time'] = float(t[during][k])
    estimate = run.force_estimate
    if estimate is not None and len(estimate):
        out['final_F_e_estimate'] = float(estimate.F_e[-1])
        if force is not None and len(force):
            truth = _interp(estimate.stamp, force.stamp, force.F_e)
            out['max_abs_estimate_error'] = float(np.nanmax(np.abs(estimate.F_e - truth)))

    out['final_tip_error'] = None
    tip, target = run.tip_position, run.tip_target
    if tip is not None and len(tip) and target is not None and len(target):
        t_end = tip.stamp[-1]
        goal = np.array([np.interp(t_end, target.stamp, target.xy[:, i]) for i in (0, 1)])
        out['final_tip_error'] = float(np.hypot(*(tip.xy[-1] - goal)))

    for key in ('max_abs_delta_w_after_5s', 'max_abs_delta_w_after_6s', 'final_delta_w',
                'final_w', 'final_w_time', 'max_abs_wdot'):
        out[key] = None
    dw = run.centre_line_error
    if dw is not None and len(dw):
        t = dw.stamp - ev.origin
        out['max_abs_delta_w_after_5s'] = _max_abs_after(t, dw.delta_w, 5.0)
        out['max_abs_delta_w_after_6s'] = _max_abs_after(t, dw.delta_w, 6.0)
        out['final_delta_w'] = float(dw.delta_w[-1])
    base = run.base_displacement
    if base is not None and len(base):
        out['final_w'] = float(base.w[-1])
        out['final_w_time'] = float(base.stamp[-1] - ev.origin)
    wdot = run.base_velocity_cmd
    if wdot is not None and len(wdot):
        out['max_abs_wdot'] = float(np.nanmax(np.abs(wdot.wdot)))

    brk = break_info(run)
    out['break_issued'] = brk['issued']
    out['break_time'] = None if brk['time'] is None else brk['time'] - ev.origin
    out['break_time_source'] = brk['time_source']
    out['break_reason'] = brk['reason']
    out['missing_topics'] = list(run.missing_topics)
    out['ignored_topics'] = list(run.ignored_topics)
    out['warnings'] = list(run.warnings)
    return out


def _json_ready(value: Any) -> Any:
    """Plain JSON types; NaN and inf become null (strict JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


# ---------------------------------------------------------------------------
# Figure helpers.


def _figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (6.4, 3.6),
            sharex: bool = True) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=size, dpi=150, layout='constrained')
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, color='#d0d0d0', linewidth=0.6)
        ax.set_axisbelow(True)
        for side in ('top', 'right'):
            ax.spines[side].set_visible(False)
        ax.tick_params(labelsize=8)
    return fig, axes


def _label(ax: Any, xlabel: str | None, ylabel: str) -> None:
    if xlabel:
        ax.set_xlabel(xlabel, fontsize=9)
    ax.set_ylabel(ylabel, fontsize=9)


def _legend(ax: Any, **kwargs: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7.5, framealpha=0.9, **kwargs)


def _mark_events(ax: Any, ev: _Events, label: bool = True) -> None:
    """Vertical lines at the start/stop of growth and at the break."""
    for t, text in ((ev.growth_start, 'growth start'), (ev.growth_stop, 'growth stop')):
        if t is not None:
            ax.axvline(t, color=_C_EVENT, linestyle=':', linewidth=1.0,
                       label=text if label else None)
    if ev.break_time is not None:
        ax.axvline(ev.break_time, color=_C_BREAK, linestyle='-.', linewidth=1.2,
                   label='break' if label else None)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path)
    return path


def _title(fig: Figure, text: str) -> None:
    fig.suptitle(text, fontsize=10)


# ---------------------------------------------------------------------------
# The figures. Each returns the PNG written.


def _plot_force(run: RunData, path: Path, ev: _Events, opts: dict[str, Any]) -> Path:
    f_star, f_max = opts['f_star'], opts['f_max']
    fig, axes = _figure()
    ax = axes[0, 0]
    lows = [f_max]
    if run.contact_force is not None and len(run.contact_force):
        t = run.contact_force.stamp - ev.origin
        ax.plot(t, run.contact_force.F_e, color=_C_ACTUAL, linewidth=1.5,
                label=r'$F_e$ (ground truth)')
        lows.append(float(np.nanmin(run.contact_force.F_e)))
    if run.force_estimate is not None and len(run.force_estimate):
        t = run.force_estimate.stamp - ev.origin
        ax.plot(t, run.force_estimate.F_e, color=_C_ESTIMATE, linewidth=1.1,
                label=r'$\hat F_e$ (estimate)')
        lows.append(float(np.nanmin(run.force_estimate.F_e)))
    ax.axhline(f_star, color=_C_REF, linestyle='--', linewidth=1.1,
               label=rf'$F_e^* = {f_star:g}$ N')
    ax.axhline(f_max, color=_C_LIMIT, linestyle='--', linewidth=1.1,
               label=rf'$F_{{e,\max}} = {f_max:g}$ N')
    _mark_events(ax, ev)
    low = min(lows)
    ax.set_ylim(low * 1.12, abs(low) * 0.08)
    _label(ax, 't (s)', r'contact force $F_e$ (N)')
    _legend(ax, loc='upper right', ncols=2)
    _title(fig, 'Contact force regulation (Fig. 3-5 / 4-9)')
    return _save(fig, path)


def _plot_tip(run: RunData, path: Path, ev: _Events, opts: dict[str, Any]) -> Path:
    fig, axes = _figure(2, 1, size=(6.4, 4.6))
    tip = run.tip_position
    target = run.tip_target
    for row, (name, symbol) in enumerate((('x', 'x_t'), ('y', 'y_t'))):
        ax = axes[row, 0]
        ax.plot(tip.stamp - ev.origin, tip.xy[:, row], color=_C_ACTUAL, linewidth=1.5,
                label=rf'${symbol}$')
        if target is not None and len(target):
            ax.plot(target.stamp - ev.origin, target.xy[:, row], color=_C_REF, linestyle='--',
                    linewidth=1.1, label=rf'${symbol}^*$')
        _mark_events(ax, ev, label=row == 0)
        _label(ax, 't (s)' if row == 1 else None, rf'${symbol}$ (m)')
        ax.ticklabel_format(axis='y', useOffset=False)
        _legend(ax, loc='best')
    _title(fig, 'Catheter tip position (Fig. 3-6 / 4-10)')
    return _save(fig, path)


def _plot_joints(run: RunData, path: Path, ev: _Events, opts: dict[str, Any]) -> Path:
    fig, axes = _figure()
    ax = axes[0, 0]
    bends, targets = run.joint_states, run.joint_targets
    colours = (_C_ACTUAL, _C_SECOND)
    for i in (0, 1):
        ax.plot(bends.stamp - ev.origin, bends.position[:, i], color=colours[i], linewidth=1.5,
                label=rf'$\Delta q_{i + 1}$')
        if targets is not None and len(targets):
            ax.plot(targets.stamp - ev.origin, targets.position[:, i], color=colours[i],
                    linestyle='--', linewidth=1.1, label=rf'$\Delta q_{i + 1}^*$')
    _mark_events(ax, ev)
    _label(ax, 't (s)', r'bend $\Delta q_1 = q_1 - q_0$, $\Delta q_2 = q_2 - q_1$ (rad)')
    _legend(ax, loc='best', ncols=2)
    _title(fig, 'Catheter joint bends (Fig. 3-7 / 4-11)')
    return _save(fig, path)


def _eps_band(ax: Any, eps: float | None, scale: float) -> None:
    if eps is None:
        return
    ax.axhspan(-eps * scale, eps * scale, color='#2e8b57', alpha=0.12, linewidth=0)
    for sign in (1, -1):
        ax.axhline(sign * eps * scale, color='#2e8b57', linestyle='--', linewidth=1.0,
                   label=rf'$\pm\varepsilon = \pm{eps * scale:g}$ mm' if sign > 0 else None)


def _plot_base(run: RunData, path: Path, ev: _Events, opts: dict[str, Any]) -> Path:
    panels = [p for p in ('w', 'dw') if (run.base_displacement if p == 'w'
                                         else run.centre_line_error) is not None]
    fig, axes = _figure(len(panels), 1, size=(6.4, 2.4 + 2.0 * len(panels)))
    for row, panel in enumerate(panels):
        ax = axes[row, 0]
        last = row == len(panels) - 1
        if panel == 'w':
            base = run.base_displacement
            ax.plot(base.stamp - ev.origin, base.w * 1e3, color=_C_ACTUAL, linewidth=1.5,
                    label=r'$w$')
            _label(ax, 't (s)' if last else None, r'base displacement $w$ (mm)')
        else:
            dw = run.centre_line_error
            ax.axhline(0.0, color=_C_REF, linestyle='--', linewidth=1.0, label='0')
            _eps_band(ax, opts['eps'], 1e3)
            ax.plot(dw.stamp - ev.origin, dw.delta_w * 1e3, color=_C_SECOND, linewidth=1.5,
                    label=r'$\Delta w$')
            _label(ax, 't (s)' if last else None, r'centre-line error $\Delta w$ (mm)')
        _mark_events(ax, ev, label=row == 0)
        _legend(ax, loc='best')
    _title(fig, r'Base displacement $w$ and error $\Delta w$ (Fig. 4-12)')
    return _save(fig, path)


def _plot_wdot(run: RunData, path: Path, ev: _Events, opts: dict[str, Any]) -> Path:
    fig, axes = _figure()
    ax = axes[0, 0]
    cmd = run.base_velocity_cmd
    ax.plot(cmd.stamp - ev.origin, cmd.wdot * 1e3, color=_C_ACTUAL, linewidth=1.5,
            label=r'$\dot w$')
    ax.axhline(0.0, color=_C_REF, linewidth=0.8)
    _mark_events(ax, ev)
    _label(ax, 't (s)', r'base velocity $\dot w$ (mm/s)')
    _legend(ax, loc='best')
    _title(fig, r'Base velocity command $\dot w$ (Fig. 4-13)')
    return _save(fig, path)


# ---------------------------------------------------------------------------
# Deployment snapshots (Fig. 4-15).


def _nearest(series: TimeSeries | None, t: float) -> int | None:
    if series is None or len(series) == 0:
        return None
    return int(np.argmin(np.abs(series.stamp - t)))


def infer_base(run: RunData, model: Model) -> tuple[float, float] | None:
    """Estimate (x0, y0) from the true tip, the bends and w (median over samples).

    (x0, y0) = t - h(q) of a model based at the origin (Eqs. 3-2, 4-1). Returns None
    unless /plant/tip_position and /fbg/joint_states are present.
    """
    tip, bends = run.tip_position, run.joint_states
    if tip is None or bends is None or len(tip) == 0 or len(bends) == 0:
        return None
    t = tip.stamp
    dq = np.column_stack([_interp(t, bends.stamp, bends.position[:, i]) for i in (0, 1)])
    base = run.base_displacement
    w = _interp(t, base.stamp, base.w) if base is not None and len(base) else np.zeros_like(t)
    at_origin = replace(model, x0=0.0, y0=0.0)
    offsets = []
    for (x, y), (dq1, dq2), wk in zip(tip.xy, dq, w):
        q1 = model.q0 + dq1
        hx, hy = tip_position(at_origin, q1, q1 + dq2, wk)
        offsets.append((x - hx, y - hy))
    offsets = np.asarray(offsets, dtype=float)
    keep = np.all(np.isfinite(offsets), axis=1)
    if not keep.any():
        return None
    return float(np.median(offsets[keep, 0])), float(np.median(offsets[keep, 1]))


@dataclass
class _Scene:
    t: float
    wall: list[np.ndarray]
    c_join: list[np.ndarray]
    catheter: list[np.ndarray]
    coil: list[tuple[np.ndarray, float]]
    coil_lines: list[np.ndarray]
    target: list[np.ndarray]
    base_axis: np.ndarray | None
    source: str


def _scene_from_markers(t: float, scene: MarkerScene) -> _Scene:
    shapes = scene.shapes

    def lines(ns: str) -> list[np.ndarray]:
        out = []
        for s in shapes.get(ns, []):
            if s.kind == 'segments':
                out.extend(s.points[i:i + 2] for i in range(0, len(s.points) - 1, 2))
            elif s.kind in ('line', 'points'):
                out.append(s.points)
        return out

    coil_circles = [(s.points[0], s.radius) for s in shapes.get('coil', [])
                    if s.kind == 'circle']
    coil_circles += [(p, s.radius) for s in shapes.get('coil', [])
                     if s.kind == 'points' and s.radius > 0 for p in s.points]
    coil_lines = [s.points for s in shapes.get('coil', []) if s.kind == 'line']
    targets = [s.points[0] for s in shapes.get('target', []) if len(s.points)]
    walls = [np.vstack([w, w[:1]]) if len(w) >= 3 and not np.allclose(w[0], w[-1]) else w
             for w in lines('wall')]  # the wall is a closed polygon even if the strip is not
    return _Scene(t, walls, lines('c_join'), lines('catheter'), coil_circles,
                  coil_lines, targets, None, 'markers')


def _scene_from_topics(run: RunData, t: float, scene_model: SceneModel) -> _Scene:
    abs_t = t
    model = scene_model.model
    wall = [np.asarray(wall_region(model).exterior.coords, dtype=float)]
    c_join = []
    if run.feasible_region is not None:
        hit = run.feasible_region.nearest(abs_t)
        if hit is not None and len(hit[1]):
            c_join.append(hit[1])
    catheter, coil, coil_lines, target = [], [], [], []
    w = 0.0
    k = _nearest(run.base_displacement, abs_t)
    if k is not None:
        w = float(run.base_displacement.w[k])
    k = _nearest(run.joint_states, abs_t)
    tip = None
    if k is not None and np.all(np.isfinite(run.joint_states.position[k])):
        dq1, dq2 = run.joint_states.position[k]
        q1 = model.q0 + dq1
        links = np.array(link_points(model, q1, q1 + dq2, w))
        catheter.append(links)
        tip = links[-1]
    k = _nearest(run.tip_target, abs_t)
    if k is not None:
        target.append(run.tip_target.xy[k])
    if tip is not None:
        # Coil sketch: a circle of diameter t_c against the wall along u (tip -> e),
        # its far side indented by delta_max + delta with delta = F_e / k_e (Eq. 2-25).
        e = np.array([model.xe, model.ye])
        rho = float(np.hypot(*(e - tip)))
        if rho > 0:
            u = (e - tip) / rho
            k = _nearest(run.coil_growth, abs_t)
            t_c = float(run.coil_growth.t_c[k]) if k is not None else scene_model.coil_length
            t_c = t_c if math.isfinite(t_c) and t_c > 0 else scene_model.coil_length
            k = _nearest(run.contact_force, abs_t)
            f_e = float(run.contact_force.F_e[k]) if k is not None else 0.0
            reach = rho - model.delta_max - min(f_e, 0.0) / model.k_e
            centre = tip + (reach - t_c / 2) * u
            coil.append((centre, t_c / 2))
            coil_lines.append(np.array([tip, tip + max(reach - t_c, 0.0) * u]))
    c0 = np.array(model.c0)
    start = np.array([model.x0, model.y0]) - 0.03 * c0
    axis = np.array([start, start + 0.45 * c0])
    return _Scene(t, wall, c_join, catheter, coil, coil_lines, target, axis, 'topics')


def _snapshot_times(ev: _Events) -> list[tuple[float, str]]:
    """t = 0, start of growth, middle, end or break (Fig. 4-15); thirds without growth."""
    end, end_label, first_label = ev.end, 'end', 'start'
    if ev.break_time is not None:
        if ev.break_time > 0.0:
            end, end_label = ev.break_time, 'break'
        else:
            # A break at start-up (e.g. an unreachable target): show the frozen run.
            first_label = 'start, break'
    if ev.growth_start is not None and 0.0 < ev.growth_start < end:
        start = ev.growth_start
        return [(0.0, first_label), (start, 'growth start'), (0.5 * (start + end), 'mid'),
                (end, end_label)]
    return [(0.0, first_label), (end / 3, ''), (2 * end / 3, ''), (end, end_label)]


def _merge_scenes(markers: _Scene, topics: _Scene) -> _Scene:
    """Markers where present, the topics' element where a namespace is missing."""
    def pick(name: str) -> Any:
        return getattr(markers, name) or getattr(topics, name)

    coil_from_markers = bool(markers.coil or markers.coil_lines)
    return _Scene(topics.t, pick('wall'), pick('c_join'), pick('catheter'),
                  markers.coil if coil_from_markers else topics.coil,
                  markers.coil_lines if coil_from_markers else topics.coil_lines,
                  pick('target'), topics.base_axis, 'markers')


def _draw_scene(ax: Any, scene: _Scene) -> None:
    if scene.base_axis is not None:
        ax.plot(*scene.base_axis.T, color='#bbbbbb', linestyle='--', linewidth=0.8,
                label=r'base axis $q_0$')
    for i, poly in enumerate(scene.c_join):
        ax.add_patch(Polygon(poly, closed=True, facecolor='#9ecae1', edgecolor='#3182bd',
                             alpha=0.5, linewidth=0.8,
                             label=r'$C_{join}$' if i == 0 else None))
    for i, line in enumerate(scene.wall):
        ax.plot(*line.T, color='black', linewidth=1.6, label='wall' if i == 0 else None)
    for i, line in enumerate(scene.catheter):
        ax.plot(*line.T, color='#444444', linewidth=2.2, marker='o', markersize=3,
                label='catheter' if i == 0 else None)
    for line in scene.coil_lines:
        ax.plot(*line.T, color='#e6550d', linewidth=1.0)
    for i, (centre, radius) in enumerate(scene.coil):
        ax.add_patch(Circle(centre, radius, facecolor='#fdae6b', edgecolor='#e6550d',
                            alpha=0.8, linewidth=1.0, label='coil' if i == 0 else None))
    for i, point in enumerate(scene.target):
        ax.plot(point[0], point[1], marker='x', color=_C_LIMIT, markersize=7, mew=1.8,
                linestyle='none', label=r'target $x^*$' if i == 0 else None)


def _scene_extent(scenes: Sequence[_Scene]) -> tuple[np.ndarray, np.ndarray]:
    points = []
    for s in scenes:
        points.extend(s.wall + s.c_join + s.catheter + s.coil_lines)
        points.extend(np.atleast_2d(p) for p in s.target)
        points.extend(np.array([c - r, c + r]) for c, r in s.coil)
    stack = np.vstack([p for p in points if len(p)]) if points else np.zeros((1, 2))
    stack = stack[np.all(np.isfinite(stack), axis=1)]
    low, high = stack.min(axis=0), stack.max(axis=0)
    margin = 0.05 * max(float(np.max(high - low)), 1e-3)
    return low - margin, high + margin


def deployment_snapshots(run: RunData, model: SceneModel | None = None) -> Figure:
    """The four stages of the deployment (Fig. 4-15): markers first, else the topics.

    Parameters
    ----------
    run : RunData
        The run.
    model : SceneModel or None
        The run's geometry; None: :func:`find_scene_model` of the run's bag. A figure
        drawn with the Table 3-1 defaults logs a note saying so.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (2 x 2 axes), not yet saved.
    """
    scene_model = model if model is not None else find_scene_model(run.path)
    if scene_model.source == DEFAULT_GEOMETRY:
        log.warning('no scenario for %s (give --scenario, or keep %s beside the bag): '
                    'the deployment snapshots use the %s where the bag has no markers',
                    run.path or 'this run', SCENARIO_FILE, DEFAULT_GEOMETRY)
    if scene_model.infer_base:
        base = infer_base(run, scene_model.model)
        if base is not None:
            scene_model = replace(scene_model, model=replace(scene_model.model, x0=base[0],
                                                             y0=base[1]))
    ev = _events(run)
    times = _snapshot_times(ev)
    scenes: list[_Scene] = []
    marker_scenes = read_marker_scenes(run, [t + ev.origin for t, _ in times])
    for (t, _), marker_scene in zip(times, marker_scenes):
        scene = _scene_from_topics(run, t + ev.origin, scene_model)
        if marker_scene is not None and marker_scene.shapes:
            scene = _merge_scenes(_scene_from_markers(t, marker_scene), scene)
        scenes.append(scene)
    low, high = _scene_extent(scenes)
    # Size the panels to the scene's aspect so equal axes do not leave wide margins.
    aspect = float(np.clip((high[0] - low[0]) / (high[1] - low[1]), 0.4, 2.5))
    panel = 3.3
    fig, axes = _figure(2, 2, size=(2 * panel * aspect + 1.4, 2 * panel + 1.3), sharex=False)
    for ax, scene, (t, label) in zip(axes.flat, scenes, times):
        _draw_scene(ax, scene)
        ax.set_xlim(low[0], high[0])
        ax.set_ylim(low[1], high[1])
        ax.set_aspect('equal', adjustable='box')
        ax.set_title(f't = {t:.2f} s' + (f' ({label})' if label else ''), fontsize=9)
        _label(ax, 'x (m)', 'y (m)')
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for ax in axes.flat[1:]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        try:                    # 'outside' placement: matplotlib >= 3.7
            fig.legend(handles, labels, loc='outside lower center',
                       ncols=min(len(labels), 6), fontsize=8)
        except (ValueError, TypeError):      # older (Ubuntu Noble's 3.6): below the axes
            fig.legend(handles, labels, loc='lower center', ncol=min(len(labels), 6),
                       fontsize=8, bbox_to_anchor=(0.5, -0.02))
    source = 'markers' if any(s.source == 'markers' for s in scenes) else 'topics'
    _title(fig, f'Stages of coil deployment (Fig. 4-15 style, from {source})')
    return fig


def _plot_snapshots(run: RunData, path: Path, ev: _Events, opts: dict[str, Any]) -> Path:
    return _save(deployment_snapshots(run, opts['model']), path)


@dataclass(frozen=True)
class _FigureSpec:
    name: str
    thesis: str
    any_of: tuple[str, ...]
    draw: Callable[[RunData, Path, _Events, dict[str, Any]], Path]


_FIGURES: tuple[_FigureSpec, ...] = (
    _FigureSpec('contact_force.png', 'Fig. 3-5 / 4-9',
                ('/plant/contact_force', '/contact/force_estimate'), _plot_force),
    _FigureSpec('tip_position.png', 'Fig. 3-6 / 4-10', ('/plant/tip_position',), _plot_tip),
    _FigureSpec('joint_bends.png', 'Fig. 3-7 / 4-11', ('/fbg/joint_states',), _plot_joints),
    _FigureSpec('base_displacement.png', 'Fig. 4-12',
                ('/fluoro/base_displacement', '/constraints/centre_line_error'), _plot_base),
    _FigureSpec('base_velocity.png', 'Fig. 4-13', ('/catheter/base_velocity_cmd',),
                _plot_wdot),
    _FigureSpec('deployment_snapshots.png', 'Fig. 4-15',
                ('/visualization/markers', '/fbg/joint_states'), _plot_snapshots),
)


# ---------------------------------------------------------------------------
# Public entry points.


def write_report(bag: str | Path | RunData, out_dir: str | Path, f_star: float = -0.1,
                 f_max: float = -0.2, eps: float | None = None,
                 model: SceneModel | None = None) -> dict[str, Any]:
    """Draw the figures a run's topics allow and write ``report_summary.json``.

    Parameters
    ----------
    bag : str, pathlib.Path or RunData
        A bag (read with :func:`~coil_deploy.bag.reader.read_bag`) or data
        already read.
    out_dir : str or pathlib.Path
        Output directory (created if needed).
    f_star : float
        Force reference F*, N (negative; -0.1 in the thesis).
    f_max : float
        Force limit F_e,max, N (negative; -0.2 in the thesis).
    eps : float or None
        Tolerance eps of the base law, m; draws the +-eps band on Delta_w
        when given.
    model : SceneModel or None
        The run's geometry, for the snapshot figure where the bag has no markers; None:
        :func:`find_scene_model` (DIR/scenario.yaml beside DIR/bag, else the defaults).

    Returns
    -------
    dict
        The summary written (see :func:`summarize`), plus ``figures``
        (file names written), ``figure_refs`` (file -> thesis figure) and
        ``skipped_figures`` (file -> missing topics).

    Raises
    ------
    BagReadError
        If `bag` is a path that cannot be read.
    ReportParameterError
        If `f_star`, `f_max` or `eps` is out of range.
    ScenarioError
        If `model` is None and the run's DIR/scenario.yaml cannot be used.
    """
    _validate(f_star, f_max, eps)
    run = bag if isinstance(bag, RunData) else read_bag(bag)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    opts = {'f_star': f_star, 'f_max': f_max, 'eps': eps, 'model': model}
    ev = _events(run)
    summary = summarize(run, f_star, f_max)
    summary['eps'] = eps
    figures: list[str] = []
    refs: dict[str, str] = {}
    skipped: dict[str, list[str]] = {}
    for spec in _FIGURES:
        if not any(run.has(topic) for topic in spec.any_of):
            skipped[spec.name] = list(spec.any_of)
            continue
        if spec.draw is _plot_snapshots and opts['model'] is None:
            opts['model'] = find_scene_model(run.path)      # only when it is drawn
        spec.draw(run, out / spec.name, ev, opts)
        figures.append(spec.name)
        refs[spec.name] = spec.thesis
    summary['figures'] = figures
    summary['figure_refs'] = refs
    summary['skipped_figures'] = skipped
    summary['geometry_source'] = opts['model'].source if opts['model'] is not None else None
    summary = _json_ready(summary)
    (out / SUMMARY_NAME).write_text(json.dumps(summary, indent=2) + '\n')
    return summary


def plot_beta_sweep(runs: Sequence[tuple[str, RunData]], path: str | Path,
                    eps: float | None = None) -> Path:
    """Overlay Delta_w of several runs (Fig. 4-14, one run per beta).

    Parameters
    ----------
    runs : sequence of (str, RunData)
        Legend label and data of each run; a break is marked with a cross.
    path : str or pathlib.Path
        PNG to write.
    eps : float or None
        Tolerance eps, m; draws the +-eps band when given.

    Returns
    -------
    pathlib.Path
        The PNG written.

    Raises
    ------
    ReportParameterError
        If no run has /constraints/centre_line_error.
    """
    usable = [(label, run) for label, run in runs if run.has('/constraints/centre_line_error')]
    if not usable:
        raise ReportParameterError('plot_beta_sweep: no run has /constraints/centre_line_error '
                                   f'(runs: {[label for label, _ in runs]})')
    fig, axes = _figure(size=(6.4, 3.8))
    ax = axes[0, 0]
    ax.axhline(0.0, color=_C_REF, linestyle='--', linewidth=1.0)
    _eps_band(ax, eps, 1e3)
    colours = ('#1f4e9c', '#c0392b', '#2e8b57', '#e08a00', '#6a3d9a', '#8c564b')
    growth_marked = False
    for i, (label, run) in enumerate(usable):
        ev = _events(run)
        dw = run.centre_line_error
        t = dw.stamp - ev.origin
        colour = colours[i % len(colours)]
        ax.plot(t, dw.delta_w * 1e3, color=colour, linewidth=1.4, label=label)
        if ev.break_time is not None:
            y = np.interp(ev.break_time, t, dw.delta_w) * 1e3
            ax.plot(ev.break_time, y, marker='X', color=colour, markersize=8, linestyle='none',
                    label=f'{label}: break at {ev.break_time:.2f} s')
        if not growth_marked and ev.growth_start is not None:
            ax.axvline(ev.growth_start, color=_C_EVENT, linestyle=':', linewidth=1.0,
                       label='growth start')
            growth_marked = True
    _label(ax, 't (s)', r'centre-line error $\Delta w$ (mm)')
    _legend(ax, loc='best')
    _title(fig, r'$\Delta w$ for several gains $\beta$ (Fig. 4-14)')
    return _save(fig, Path(path))


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='python -m coil_deploy.report',
        description='Draw thesis-style figures and a summary of a coil_deploy bag.')
    parser.add_argument('bag', help='rosbag2 bag directory (with metadata.yaml) or .mcap file')
    parser.add_argument('--out', required=True, help='output directory for PNGs and '
                        f'{SUMMARY_NAME}')
    parser.add_argument('--f-star', type=float, default=-0.1,
                        help='force reference F* in N, negative (default -0.1)')
    parser.add_argument('--f-max', type=float, default=-0.2,
                        help='force limit F_e,max in N, negative (default -0.2)')
    parser.add_argument('--eps', type=float, default=None,
                        help='base-law tolerance eps in m, draws the +-eps band')
    parser.add_argument('--scenario', action='append', default=[], metavar='FILE',
                        help='the run\'s scenario file(s), for the geometry of the snapshots '
                        f'(repeatable, later files win; default: {SCENARIO_FILE} beside the '
                        'bag\'s directory, else the Table 3-1 defaults)')
    parser.add_argument('--q0', type=float, default=None,
                        help='catheter base angle in rad (default: the scenario\'s)')
    parser.add_argument('--base', type=float, nargs=2, metavar=('X0', 'Y0'), default=None,
                        help='base point at w = 0 in m (default: the scenario\'s; without a '
                        'scenario inferred from the tip, else 0.011 0.011)')
    parser.add_argument('--link-length', type=float, default=None,
                        help='catheter link length l in m (default: the scenario\'s)')
    parser.add_argument('--sweep', action='append', default=[], metavar='LABEL=BAG',
                        help='also overlay Delta_w of this bag in beta_sweep.png (repeatable)')
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point.

    Returns
    -------
    int
        EXIT_COMPLETED (0) on success; EXIT_INVALID (2) for a bag or scenario that
        cannot be read or an invalid option (one-line message on stderr, no traceback);
        EXIT_FAILURE (1) if the output cannot be written.
    """
    args = _parse_args(argv)
    prog = 'coil_deploy.analysis.figures'
    try:
        for option, value in (('--q0', args.q0), ('--link-length', args.link_length)):
            if value is not None and not math.isfinite(value):
                raise ReportParameterError(f'{option} = {value!r}: must be finite')
        if args.link_length is not None and not args.link_length > 0:
            raise ReportParameterError(f'--link-length = {args.link_length!r}: must be > 0 m')
        run = read_bag(args.bag)
        model = (SceneModel.from_scenario(load_scenario(args.scenario), ', '.join(args.scenario))
                 if args.scenario else find_scene_model(run.path))
        model = model.overridden(q0=args.q0, base=args.base, link_length=args.link_length)
        summary = write_report(run, args.out, f_star=args.f_star, f_max=args.f_max,
                               eps=args.eps, model=model)
        if args.sweep:
            bag_path = Path(args.bag).resolve()
            # DIR/bag is the layout of a run: label it by the run directory.
            label = bag_path.parent.name if bag_path.name == 'bag' else bag_path.name
            runs = [(label, run)]
            for item in args.sweep:
                label, sep, bag = item.partition('=')
                if not sep or not label or not bag:
                    raise ReportParameterError(f'--sweep {item!r}: expected LABEL=BAG')
                runs.append((label, read_bag(bag)))
            plot_beta_sweep(runs, Path(args.out) / 'beta_sweep.png', eps=args.eps)
            summary['figures'].append('beta_sweep.png')
            summary['figure_refs']['beta_sweep.png'] = 'Fig. 4-14'
            (Path(args.out) / SUMMARY_NAME).write_text(json.dumps(summary, indent=2) + '\n')
    except (BagReadError, ReportParameterError, ScenarioError) as err:
        print(f'{prog}: error: {" ".join(str(err).split())}', file=sys.stderr)
        return EXIT_INVALID
    except OSError as err:
        print(f'{prog}: error: cannot write the report to {args.out}: {err}', file=sys.stderr)
        return EXIT_FAILURE
    missing = summary['missing_topics']
    print(f'{prog}: wrote {len(summary["figures"])} figure(s) and {SUMMARY_NAME} to {args.out}'
          + (f'; missing topics: {", ".join(missing)}' if missing else ''))
    return EXIT_COMPLETED


if __name__ == '__main__':
    sys.exit(main())
