"""Robustness studies on Dask: ``python -m coil_deploy.study``.

    python -m coil_deploy.study config/studies/r4a_beta_mismatch_grid.yaml --out runs/s1
    python -m coil_deploy.study STUDY.yaml --out DIR --scheduler tcp://host:8786

A study file names a base scenario (config/ parameter files, layered as --scenario does),
factors (grid values or distributions) aimed at any declared parameter of any node view, a
design (grid, Latin hypercube, Sobol/Saltelli, plain random; seeded) and the outputs to
collect. Every sample is one in-process run of the closed loop (core.loop.simulation.run).

Writes DIR/samples/<key>.json as each sample finishes (key: hash of the resolved
parameters, so a rerun with the same DIR skips finished samples), DIR/results.parquet (one
row per finished sample), DIR/study.json (the resolved study, versions, machine, wall time)
and DIR/figures/ (analysis/study_figures.py).
Exit codes: 0 every sample ran (failed samples are recorded, not fatal), 2 invalid study
file, 1 other failure, 130 interrupted (finished results are on disk).
"""

from __future__ import annotations

import argparse
import difflib
import functools
import hashlib
import itertools
import json
import math
import os
import platform
import signal
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import yaml

from coil_deploy.app.progress import SampleProgress
from coil_deploy.contract.exit_codes import (EXIT_COMPLETED, EXIT_FAILURE, EXIT_INTERRUPTED,
                                             EXIT_INVALID)
from coil_deploy.core.params.views import params as view_of
from coil_deploy.core.params.table import (NODE_NAMES, SPEC_BY_NAME, ScenarioError, coerce,
                                           read_parameter_files, scenario_for_node,
                                           scenario_from_files)

SHARED = '/**'
DESIGNS = ('grid', 'lhs', 'sobol', 'random')
DISTRIBUTIONS = ('uniform', 'normal', 'lognormal')
# Scalar outputs a study may collect (names of results.parquet columns) and the trace.
SCALAR_OUTPUTS = ('outcome', 'break_reason', 'break_time', 'ticks', 'wall_time',
                  'simulated_time', 'f_e_final', 'f_e_final_err_pct', 'f_e_max_dev_pct',
                  'delta_w_max_abs', 'w_final', 'settling_time', 'stiffness')
TRACE_OUTPUT = 'delta_w_trace'
OUTPUTS = SCALAR_OUTPUTS + (TRACE_OUTPUT,)
TOP_KEYS = ('name', 'description', 'scenario', 'set', 'factors', 'design', 'samples', 'seed',
            'sensor_seed', 'outputs', 'trace_points', 'record_bag', 'figures')
FIGURE_KEYS = ('heatmap', 'envelope_by', 'sensitivity_outputs')


class StudyError(ValueError):
    """A study file that cannot be used; the message names the file and what is wrong."""


# -- study file ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Factor:
    """One study factor: where it goes (parameter, node views) and what values it takes.

    ``kind`` is 'grid' (``values``) or a distribution of ``DISTRIBUTIONS`` with its
    ``params`` and optional bounds ``low``/``high`` (the distribution is truncated to them).
    With ``relative`` the value multiplies the base scenario's value in each view.
    """

    name: str
    parameter: str
    nodes: tuple[str, ...]
    kind: str
    values: tuple = ()
    params: Mapping[str, float] = field(default_factory=dict)
    low: float | None = None
    high: float | None = None
    relative: bool = False

    @property
    def is_grid(self) -> bool:
        return self.kind == 'grid'

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map points of the unit interval to values (inverse CDF of the truncated law)."""
        from scipy import stats
        if self.kind == 'uniform':
            return self.low + u * (self.high - self.low)
        if self.kind == 'normal':
            law = stats.norm(self.params['mean'], self.params['std'])
        else:      # log-normal: ln(x) ~ N(ln(median), sigma^2)
            law = stats.lognorm(s=self.params['sigma'], scale=self.params['median'])
        lo = law.cdf(self.low) if self.low is not None else 0.0
        hi = law.cdf(self.high) if self.high is not None else 1.0
        return law.ppf(lo + u * (hi - lo))

    def describe(self) -> dict:
        out = {'name': self.name, 'parameter': self.parameter, 'nodes': list(self.nodes),
               'kind': self.kind, 'relative': self.relative}
        if self.is_grid:
            out['values'] = list(self.values)
        else:
            out.update(dict(self.params), low=self.low, high=self.high)
        return out


@dataclass(frozen=True)
class Study:
    """A validated study file."""

    path: Path
    name: str
    description: str
    scenario_files: tuple[Path, ...]
    fixed: Mapping[str, Mapping[str, Any]]
    factors: tuple[Factor, ...]
    design: str
    samples: int
    seed: int
    sensor_seed: str
    outputs: tuple[str, ...]
    trace_points: int
    record_bag: bool
    figures: Mapping[str, Any]
    base_files: Mapping[str, Mapping[str, Any]]       # the layered scenario files + set:
    warnings: tuple[str, ...] = ()

    def describe(self) -> dict:
        return {'name': self.name, 'description': self.description, 'file': str(self.path),
                'scenario': [str(p) for p in self.scenario_files],
                'scenario_sha256': {str(p): _sha256(p.read_bytes())
                                    for p in self.scenario_files},
                'set': {k: dict(v) for k, v in self.fixed.items()},
                'factors': [f.describe() for f in self.factors], 'design': self.design,
                'samples': self.samples, 'seed': self.seed, 'sensor_seed': self.sensor_seed,
                'outputs': list(self.outputs), 'trace_points': self.trace_points,
                'record_bag': self.record_bag, 'figures': dict(self.figures),
                'warnings': list(self.warnings)}


def load_study(path: str | Path) -> Study:
    """Read and check a study file; raise StudyError naming what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise StudyError(f'{path}: study file not found')
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark else ''
        raise StudyError(f'{path}: not valid YAML{where}') from None
    if not isinstance(doc, Mapping):
        raise StudyError(f'{path}: expected a mapping with keys ' + ', '.join(TOP_KEYS))
    where = str(path)
    _no_unknown(doc, TOP_KEYS, where, 'key')
    for key in ('scenario', 'factors'):
        if key not in doc:
            raise StudyError(f"{where}: missing '{key}'")
    files = doc['scenario']
    files = [files] if isinstance(files, str) else files
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise StudyError(f"{where}: 'scenario' must be a file name or a list of them")
    scenario_files = tuple(_find_file(path, f) for f in files)
    try:
        raw = read_parameter_files(scenario_files)
    except ScenarioError as exc:
        raise StudyError(f'{where}: scenario: {exc}') from None
    warnings: list[str] = []

    fixed: dict[str, dict[str, Any]] = {}
    sets = doc.get('set') or {}
    if not isinstance(sets, Mapping):
        raise StudyError(f"{where}: 'set' must map node names ('/**' for all) to "
                         '{parameter: value}')
    for node, params in sets.items():
        node = _node_name(node, f"{where}: set")
        if not isinstance(params, Mapping):
            raise StudyError(f"{where}: set: '{node}' must map parameter names to values")
        for name, value in _dotted(params).items():
            spec = _spec(name, f'{where}: set: {node}')
            _declared(spec, node, f'{where}: set')
            try:
                fixed.setdefault(node, {})[name] = coerce(spec, value, f'set: {node}')
            except ScenarioError as exc:
                raise StudyError(f'{where}: {exc}') from None
    base_files = {node: dict(vals) for node, vals in raw.items()}
    for node, vals in fixed.items():
        base_files.setdefault(node, {}).update(vals)
    try:
        base = _load(base_files)
    except ScenarioError as exc:
        raise StudyError(f'{where}: base scenario with set: is invalid: {exc}') from None

    factors_doc = doc['factors']
    if not isinstance(factors_doc, Mapping) or not factors_doc:
        raise StudyError(f"{where}: 'factors' must map factor names to their definitions")
    factors = tuple(_factor(str(name), body, base, base_files, where, warnings)
                    for name, body in factors_doc.items())
    targets = [(n, f.parameter) for f in factors for n in f.nodes]
    dup = {t for t in targets if targets.count(t) > 1}
    if dup:
        node, name = sorted(dup)[0]
        raise StudyError(f"{where}: two factors set parameter '{name}' of node '{node}'")

    grid_only = all(f.is_grid for f in factors)
    design = doc.get('design', 'grid' if grid_only else 'lhs')
    if design not in DESIGNS:
        raise StudyError(f"{where}: design '{design}' is unknown (known: "
                         + ', '.join(DESIGNS) + ')')
    if design == 'grid' and not grid_only:
        bad = next(f.name for f in factors if not f.is_grid)
        raise StudyError(f"{where}: design 'grid' needs values: lists, factor '{bad}' has a "
                         'distribution (use design lhs, sobol or random)')
    if design == 'sobol' and any(f.is_grid for f in factors):
        bad = next(f.name for f in factors if f.is_grid)
        raise StudyError(f"{where}: design 'sobol' (Saltelli) needs distributions, factor "
                         f"'{bad}' has values:")
    if design in ('lhs', 'random') and grid_only:
        raise StudyError(f"{where}: design '{design}' needs at least one factor with a "
                         'distribution')
    samples = _int(doc.get('samples', 0 if grid_only else None), 'samples', where,
                   low=0 if design == 'grid' else 1)
    if design == 'sobol' and samples & (samples - 1):
        warnings.append(f'samples = {samples} is not a power of 2: the Sobol sequence is '
                        'balanced only at powers of 2')
    seed = _int(doc.get('seed', 1), 'seed', where, low=0)
    sensor_seed = doc.get('sensor_seed', 'per_sample')
    if sensor_seed not in ('per_sample', 'fixed'):
        raise StudyError(f"{where}: sensor_seed '{sensor_seed}' must be per_sample (each "
                         'sample draws its own sensors.seed) or fixed (the scenario\'s)')
    outputs = doc.get('outputs', list(OUTPUTS))
    if not isinstance(outputs, list):
        raise StudyError(f"{where}: 'outputs' must be a list of: " + ', '.join(OUTPUTS))
    for name in outputs:
        if name not in OUTPUTS:
            raise StudyError(f"{where}: unknown output '{name}'" + _close(name, OUTPUTS)
                             + ' (known: ' + ', '.join(OUTPUTS) + ')')
    trace_points = _int(doc.get('trace_points', 200), 'trace_points', where, low=2)
    record_bag = doc.get('record_bag', False)
    if not isinstance(record_bag, bool):
        raise StudyError(f"{where}: 'record_bag' must be true or false")
    figures = dict(doc.get('figures') or {})
    _no_unknown(figures, FIGURE_KEYS, f'{where}: figures', 'key')
    names = [f.name for f in factors]
    for key in ('heatmap', 'envelope_by'):
        chosen = figures.get(key)
        chosen = [chosen] if isinstance(chosen, str) else (chosen or [])
        for name in chosen:
            if name not in names:
                raise StudyError(f"{where}: figures: {key} names '{name}', not a factor "
                                 '(factors: ' + ', '.join(names) + ')')
    if 'heatmap' in figures and len(figures['heatmap']) != 2:
        raise StudyError(f'{where}: figures: heatmap needs two factor names')
    return Study(path=path, name=str(doc.get('name', path.stem)),
                 description=str(doc.get('description', '')), scenario_files=scenario_files,
                 fixed=fixed, factors=factors, design=design, samples=samples, seed=seed,
                 sensor_seed=sensor_seed, outputs=tuple(outputs), trace_points=trace_points,
                 record_bag=record_bag, figures=figures, base_files=base_files,
                 warnings=tuple(warnings))


def _factor(name: str, body: Any, base, base_files, where: str, warnings: list) -> Factor:
    where = f"{where}: factor '{name}'"
    if not isinstance(body, Mapping):
        raise StudyError(f'{where}: expected a mapping with parameter, node and values or '
                         'distribution')
    _no_unknown(body, ('parameter', 'node', 'relative', 'values', 'distribution', 'low',
                       'high', 'mean', 'std', 'median', 'sigma'), where, 'key')
    if 'parameter' not in body:
        raise StudyError(f"{where}: missing 'parameter'")
    spec = _spec(body['parameter'], where)
    nodes = body.get('node', SHARED)
    nodes = [nodes] if isinstance(nodes, str) else nodes
    if not isinstance(nodes, list) or not nodes:
        raise StudyError(f"{where}: 'node' must be a node name, '/**' or a list of names")
    nodes = tuple(_node_name(n, where) for n in nodes)
    for node in nodes:
        _declared(spec, node, where)
    relative = body.get('relative', False)
    if not isinstance(relative, bool):
        raise StudyError(f"{where}: 'relative' must be true or false")
    numeric = spec.kind in ('double', 'int')
    if relative and not numeric:
        raise StudyError(f"{where}: relative needs a number parameter, '{spec.name}' is "
                         f'{spec.kind}')
    bases = {n: _base_value(base, n, spec.name) for n in nodes}
    for node in nodes:      # a shared value hidden by a node section never reaches that node
        if node == SHARED:
            hidden = [n for n in NODE_NAMES if n in spec.nodes
                      and spec.name in base_files.get(n, {})]
            if hidden:
                warnings.append(f"factor '{name}': '/**' {spec.name} is overridden by the "
                                'scenario in ' + ', '.join(hidden) + ' (those views keep '
                                'their own value)')
    if ('values' in body) == ('distribution' in body):
        raise StudyError(f"{where}: give either 'values' (grid) or 'distribution' ("
                         + ', '.join(DISTRIBUTIONS) + ')')
    if 'values' in body:
        values = body['values']
        if not isinstance(values, list) or not values:
            raise StudyError(f"{where}: 'values' must be a non-empty list")
        for value in values:        # each grid value must be valid in every view it goes to
            for node in nodes:
                _resolved(spec, value, relative, bases[node], f'{where}: {node}')
        return Factor(name, spec.name, nodes, 'grid', values=tuple(values), relative=relative)
    kind = body['distribution']
    if kind not in DISTRIBUTIONS:
        raise StudyError(f"{where}: distribution '{kind}' is unknown (known: "
                         + ', '.join(DISTRIBUTIONS) + ')')
    if not numeric:
        raise StudyError(f"{where}: a distribution needs a number parameter, '{spec.name}' "
                         f'is {spec.kind}')
    need = {'uniform': ('low', 'high'), 'normal': ('mean', 'std'),
            'lognormal': ('median', 'sigma')}[kind]
    extra = {'uniform': ('mean', 'std', 'median', 'sigma'), 'normal': ('median', 'sigma'),
             'lognormal': ('mean', 'std')}[kind]
    for key in need:
        if key not in body:
            raise StudyError(f"{where}: distribution {kind} needs '{key}'")
    for key in extra:
        if key in body:
            raise StudyError(f"{where}: '{key}' does not belong to distribution {kind} "
                             '(it takes ' + ', '.join(need) + ', and low/high bounds)')
    nums = {}
    for key in ('low', 'high', 'mean', 'std', 'median', 'sigma'):
        if key in body:
            v = body[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise StudyError(f"{where}: '{key}' = {v!r} is not a finite number")
            nums[key] = float(v)
    for key in ('std', 'sigma', 'median'):
        if key in nums and nums[key] <= 0:
            raise StudyError(f"{where}: '{key}' = {nums[key]:g} must be positive")
    low, high = nums.get('low'), nums.get('high')
    if low is not None and high is not None and low >= high:
        raise StudyError(f"{where}: low = {low:g} is not below high = {high:g}")
    if kind == 'lognormal' and low is not None and low < 0:
        raise StudyError(f"{where}: low = {low:g}: a log-normal value is positive")
    # Bounds beyond the parameter's range are allowed: such draws are recorded as failed
    # samples (the scenario check names them), which is itself a study result.
    for node in nodes:
        scale = bases[node] if relative else 1.0
        lo_v = None if low is None else low * scale
        hi_v = None if high is None else high * scale
        if relative and scale < 0:
            lo_v, hi_v = hi_v, lo_v
        out_lo = spec.low is not None and (lo_v is None or lo_v < spec.low)
        out_hi = spec.high is not None and (hi_v is None or hi_v > spec.high)
        if out_lo or out_hi:
            warnings.append(f"factor '{name}': draws for {node} {spec.name} may leave its "
                            f'range {spec.range_text()}; those samples are recorded as '
                            'failed')
    params = {k: nums[k] for k in need if k not in ('low', 'high')}
    return Factor(name, spec.name, nodes, kind, params=params, low=low, high=high,
                  relative=relative)


def _dotted(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested keys as dotted names, as in a parameter file (model: {k: v} is model.k)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_dotted(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


def _resolved(spec, value, relative: bool, base_value, where: str):
    """The value a view gets (relative: factor x base value), checked against the spec."""
    if relative:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise StudyError(f'{where}: relative value {value!r} is not a number')
        value = value * base_value
        if spec.kind == 'int':
            value = int(round(value))
    try:
        return coerce(spec, value, where)
    except ScenarioError as exc:
        raise StudyError(str(exc)) from None


def _base_value(base, node: str, name: str):
    view = base.values if node == SHARED else scenario_for_node(base, node)
    return view[name]


def _spec(name: Any, where: str):
    spec = SPEC_BY_NAME.get(name) if isinstance(name, str) else None
    if spec is None:
        raise StudyError(f"{where}: unknown parameter '{name}'"
                         + _close(str(name), SPEC_BY_NAME))
    return spec


def _declared(spec, node: str, where: str) -> None:
    if node != SHARED and node not in spec.nodes:
        raise StudyError(f"{where}: node '{node}' does not declare parameter '{spec.name}' "
                         '(declared by: ' + ', '.join(spec.nodes) + ')')


def _node_name(node: Any, where: str) -> str:
    node = str(node)
    key = node if node == SHARED else node.lstrip('/')
    if key != SHARED and key not in NODE_NAMES:
        raise StudyError(f"{where}: unknown node '{node}'" + _close(key, NODE_NAMES)
                         + " (known: '/**', " + ', '.join(NODE_NAMES) + ')')
    return key


def _no_unknown(doc: Mapping, known: Sequence[str], where: str, what: str) -> None:
    for key in doc:
        if key not in known:
            raise StudyError(f"{where}: unknown {what} '{key}'" + _close(str(key), known)
                             + ' (known: ' + ', '.join(known) + ')')


def _close(name: str, choices: Iterable[str]) -> str:
    match = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean '{match[0]}'?)" if match else ''


def _int(value: Any, key: str, where: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise StudyError(f"{where}: '{key}' = {value!r} must be an integer >= {low}")
    return value


def _find_file(study_path: Path, name: str) -> Path:
    """A scenario file named relative to the study file, else to the working directory."""
    for cand in (study_path.parent / name, Path(name)):
        if cand.is_file():
            return cand.resolve()
    raise StudyError(f"{study_path}: scenario file '{name}' not found (looked in "
                     f'{study_path.parent}/ and {Path.cwd()}/)')


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# -- design and samples ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Sample:
    """One run of a study: its factor values, seed, and resolved per-node parameters."""

    index: int
    factors: Mapping[str, Any]
    seed: int
    overrides: Mapping[str, Mapping[str, Any]]        # node -> {parameter: value} set here
    files: Mapping[str, Mapping[str, Any]]            # the whole layered parameter set
    key: str


def design_points(study: Study) -> list[dict[str, Any]]:
    """Factor values of every sample, in design order (Sobol: Saltelli blocks of D + 2)."""
    grid = [f for f in study.factors if f.is_grid]
    dist = [f for f in study.factors if not f.is_grid]
    cells = [dict(zip([f.name for f in grid], combo))
             for combo in itertools.product(*[f.values for f in grid])] or [{}]
    if not dist:
        return cells
    unit = unit_design(study.design, len(dist), study.samples, study.seed)
    columns = [f.from_unit(unit[:, j]) for j, f in enumerate(dist)]
    draws = []
    for i in range(unit.shape[0]):
        row = {}
        for f, col in zip(dist, columns):
            value = float(col[i])
            row[f.name] = int(round(value)) if SPEC_BY_NAME[f.parameter].kind == 'int' \
                and not f.relative else value
        draws.append(row)
    return [{**cell, **draw} for cell in cells for draw in draws]


def unit_design(design: str, d: int, n: int, seed: int) -> np.ndarray:
    """Points in [0, 1)^d: LHS (n), plain random (n), or Saltelli's A, AB_i, B (n (d + 2)).

    The Saltelli layout (rows A_j, AB_1j .. AB_dj, B_j for each j) is the one SALib's
    sobol.analyze reads with calc_second_order=False; A and B are the two halves of a
    scrambled 2d-dimensional Sobol sequence."""
    from scipy.stats import qmc
    if design == 'lhs':
        return qmc.LatinHypercube(d, seed=np.random.default_rng(seed)).random(n)
    if design == 'random':
        return np.random.default_rng(seed).random((n, d))
    base = qmc.Sobol(2 * d, scramble=True, seed=np.random.default_rng(seed)).random(n)
    a, b = base[:, :d], base[:, d:]
    rows = []
    for j in range(n):
        rows.append(a[j])
        for i in range(d):
            ab = a[j].copy()
            ab[i] = b[j, i]
            rows.append(ab)
        rows.append(b[j])
    return np.array(rows)


def build_samples(study: Study) -> list[Sample]:
    """Every sample of the study, resolved (per-node values) and keyed."""
    base = _load(study.base_files)
    bases = {(f.name, n): _base_value(base, n, f.parameter) for f in study.factors
             for n in f.nodes}
    out = []
    for index, point in enumerate(design_points(study)):
        seed = int(np.random.SeedSequence([study.seed, index]).generate_state(1)[0]
                   % (2**31 - 1))
        overrides: dict[str, dict[str, Any]] = {}
        for f in study.factors:
            value = point[f.name]
            for node in f.nodes:
                v = value
                if f.relative:
                    v = value * bases[(f.name, node)]
                    if SPEC_BY_NAME[f.parameter].kind == 'int':
                        v = int(round(v))
                overrides.setdefault(node, {})[f.parameter] = v
        if study.sensor_seed == 'per_sample':
            overrides.setdefault('plant_simulator', {}).setdefault('sensors.seed', seed)
        files = {node: dict(vals) for node, vals in study.base_files.items()}
        for node, vals in overrides.items():
            files.setdefault(node, {}).update(vals)
        key = _sha256(json.dumps(files, sort_keys=True).encode())[:20]
        out.append(Sample(index, point, seed, overrides, files, key))
    return out


def _load(files: Mapping[str, Mapping[str, Any]], source: str = 'study sample'):
    """load_scenario on a parameter set (the same layering and checks, without the YAML
    round trip: 25 ms a sample, a quarter of a compiled 25 s run)."""
    return scenario_from_files({node: dict(vals) for node, vals in files.items()}, (source,))


# -- one sample (runs on a Dask worker) ------------------------------------------------------------


@functools.lru_cache(maxsize=1)
@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 (16 hex) of the package's source (.py, .c, .h): which code computed a sample.
    The sample key hashes only the parameters, so a resume after a code change would
    otherwise mix results of two versions without a word. Once per process (8 ms: a
    tenth of a compiled sample): the code a process runs is the code it imported."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob('*')):
        if path.suffix in ('.py', '.c', '.h') and '__pycache__' not in path.parts:
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]



def run_sample(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one sample in this process; return its record (never raises on a bad sample).

    ``task``: key, files (the sample's parameter set: Sample.files), trace_points,
    bag_dir (None: no bag)."""
    record: dict[str, Any] = {'key': task['key'], 'status': 'ok', 'error': None,
                              'error_type': None, 'host': socket.gethostname(),
                              'pid': os.getpid(), 'code': code_fingerprint()}
    t0 = time.perf_counter()
    try:
        record.update(_simulate(task))
    except ScenarioError as exc:
        record.update(status='failed', error=str(exc), error_type='ScenarioError')
    except Exception as exc:      # noqa: BLE001 - a failing sample is a result, not a crash
        record.update(status='failed', error=f'{type(exc).__name__}: {exc}',
                      error_type=type(exc).__name__,
                      traceback=traceback.format_exc(limit=8))
    record['sample_wall_time'] = time.perf_counter() - t0
    return record


def _simulate(task: Mapping[str, Any]) -> dict[str, Any]:
    from coil_deploy.analysis.metrics import summarise
    from coil_deploy.core.growth.source import growth_profiles, profile_for_node
    from coil_deploy.core.loop.simulation import run
    scenario = _load(task['files'], f"study sample {task['key']}")
    v = scenario.values
    p = view_of(v)
    estimator_profile, plant_profile = growth_profiles(scenario)
    base_profile = profile_for_node(scenario_for_node(scenario, 'base_controller'),
                                    'base_controller')
    bag = sink = None
    if task.get('bag_dir'):
        from coil_deploy.bag.writer import BagWriter, SimulationSink
        bag = BagWriter(Path(task['bag_dir']))
        sink = SimulationSink(bag, p.sim.time_step, p.model.base_angle)
    try:
        outcome = run(scenario, sink, growth_profile=estimator_profile,
                      plant_profile=plant_profile, base_profile=base_profile)
    finally:
        if bag is not None:
            bag.close()
    tr = outcome.trace
    s = summarise(scenario=p.scenario.name, mode='study', completed=outcome.completed,
                  break_time=outcome.break_time, break_reason=outcome.break_reason, t=tr.t,
                  f_e=tr.f_e, w=tr.w, delta_w=tr.delta_w, wdot=tr.wdot, f_star=p.force.target,
                  f_max=p.force.max, base_start=p.base.start_time,
                  wall_time=outcome.wall_time)
    force = s.get('force', {})
    f_star = p.force.target
    f_final = force.get('final_N')
    plant = scenario_for_node(scenario, 'plant_simulator')
    ctrl = scenario_for_node(scenario, 'joint_controller')

    def series(view):       # k_e k_c / (k_e + k_c): the stiffness the contact force sees
        ke, kc = view['model.wall_stiffness'], view['model.coil_stiffness']
        return ke * kc / (ke + kc)

    out = {'outcome': s['outcome'], 'break_reason': outcome.break_reason or None,
           'break_time': outcome.break_time, 'ticks': outcome.ticks,
           'wall_time': outcome.wall_time, 'simulated_time': s['simulated_time_s'],
           'f_e_final': f_final,
           'f_e_final_err_pct': None if f_final is None else
           100.0 * (f_final - f_star) / abs(f_star),
           'f_e_max_dev_pct': force.get('max_deviation_after_start_pct'),
           'delta_w_max_abs': (s.get('delta_w') or {}).get('max_abs_after_start_m'),
           'w_final': s.get('w_final_m'),
           'settling_time': force.get('settling_time_2pct_s'),
           'plant_k_e': plant['model.wall_stiffness'],
           'plant_k_c': plant['model.coil_stiffness'],
           'controller_k_e': ctrl['model.wall_stiffness'],
           'controller_k_c': ctrl['model.coil_stiffness'],
           'stiffness_ratio': series(plant) / series(ctrl)}
    n = int(task.get('trace_points') or 0)
    if n and len(tr.t):
        # Decimated onto n instants over [0, T] (T: the scenario duration) so that every
        # sample of a study shares the time axis; instants after a break stay empty.
        t = np.asarray(tr.t, float)
        dw = np.asarray(tr.delta_w, float)
        grid = np.linspace(0.0, p.scenario.duration, n)
        idx = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
        vals = np.where(grid <= t[-1] + 1e-12, dw[idx], np.nan)
        out['trace_t'] = grid.tolist()
        out['trace_delta_w'] = [None if not math.isfinite(x) else float(x) for x in vals]
    return out


# -- running ---------------------------------------------------------------------------------------


def run_study(study: Study, out: Path, scheduler: str | None = None,
              workers: int | None = None, client=None, retry_failed: bool = False,
              rerun_stale: bool = False, figures: bool = True,
              stream=sys.stderr) -> dict[str, Any]:
    """Run the samples of ``study`` not yet in ``out``; write results, study.json, figures.

    ``client``: an existing dask.distributed Client (else one is made: ``scheduler`` address
    or a LocalCluster of ``workers`` processes). Returns counts: total, ran, skipped,
    failed, interrupted."""
    t_start = time.time()
    out = Path(out)
    sample_dir = out / 'samples'
    sample_dir.mkdir(parents=True, exist_ok=True)
    samples = build_samples(study)
    unique: dict[str, Sample] = {}
    for s in samples:
        unique.setdefault(s.key, s)
    todo = []
    stale = 0
    code = code_fingerprint()
    for key, s in unique.items():
        rec = _read_record(sample_dir / f'{key}.json')
        old_code = rec is not None and rec.get('code') != code
        stale += old_code and not rerun_stale
        if rec is None or (retry_failed and rec.get('status') != 'ok') or \
                (rerun_stale and old_code):
            todo.append(s)
    for w in study.warnings:
        print(f'warning: {w}', file=stream)
    if stale:
        print(f'warning: {stale} finished samples in {sample_dir} were computed by other '
              f'coil_deploy source (now {code}); they are kept (--rerun-stale reruns them)',
              file=stream)
    print(f'study {study.name}: {len(samples)} samples ({study.design}), '
          f'{len(unique) - len(todo)} already in {sample_dir}, {len(todo)} to run',
          file=stream, flush=True)
    stats = {'total': len(samples), 'unique': len(unique), 'ran': 0,
             'skipped': len(unique) - len(todo), 'stale_kept': stale, 'failed': 0,
             'interrupted': False, 'code': code}
    engine: dict[str, Any] = {}
    cluster = None
    own_client = client is None
    t_run = time.perf_counter()
    try:
        if todo:
            if own_client:
                client, cluster = _client(scheduler, workers)
            engine = _engine(client, scheduler)
            print(f"engine: {engine['scheduler']} ({engine['workers']} workers)", file=stream,
                  flush=True)
            _execute(client, study, out, todo, stream, stats,
                     threads=max(1, engine.get('threads') or engine.get('workers') or 1))
    except KeyboardInterrupt:
        stats['interrupted'] = True
        print('\ninterrupted: every finished sample is in ' f'{sample_dir}/', file=stream)
    finally:
        stats['run_wall_time_s'] = time.perf_counter() - t_run
        if own_client and client is not None:
            _shutdown(client, cluster)
        frame = merge_results(study, out, samples)
        stats['failed_total'] = int((frame['status'] != 'ok').sum()) if len(frame) else 0
        stats['wall_time_s'] = time.time() - t_start
        write_study_json(study, out, samples, stats, engine)
        print(f'results: {len(frame)} of {len(samples)} samples in {out}/results.parquet',
              file=stream, flush=True)
    if figures and len(frame):
        from coil_deploy.analysis.study_figures import write_figures
        for path in write_figures(out):
            print(f'figure: {path}', file=stream)
    return stats


TASK_TARGET_S = 0.25       # a Dask task's wall time _execute aims at (samples per task)
MAX_BATCH = 32             # samples per task at most
IN_FLIGHT_PER_THREAD = 2   # tasks queued per worker thread (one running, one waiting)
LOST_RETRIES = 2           # reruns, one per task, of a sample whose task was lost


def run_samples(tasks: Sequence[Mapping[str, Any]]) -> list[tuple[dict[str, Any], str]]:
    """run_sample for each task in turn, on one worker (one Dask task of several samples:
    Dask's cost per task, some ms of scheduler, client and worker time, is then paid once
    for all of them). Each record comes back with its JSON text, encoded here: the client,
    which writes the records, then has no per-sample work but the write (encoding was 2
    ms a record there, a tenth of a short compiled sample, on the cores the workers use)."""
    out = []
    for task in tasks:
        rec = run_sample(task)
        head = {k: rec.get(k) for k in ('key', 'status', 'sample_wall_time')}
        out.append((head, json.dumps(rec, default=_jsonable)))
    return out


def batch_size(sample_times: Sequence[float], left: int, threads: int) -> int:
    """Samples for the next task: as many as fill TASK_TARGET_S at the mean sample time
    seen so far (one while none is known), and never so many that a thread would be left
    without work at the end (at most left / (2 threads))."""
    if not sample_times:
        return 1
    mean = sum(sample_times) / len(sample_times)
    fill = int(TASK_TARGET_S / mean) if mean > 0.0 else MAX_BATCH
    return max(1, min(fill, MAX_BATCH, left // max(1, threads)))


def _execute(client, study: Study, out: Path, todo: Sequence[Sample], stream,
             stats: dict, threads: int = 1) -> None:
    """Run ``todo``; write each record as it arrives; count into ``stats`` (in place, so
    the counts survive an interrupt).

    A few tasks per worker thread are in flight at a time; each takes as many samples as
    fill TASK_TARGET_S (batch_size, from the samples' own times: one sample per task until
    the first come back). A task lost as a whole (its worker died, or Dask gave up on it)
    has its samples run again one per task, one task per thread meanwhile (none queued
    behind a sample that may kill its worker); a sample lost again reruns alone in the
    cluster, up to LOST_RETRIES times. Only a sample that kills its worker every time is
    recorded as failed."""
    from dask.distributed import as_completed
    progress = SampleProgress(len(todo), stream)
    queue = list(todo)
    queue.reverse()                          # pop() takes the samples in order
    alone: list[Sample] = []                 # to run one per task (after a lost task)
    lost: dict[str, int] = {}                # sample key -> tasks of it lost
    futures: dict = {}
    sample_times: list[float] = []
    serial = itertools.count()

    def task_of(s: Sample) -> dict:
        bag_dir = str((out / 'bags' / s.key).resolve()) if study.record_bag else None
        if bag_dir and Path(bag_dir).exists():      # a half-written bag of an interrupted run
            import shutil
            shutil.rmtree(bag_dir)
        return {'key': s.key, 'files': s.files,
                'trace_points': study.trace_points if TRACE_OUTPUT in study.outputs else 0,
                'bag_dir': bag_dir}

    def suspect(batch: Sequence[Sample]) -> bool:
        """A sample alone in a task that was lost before: it runs alone in the cluster
        (a worker that dies then takes no other sample with it)."""
        return len(batch) == 1 and lost.get(batch[0].key, 0) > 0

    def submit() -> None:
        while alone or queue:
            if any(suspect(b) for b in futures.values()):
                return
            if alone:
                if suspect(alone[-1:]) and futures:
                    return
                limit = threads              # rerun: one task per thread, none queued
            else:                            # one a thread until a sample time is known
                limit = IN_FLIGHT_PER_THREAD * threads if sample_times else threads
            if len(futures) >= limit:
                return
            if alone:
                batch = [alone.pop()]
            else:
                n = batch_size(sample_times, len(queue), threads)
                batch = [queue.pop() for _ in range(min(n, len(queue)))]
            # a key of its own per submission: Dask answers a key it still holds (a lost
            # task's, rerun) with that task's old result
            fut = client.submit(run_samples, [task_of(s) for s in batch],
                                key=f'coil-samples-{batch[0].key}-{len(batch)}-{next(serial)}',
                                pure=False)
            futures[fut] = batch
            done.add(fut)

    done = as_completed([], with_results=True, raise_errors=False)
    received: list[tuple[dict, str]] = []   # records taken from Dask, not yet on disk
    written: dict[str, bool] = {}           # key -> the sample failed (each written once)

    def keep(rec: dict, text: str) -> None:
        _write_text(out / 'samples' / f"{rec['key']}.json", text)
        if rec['key'] not in written:
            written[rec['key']] = rec['status'] != 'ok'
            progress.update(rec['status'] != 'ok')
            if rec.get('sample_wall_time') is not None:
                sample_times.append(rec['sample_wall_time'])

    try:
        submit()
        for fut, result in done:
            batch = futures.pop(fut)
            if fut.status == 'finished':
                received.extend(result)
            elif len(batch) > 1 or lost.get(batch[0].key, 0) < LOST_RETRIES:
                for s in batch:              # lost (a worker died): again, one per task
                    lost[s.key] = lost.get(s.key, 0) + (len(batch) == 1)
                alone.extend(reversed(batch))
                stats['resubmitted'] = stats.get('resubmitted', 0) + len(batch)
            else:                            # the worker died in this sample, again
                exc = result[1] if isinstance(result, tuple) else result
                rec = {'key': batch[0].key, 'status': 'failed',
                       'error_type': type(exc).__name__,
                       'error': f'{type(exc).__name__}: {exc}'}
                received.append((rec, json.dumps(rec)))
            while received:
                keep(*received[0])
                received.pop(0)
            submit()
    except KeyboardInterrupt:
        # what had arrived is written before the interrupt goes on: a signal in the middle
        # of a write leaves neither a .tmp file nor a finished sample unrecorded
        client.cancel(list(futures))
        for rec, text in received:
            keep(rec, text)
        progress.close()
        raise
    finally:
        stats['ran'] += len(written)
        stats['failed'] += sum(written.values())


def _client(scheduler: str | None, workers: int | None):
    from dask.distributed import Client
    if scheduler:
        return Client(scheduler, timeout='30s'), None
    cluster = local_cluster(workers or os.cpu_count() or 1)
    return Client(cluster), cluster


def local_cluster(n_workers: int, silence_logs: int | None = None):
    """The embedded engine: one single-threaded worker process per core, on loopback only,
    no dashboard (the scheduler's plain HTTP routes go to a free loopback port, not 8787)."""
    import logging
    from dask.distributed import LocalCluster
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                        host='127.0.0.1', dashboard_address=None,
                        scheduler_kwargs={'dashboard_address': '127.0.0.1:0'},
                        silence_logs=logging.ERROR if silence_logs is None else silence_logs)


def _engine(client, scheduler: str | None) -> dict:
    info = client.scheduler_info()
    return {'scheduler': scheduler or f"LocalCluster {info.get('address', '')}",
            'workers': len(info.get('workers', {})),
            'threads': sum(w.get('nthreads', 0) for w in info.get('workers', {}).values())}


def _shutdown(client, cluster) -> None:
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception:      # noqa: BLE001 - shutting down after an interrupt may race
        pass


def _write_record(path: Path, record: Mapping[str, Any]) -> None:
    """Atomically (rename) so an interrupt never leaves half a record."""
    _write_text(path, json.dumps(record, default=_jsonable))


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix('.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)


def _read_record(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _jsonable(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f'not JSON serialisable: {type(value)}')


# -- results ---------------------------------------------------------------------------------------


def merge_results(study: Study, out: Path, samples: Sequence[Sample]):
    """DIR/results.parquet from the finished sample records, in design order."""
    import pandas as pd
    rows = []
    keep = set(study.outputs)
    for s in samples:
        rec = _read_record(out / 'samples' / f'{s.key}.json')
        if rec is None:
            continue
        row: dict[str, Any] = {'sample': s.index, 'key': s.key, 'seed': s.seed}
        for f in study.factors:
            v = s.factors[f.name]
            row[f.name] = json.dumps(v) if isinstance(v, list) else v
        row['status'] = rec.get('status')
        row['error'] = rec.get('error')
        row['code'] = rec.get('code')
        for name in SCALAR_OUTPUTS:
            if name == 'stiffness':
                if name in keep:
                    for col in ('plant_k_e', 'plant_k_c', 'controller_k_e', 'controller_k_c',
                                'stiffness_ratio'):
                        row[col] = rec.get(col)
            elif name in keep:
                row[name] = rec.get(name)
        if TRACE_OUTPUT in keep:
            row['trace_t'] = rec.get('trace_t')
            row['trace_delta_w'] = [math.nan if x is None else x
                                    for x in rec.get('trace_delta_w') or []] or None
        row['overrides'] = json.dumps(s.overrides, sort_keys=True)
        rows.append(row)
    frame = pd.DataFrame(rows)
    if len(frame):
        for col in ('break_time', 'f_e_final', 'f_e_final_err_pct', 'f_e_max_dev_pct',
                    'delta_w_max_abs', 'w_final', 'settling_time', 'wall_time',
                    'simulated_time'):
            if col in frame:
                frame[col] = pd.to_numeric(frame[col], errors='coerce').astype(float)
    tmp = out / 'results.parquet.tmp'
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, out / 'results.parquet')
    return frame


def write_study_json(study: Study, out: Path, samples: Sequence[Sample], stats: Mapping,
                     engine: Mapping) -> None:
    doc = {'study': study.describe(),
           'design': {'kind': study.design, 'samples': len(samples),
                      'base_samples': study.samples if study.design == 'sobol' else None,
                      'distribution_factors': [f.name for f in study.factors
                                               if not f.is_grid]},
           'stats': dict(stats), 'engine': dict(engine), 'versions': _versions(),
           'machine': {'hostname': socket.gethostname(), 'platform': platform.platform(),
                       'python': platform.python_version(), 'cpus': os.cpu_count()},
           'date': time.strftime('%Y-%m-%d %H:%M:%S')}
    _write_record(out / 'study.json', doc)


@functools.lru_cache(maxsize=1)
def _versions() -> dict:
    from importlib import metadata
    out = {}
    for pkg in ('coil_deploy', 'numpy', 'scipy', 'dask', 'distributed', 'pandas', 'pyarrow',
                'SALib', 'matplotlib', 'shapely'):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


# -- command line ----------------------------------------------------------------------------------


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='python -m coil_deploy.study', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('study', help='study file (YAML)')
    ap.add_argument('--out', required=True, help='output directory (rerun it to resume)')
    ap.add_argument('--scheduler', help='address of a running Dask scheduler, e.g. '
                    'tcp://host:8786 (default: a LocalCluster on this machine)')
    ap.add_argument('--workers', type=int, help='LocalCluster worker processes (default: '
                    'one per core)')
    ap.add_argument('--retry-failed', action='store_true', help='rerun samples recorded as '
                    'failed (by default a rerun skips every finished sample)')
    ap.add_argument('--rerun-stale', action='store_true', help='rerun finished samples that '
                    'other coil_deploy source computed (by default they are kept, with a '
                    'warning)')
    ap.add_argument('--no-figures', action='store_true', help='write no figures')
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print(f'error: --workers {args.workers}: need at least 1', file=sys.stderr)
        return EXIT_INVALID
    try:
        study = load_study(args.study)
        build_samples(study)          # every resolved sample is well formed before any runs
    except (StudyError, ScenarioError) as exc:
        print(f'error: invalid study: {exc}', file=sys.stderr)
        return EXIT_INVALID
    def stop(signum, frame):      # SIGTERM (a batch system's stop) as Ctrl-C: keep results
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, stop)
    try:
        stats = run_study(study, Path(args.out), args.scheduler, args.workers,
                          retry_failed=args.retry_failed, rerun_stale=args.rerun_stale,
                          figures=not args.no_figures)
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:        # e.g. no scheduler at --scheduler
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_FAILURE
    print(f"{study.name}: ran {stats['ran']}, skipped {stats['skipped']} already finished, "
          f"{stats['failed_total']} failed in all; wall time {stats['wall_time_s']:.1f} s")
    return EXIT_INTERRUPTED if stats['interrupted'] else EXIT_COMPLETED


if __name__ == '__main__':
    sys.exit(main())
