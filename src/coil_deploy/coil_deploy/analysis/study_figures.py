"""Figures of a robustness study, from DIR/results.parquet and DIR/study.json (app/study.py).

    break_probability.png   fraction of samples that broke over two factors (heat map)
    fe_error_vs_stiffness.png  F_e(T) error against the plant/controller series stiffness ratio
    delta_w_envelopes.png   Delta_w(t): median and 5-95 % band per level of a factor
    sensitivity.png         factor ranking: Sobol S1/ST (SALib) for a Sobol design, else the
                            absolute Spearman rank correlation

Only matplotlib (Agg), pandas and, for Sobol designs, SALib.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

FIGURES = ('break_probability.png', 'fe_error_vs_stiffness.png', 'delta_w_envelopes.png',
           'sensitivity.png')
MAX_LEVELS = 8        # a drawn factor with more distinct values is binned (quantiles)
MAX_GRID_LEVELS = 16  # grid values are shown as they are up to this many


def write_figures(run_dir: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Write every figure of the study in ``run_dir``; return the files written."""
    import matplotlib
    matplotlib.use('Agg')
    import pandas as pd
    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir else run_dir / 'figures'
    out_dir.mkdir(parents=True, exist_ok=True)
    frame = pd.read_parquet(run_dir / 'results.parquet')
    meta = json.loads((run_dir / 'study.json').read_text())
    factors = [f['name'] for f in meta['study']['factors']]
    options = meta['study'].get('figures') or {}
    ok = frame[frame['status'] == 'ok'].copy()
    ok['broke'] = (ok['outcome'] == 'break').astype(float) if 'outcome' in ok else np.nan
    written = []
    title = meta['study']['name']
    for name, draw in (('break_probability.png', _break_heatmap),
                       ('fe_error_vs_stiffness.png', _fe_vs_ratio),
                       ('delta_w_envelopes.png', _envelopes),
                       ('sensitivity.png', _sensitivity)):
        if not len(ok):
            break
        path = out_dir / name
        if draw(ok, frame, factors, options, meta, title, path):
            written.append(path)
    return written


def _levels(series, grid: bool = False):
    """(labels per row, ordered level labels): the values, or quantile bins of them."""
    import pandas as pd
    values = series.dropna().unique()
    max_levels = MAX_GRID_LEVELS if grid else MAX_LEVELS
    if len(values) <= max_levels:
        order = sorted(values)
        return series.map(_fmt), [_fmt(v) for v in order]
    bins = pd.qcut(series, q=min(6, max_levels), duplicates='drop')
    # labelled by the smallest and largest value in each bin (qcut widens the first edge)
    names = {b: f'{series[bins == b].min():.3g}-{series[bins == b].max():.3g}'
             for b in bins.cat.categories}
    return bins.map(names), [names[b] for b in bins.cat.categories]


def _fmt(v) -> str:
    return f'{v:.4g}' if isinstance(v, (float, np.floating)) else str(v)


def _break_heatmap(ok, frame, factors, options, meta, title, path) -> bool:
    import matplotlib.pyplot as plt
    pair = list(options.get('heatmap') or factors[:2])
    if len(pair) == 1:
        pair = pair * 2
    x_name, y_name = pair[0], pair[-1] if len(pair) > 1 else pair[0]
    if len(factors) == 1:
        y_name = None
    grid = _grid_factors(meta)
    xl, x_order = _levels(ok[x_name], x_name in grid)
    if y_name:
        yl, y_order = _levels(ok[y_name], y_name in grid)
    else:
        yl, y_order = xl.map(lambda _: 'all'), ['all']
    p = np.full((len(y_order), len(x_order)), np.nan)
    n = np.zeros_like(p, dtype=int)
    for i, yv in enumerate(y_order):
        for j, xv in enumerate(x_order):
            sel = ok['broke'][(xl == xv) & (yl == yv)]
            n[i, j] = len(sel)
            if len(sel):
                p[i, j] = sel.mean()
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 + 0.9 * len(x_order)),
                                    max(3.0, 1.8 + 0.6 * len(y_order))))
    im = ax.imshow(p, origin='lower', cmap='Reds', vmin=0.0, vmax=1.0, aspect='auto')
    for i in range(len(y_order)):
        for j in range(len(x_order)):
            if n[i, j]:
                ax.text(j, i, f'{p[i, j]:.2f}\nn={n[i, j]}', ha='center', va='center',
                        fontsize=7, color='white' if p[i, j] > 0.6 else 'black')
    ax.set_xticks(range(len(x_order)), x_order, rotation=45, ha='right', fontsize=8)
    ax.set_yticks(range(len(y_order)), y_order, fontsize=8)
    ax.set_xlabel(_label(meta, x_name))
    ax.set_ylabel(_label(meta, y_name) if y_name else '')
    failed = int((frame['status'] != 'ok').sum())
    ax.set_title(f'{title}: break probability' + (f' ({failed} failed samples left out)'
                                                   if failed else ''), fontsize=9)
    fig.colorbar(im, ax=ax, label='P(break)')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def _fe_vs_ratio(ok, frame, factors, options, meta, title, path) -> bool:
    import matplotlib.pyplot as plt
    if 'stiffness_ratio' not in ok or 'f_e_final_err_pct' not in ok:
        return False
    fig, ax = plt.subplots(figsize=(6, 4))
    for outcome, style in (('completed', dict(marker='o', color='tab:blue')),
                           ('break', dict(marker='x', color='tab:red'))):
        sel = ok[ok['outcome'] == outcome]
        if len(sel):
            ax.scatter(sel['stiffness_ratio'], sel['f_e_final_err_pct'], s=18, alpha=0.7,
                       label=f'{outcome} ({len(sel)})', **style)
    ax.axhline(0.0, color='k', lw=0.6)
    ax.axvline(1.0, color='k', lw=0.6, ls=':')
    ax.set_xlabel('plant / controller series stiffness  k_e k_c / (k_e + k_c)')
    ax.set_ylabel('F_e(T) error  (F_e - F*) / |F*|  [%]')
    ax.set_title(f'{title}: force error against stiffness mismatch\n(break: F_e at the end '
                 'of the post-break time)', fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def _envelopes(ok, frame, factors, options, meta, title, path) -> bool:
    import matplotlib.pyplot as plt
    if 'trace_delta_w' not in ok:
        return False
    traces = ok.dropna(subset=['trace_delta_w'])
    if not len(traces):
        return False
    by = options.get('envelope_by')
    by = by[0] if isinstance(by, list) else by
    grid = _grid_factors(meta)
    if by is None and factors and (factors[0] in grid or ok[factors[0]].nunique() <= MAX_LEVELS):
        by = factors[0]
    labels, order = _levels(traces[by], by in grid) if by else (traces['outcome'],
                                                     sorted(traces['outcome'].unique()))
    t = np.asarray(traces['trace_t'].iloc[0], float)
    fig, ax = plt.subplots(figsize=(7, 4))
    colours = plt.get_cmap('viridis')(np.linspace(0, 0.9, max(1, len(order))))
    for colour, level in zip(colours, order):
        rows = traces[labels == level]
        m = 1e3 * np.array([np.asarray(r, float) for r in rows['trace_delta_w']])
        with warnings.catch_warnings():       # all-empty instants after every run broke
            warnings.simplefilter('ignore', RuntimeWarning)
            lo, med, hi = np.nanpercentile(m, [5, 50, 95], axis=0)
        name = f'{by} = {level}' if by else str(level)
        ax.fill_between(t, lo, hi, color=colour, alpha=0.25, lw=0)
        ax.plot(t, med, color=colour, lw=1.2, label=f'{name} (n={len(rows)})')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('Delta_w [mm]')
    ax.set_title(f'{title}: Delta_w(t), median and 5-95 % band (runs end at a break)',
                 fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


SENSITIVITY_OUTPUTS = ('broke', 'f_e_final_err_abs_pct')


def sensitivity(ok, factors: Sequence[str], meta: dict, output: str) -> dict[str, Any]:
    """Indices of each factor for ``output``: Sobol S1, ST (and 95 % half-widths) for a
    Sobol (Saltelli) design, else |Spearman rho|. A Saltelli block with a missing or NaN
    output (failed sample, or a break for the force error) is left out."""
    design = meta['design']
    y_all = _output(ok, output)
    if design['kind'] == 'sobol':
        from SALib.analyze import sobol
        names = design['distribution_factors']
        d = len(names)
        step = d + 2
        by_sample = dict(zip(ok['sample'], y_all))
        blocks = []
        for j in range(design['base_samples']):
            ys = [by_sample.get(j * step + k) for k in range(step)]
            if all(y is not None and np.isfinite(y) for y in ys):
                blocks.extend(ys)
        if len(blocks) < 2 * step or np.std(blocks) == 0:
            return {'method': 'sobol', 'names': names, 'S1': [np.nan] * d,
                    'ST': [np.nan] * d, 'S1_conf': [np.nan] * d, 'ST_conf': [np.nan] * d,
                    'blocks': len(blocks) // step}
        problem = {'num_vars': d, 'names': names, 'bounds': [[0.0, 1.0]] * d}
        res = sobol.analyze(problem, np.asarray(blocks), calc_second_order=False, seed=1)
        return {'method': 'sobol', 'names': names, 'S1': list(res['S1']),
                'ST': list(res['ST']), 'S1_conf': list(res['S1_conf']),
                'ST_conf': list(res['ST_conf']), 'blocks': len(blocks) // step}
    from scipy.stats import spearmanr
    rho = []
    for name in factors:
        x = ok[name]
        if not np.issubdtype(x.dtype, np.number) or x.nunique() < 2 or np.nanstd(y_all) == 0:
            rho.append(np.nan)
            continue
        r = spearmanr(x, y_all, nan_policy='omit').statistic
        rho.append(abs(float(r)))
    return {'method': 'spearman', 'names': list(factors), 'abs_rho': rho}


def _output(ok, output: str) -> np.ndarray:
    """The output per row; |F_e(T) error| only where the run completed (after a break F_e
    is that of the frozen target: it would rank what breaks, not the force error)."""
    if output == 'f_e_final_err_abs_pct':
        err = np.abs(ok['f_e_final_err_pct'].to_numpy(float))
        return np.where(ok['outcome'].to_numpy() == 'completed', err, np.nan)
    return ok[output].to_numpy(float)


def _sensitivity(ok, frame, factors, options, meta, title, path) -> bool:
    import matplotlib.pyplot as plt
    outputs = options.get('sensitivity_outputs') or list(SENSITIVITY_OUTPUTS)
    fig, axes = plt.subplots(1, len(outputs), figsize=(4.5 * len(outputs), 3.6), squeeze=False)
    for ax, output in zip(axes[0], outputs):
        res = sensitivity(ok, factors, meta, output)
        names = res['names']
        if res['method'] == 'sobol':
            key = np.nan_to_num(res['ST'], nan=-1.0)
            order = np.argsort(key)[::-1]
            y = np.arange(len(names))
            ax.barh(y - 0.2, np.asarray(res['S1'])[order], 0.4,
                    xerr=np.asarray(res['S1_conf'])[order], label='S1 (first order)')
            ax.barh(y + 0.2, np.asarray(res['ST'])[order], 0.4,
                    xerr=np.asarray(res['ST_conf'])[order], label='ST (total)')
            ax.set_xlabel(f"Sobol index ({res['blocks']} Saltelli blocks)")
            ax.legend(fontsize=7)
        else:
            key = np.nan_to_num(res['abs_rho'], nan=-1.0)
            order = np.argsort(key)[::-1]
            y = np.arange(len(names))
            ax.barh(y, np.nan_to_num(np.asarray(res['abs_rho'])[order]), 0.6)
            ax.set_xlabel('|Spearman rank correlation|')
        ax.set_yticks(y, [names[i] for i in order], fontsize=8)
        ax.invert_yaxis()
        ax.set_title(f'output: {output}' + (' (completed runs)' if output ==
                                             'f_e_final_err_abs_pct' else ''), fontsize=9)
        ax.grid(alpha=0.3, axis='x')
    fig.suptitle(f'{title}: sensitivity ranking of the factors', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def _grid_factors(meta: dict) -> set[str]:
    return {f['name'] for f in meta['study']['factors'] if f['kind'] == 'grid'}


def _label(meta: dict, name: str | None) -> str:
    for f in meta['study']['factors']:
        if f['name'] == name:
            where = ','.join(f['nodes'])
            return f"{name}\n{f['parameter']} @ {where}" + (' (x base)' if f['relative']
                                                              else '')
    return name or ''
