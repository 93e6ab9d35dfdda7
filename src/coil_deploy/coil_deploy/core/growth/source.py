"""Where the coil's growth ratio sin(phi) comes from, for the estimator and the plant.

``growth.source: constant`` needs nothing (Table 4-1): :func:`profile_for_node` returns None
and :func:`coil_deploy.core.growth.rate.growth_from_values` uses ``growth.rate_ratio``.
``geometric`` builds the Algorithm 2 profile of the aneurysm mesh (thesis App. A-1, issue 7)
from the node's own parameter view, so the plant may use another mesh than the estimator
(model mismatch: override ``growth.*`` in the ``plant_simulator`` section).

What a node gets is a :class:`GrowthRatio`: ``ratio(s)`` = sin(phi) of the coil being injected
at injected length ``s`` (what :class:`~coil_deploy.core.growth.rate.CoilGrowth` calls), and
``max_ratio``, the largest sin(phi) of the profile, which
:func:`max_growth_rate` turns into max r_t for beta* (Eq. 4-34).

Parameters (core.params.SPECS, nodes growth_estimator, plant_simulator, base_controller)
----------------------------------------------------------------------------------------
``growth.mesh`` (conical_sac | dome | cylinder | file), ``growth.mesh_file``,
``growth.mesh_file_scale``, ``growth.mesh_resolution``, ``growth.mesh_neck_radius``,
``growth.mesh_dome_radius``, ``growth.mesh_dome_height``, ``growth.mesh_length`` and the
Algorithm 2 inputs ``growth.geometric.{delta_theta, segment_length, segments, d_col, w_col,
i_max, alpha, n_prev}``. Every mesh shares the sac axis of the scenario's C_wall
(``model.wall_polygon``: neck midpoint towards dome midpoint, in the bending plane z = 0);
a file is read in the world frame (times ``growth.mesh_file_scale``), relative paths from
the working directory. Generated meshes:

* conical_sac: :func:`~coil_deploy.core.growth.aneurysm_mesh.conical_sac` of C_wall (its z = 0
  section is C_wall; the four-point trapezoid is required);
* cylinder: radius ``mesh_neck_radius``, length ``mesh_length`` (the neck continued to the
  dome: a sac narrower than C_wall at the dome, for model-mismatch studies);
* dome: :func:`~coil_deploy.core.growth.aneurysm_mesh.dome_on_neck_sac` with neck radius
  ``mesh_neck_radius``, dome semi-axes ``mesh_dome_radius`` / ``mesh_dome_height`` and the
  neck length that makes the whole sac ``mesh_length`` long.

Start point and direction
-------------------------
As :func:`~coil_deploy.core.growth.geometric.conical_sac_profile`: the coil starts at the dome
end, in the bending plane on the dome-right side, 3 d_col from the dome and from the side
wall, heading normal to the bending plane, and grows towards the neck. For a mesh whose dome
end is a flat cap (conical_sac, cylinder, a file of either) that function is used as is, so
the numbers equal the tested reference. For a rounded dome end (dome, most files) the point
is 3 d_col below the dome end on the axis, moved along the dome-right direction to 3 d_col
inside the wall (radial wall distance found by bisection on the winding number).

Injected length beyond the profile
----------------------------------
The profile covers ``segments x segment_length`` of injected coil. A scenario whose schedule
injects more, ``operator.injection_rate x (min(operator.injection_stop, scenario.duration) -
operator.injection_start)``, is refused when the profile is built (ScenarioError naming those
parameters and growth.geometric.segments / segment_length): the prediction would be made up.
What the schedule cannot foresee (a live operator console, the wall-clock integration of
realtime mode, float rounding) is clamped: beyond the end, sin(phi) holds its last value and a
warning is logged once per profile (logger ``coil_deploy.core.growth.source``).

Determinism and cost
--------------------
Algorithm 2 takes about 10-40 ms; a profile is built once per process and parameter set
(``functools.lru_cache`` keyed by every value it depends on, a mesh file by its SHA-256),
so the plant and the estimator of an in-process run share one object. In the node graph each
node builds its own from the same parameters; the computation is deterministic (no random
numbers, no threads, fixed evaluation order), so they get identical numbers.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from coil_deploy.core.params.table import Scenario, ScenarioError, scenario_for_node
from coil_deploy.core.params.views import params

__all__ = ['GEOMETRIC_PARAMETERS', 'GrowthRatio', 'growth_profiles', 'profile_for_node',
           'profile_for_scenario', 'scheduled_injection_length']

log = logging.getLogger(__name__)

#: Values the geometric profile depends on (besides the mesh file's contents).
GEOMETRIC_PARAMETERS = (
    'model.wall_polygon',
    'growth.mesh', 'growth.mesh_file', 'growth.mesh_file_scale', 'growth.mesh_resolution',
    'growth.mesh_neck_radius', 'growth.mesh_dome_radius', 'growth.mesh_dome_height',
    'growth.mesh_length',
    'growth.geometric.delta_theta', 'growth.geometric.segment_length',
    'growth.geometric.segments', 'growth.geometric.d_col', 'growth.geometric.w_col',
    'growth.geometric.i_max', 'growth.geometric.alpha', 'growth.geometric.n_prev',
)

# Relative slack on lengths compared with the profile's n_coil Delta_l (float rounding of
# the schedule's and the integrator's sums).
_LENGTH_SLACK = 1e-9
# A position within this fraction of a segment below a segment boundary counts as the next
# segment (see GrowthRatio.__call__).
_BOUNDARY_SLACK = 1e-9


class GrowthRatio:
    """sin(phi) of a geometric profile as a function of the injected length (Eq. A-5).

    ``ratio(s)`` is the sin(phi) of the segment being injected at ``s``: segment k (0-based)
    covers ``[k Delta_l, (k + 1) Delta_l)``. That is the rate
    :class:`~coil_deploy.core.growth.rate.CoilGrowth` needs when it holds r_t = ratio(s) tau_in over
    the next interval from ``s`` on, so its t_c equals t_c(0) + profile.helix_length(s)
    exactly whenever the intervals end on segment boundaries (and to within one interval's
    growth per boundary otherwise). (The profile's own ``growth_rate_per_injected_length``
    assigns a boundary to the segment that ends there; the two differ only at boundaries.)

    Attributes
    ----------
    profile : GeometricGrowthProfile
        The Algorithm 2 result with its mesh (for figures).
    max_ratio : float
        Largest sin(phi) over the profile (r_t / tau_in), for beta* (Eq. 4-34).
    coil_length : float
        Injected length the profile covers, n_coil Delta_l (m).
    description : str
        The mesh and the Algorithm 2 inputs, for logs and reports.
    """

    def __init__(self, profile, description: str = '') -> None:
        self.profile = profile
        self.description = description
        sin_phi = profile.sin_phi
        self._sin_phi = [float(x) for x in sin_phi]
        self._n = len(self._sin_phi)
        self._delta_l = float(profile.trajectory.delta_l)
        self.coil_length = float(profile.coil_length)
        self.max_ratio = float(np.max(sin_phi))
        self._warned = False

    def __call__(self, s: float) -> float:
        """sin(phi) at injected length ``s`` (m); the last value beyond the coil's end."""
        s = float(s)
        if not math.isfinite(s):
            raise ValueError(f'injected length s = {s} m is not finite')
        if s > self.coil_length * (1.0 + _LENGTH_SLACK) and not self._warned:
            self._warned = True
            log.warning('injected length %.6g m exceeds the %.6g m the geometric growth '
                        'profile covers (growth.geometric.segments x segment_length): '
                        'r_t / tau_in holds its last value %.6g from here on (%s)', s,
                        self.coil_length, self._sin_phi[-1], self.description)
        index = math.floor(s / self._delta_l + _BOUNDARY_SLACK)
        return self._sin_phi[min(max(index, 0), self._n - 1)]

    def helix_length(self, s):
        """t_c(s) - t_c(0) (m) of the profile, clamped to the covered length."""
        return self.profile.helix_length(np.clip(s, 0.0, self.coil_length))

    def __repr__(self) -> str:
        return (f'GrowthRatio({self.description}, coil_length={self.coil_length:.6g} m, '
                f'max_ratio={self.max_ratio:.6g})')


def scheduled_injection_length(values: Mapping[str, Any]) -> float:
    """Coil length (m) the operator's schedule injects before the scenario ends."""
    p = params(values)
    injecting = (min(p.operator.injection_stop, p.scenario.duration)
                 - p.operator.injection_start)
    return p.operator.injection_rate * max(0.0, injecting)


def profile_for_node(values: Mapping[str, Any], node: str) -> GrowthRatio | None:
    """sin(phi)(s) for one node's validated values; None where the growth is constant.

    Raises
    ------
    ScenarioError
        Naming the node and the parameter: a schedule that injects more coil than the profile
        covers, a missing or unreadable mesh file, a mesh that is not closed, dimensions that
        give no mesh, a start point outside the mesh, a coil that gets stuck (i_max) or whose
        winding angle reaches pi/2 (alpha).
    """
    if params(values).growth.source != 'geometric':
        return None
    _check_coverage(values, node)
    key = _profile_key(values, node)
    try:
        return _build_profile(key)
    except _ProfileError as exc:
        raise ScenarioError(f'{node}: {exc}') from None


def profile_for_scenario(scenario: Scenario, node: str) -> GrowthRatio | None:
    """:func:`profile_for_node` on ``node``'s view of a loaded scenario."""
    return profile_for_node(scenario_for_node(scenario, node), node)


def growth_profiles(scenario: Scenario) -> tuple[Callable[[float], float] | None,
                                                 Callable[[float], float] | None]:
    """(estimator profile, plant profile); None where the growth is constant."""
    return (profile_for_scenario(scenario, 'growth_estimator'),
            profile_for_scenario(scenario, 'plant_simulator'))


# -- internals ----------------------------------------------------------------------------------


class _ProfileError(Exception):
    """A parameter set that gives no profile; the message names the parameter."""


@dataclass(frozen=True)
class _Key:
    """Every input of a profile, hashable (the lru_cache key)."""

    values: tuple
    mesh_path: str
    mesh_digest: str

    def get(self, name: str) -> Any:
        value = dict(self.values)[name]
        return list(value) if isinstance(value, tuple) else value


def _check_coverage(values: Mapping[str, Any], node: str) -> None:
    injected = scheduled_injection_length(values)
    g = params(values).growth
    covered = g.geometric_segments * g.geometric_segment_length
    if injected > covered * (1.0 + _LENGTH_SLACK):
        raise ScenarioError(
            f"{node}: the schedule injects operator.injection_rate x (min("
            f"operator.injection_stop, scenario.duration) - operator.injection_start) = "
            f"{injected:.6g} m of coil, more than the geometric growth profile covers: "
            f"parameters 'growth.geometric.segments' x 'growth.geometric.segment_length' = "
            f"{g.geometric_segments} x {g.geometric_segment_length:g} m = {covered:.6g} m; "
            f"raise growth.geometric.segments to at least "
            f"{math.ceil(injected / g.geometric_segment_length - 1e-9)}")


def _profile_key(values: Mapping[str, Any], node: str) -> _Key:
    items = tuple((n, tuple(values[n]) if isinstance(values[n], list) else values[n])
                  for n in GEOMETRIC_PARAMETERS)
    path = digest = ''
    g = params(values).growth
    if g.mesh == 'file':
        name = g.mesh_file
        if not name:
            raise ScenarioError(f"{node}: parameter 'growth.mesh_file' is empty but "
                                "'growth.mesh' is file: give the mesh file (STL, OBJ, PLY)")
        resolved = Path(name).expanduser()
        if not resolved.is_file():
            raise ScenarioError(f"{node}: parameter 'growth.mesh_file' = {name!r}: file not "
                                f'found (looked for {resolved.resolve()})')
        try:
            digest = hashlib.sha256(resolved.read_bytes()).hexdigest()
        except OSError as exc:
            raise ScenarioError(f"{node}: parameter 'growth.mesh_file' = {name!r}: cannot be "
                                f'read ({exc.strerror or exc})') from None
        path = str(resolved.resolve())
    return _Key(values=items, mesh_path=path, mesh_digest=digest)


@functools.lru_cache(maxsize=16)
def _build_profile(key: _Key) -> GrowthRatio:
    from coil_deploy.core.growth.coil_trajectory import CoilStuckError

    mesh = _mesh(key)
    d_col = key.get('growth.geometric.d_col')
    delta_l = key.get('growth.geometric.segment_length')
    w_col_min = max(d_col, delta_l) + mesh.longest_edge
    w_col = key.get('growth.geometric.w_col') or w_col_min
    if w_col < w_col_min:
        raise _ProfileError(
            f"parameter 'growth.geometric.w_col' = {w_col:g} m is too small for mesh "
            f'{mesh.name}: the vertex filter of Eq. A-1 can miss a colliding face unless '
            f'w_col >= max(d_col, segment_length) + longest mesh edge = {w_col_min:.6g} m '
            '(0 picks that value)')
    alg2 = dict(delta_theta=key.get('growth.geometric.delta_theta'), delta_l=delta_l,
                n_coil=key.get('growth.geometric.segments'), d_col=d_col, w_col=w_col,
                i_max=key.get('growth.geometric.i_max'),
                alpha=key.get('growth.geometric.alpha'),
                n_prev=key.get('growth.geometric.n_prev'))
    try:
        profile = _run_algorithm_2(mesh, alg2)
    except CoilStuckError as exc:
        raise _ProfileError(f"parameter 'growth.geometric.i_max' = {alg2['i_max']}: {exc} "
                            '(raise i_max or delta_theta, or lower d_col)') from None
    except ValueError as exc:
        text = str(exc)
        if 'alpha' in text:
            name = 'growth.geometric.alpha'
        elif 'start point' in text:
            name = ('growth.mesh_file' if key.get('growth.mesh') == 'file'
                    else 'growth.geometric.d_col')
        else:
            name = 'growth.mesh'
        raise _ProfileError(f"parameter '{name}' (growth.mesh = {key.get('growth.mesh')!r}): "
                            f'Algorithm 2 refused: {text}') from None
    description = (f"mesh {mesh.name}, {alg2['n_coil']} segments of {delta_l * 1e3:g} mm, "
                   f"delta_theta {alg2['delta_theta']:g} rad, alpha {alg2['alpha']:g}, "
                   f"n_prev {alg2['n_prev']}, d_col {d_col * 1e3:g} mm, "
                   f"w_col {w_col * 1e3:.4g} mm")
    return GrowthRatio(profile, description)


def _run_algorithm_2(mesh, alg2):
    from coil_deploy.core.growth.geometric import GeometricGrowthProfile, conical_sac_profile

    margin = 3.0 * alg2['d_col']
    axis = mesh.axis_direction
    axial = mesh.axial_coordinate(mesh.vertices)
    length = float(np.max(axial))
    relative = mesh.vertices - mesh.axis_origin
    radial = np.linalg.norm(relative - np.outer(relative @ axis, axis), axis=1)
    cap_radius = float(np.max(radial[axial > length * (1.0 - 1e-6)]))
    if cap_radius >= 2.0 * margin:
        # A flat dome cap: the reference start of conical_sac_profile.
        return conical_sac_profile(mesh, **alg2)
    # A rounded dome end: margin below it on the axis, margin inside the wall towards the
    # dome-right side (the same side and heading as conical_sac_profile).
    across = np.cross(axis, (0.0, 0.0, 1.0))
    across /= np.linalg.norm(across)
    centre = mesh.axis_origin + (length - margin) * axis
    if not bool(mesh.contains(centre)[0]):
        raise ValueError(f'start point h_0: the sac axis {margin * 1e3:g} mm below the dome '
                         f'end is outside mesh {mesh.name}')
    inside, outside = 0.0, float(np.max(radial)) + margin
    for _ in range(48):           # bisection on the wall distance, to ~1e-14 of the sac size
        middle = 0.5 * (inside + outside)
        if bool(mesh.contains(centre + middle * across)[0]):
            inside = middle
        else:
            outside = middle
    h_0 = centre + (inside - margin) * across
    return GeometricGrowthProfile.from_mesh(mesh, h_0=h_0, direction=np.cross(-axis, across),
                                            helix_axis=-axis, **alg2)


def _sac_axis(wall: list) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """Neck centre, unit axis (3D, z = 0), length, neck and dome half-widths of C_wall."""
    points = np.asarray(wall, dtype=float).reshape(-1, 2)
    if len(points) != 4:
        raise _ProfileError(
            f"parameter 'model.wall_polygon' has {len(points)} points: the geometric growth "
            'meshes take the sac axis from the four-point C_wall (dome-left, neck-left, '
            'neck-right, dome-right)')
    dome_left, neck_left, neck_right, dome_right = points
    neck, dome = 0.5 * (neck_left + neck_right), 0.5 * (dome_left + dome_right)
    length = float(np.linalg.norm(dome - neck))
    if length <= 0.0:
        raise _ProfileError("parameter 'model.wall_polygon': neck and dome midpoints coincide")
    axis = np.append((dome - neck) / length, 0.0)
    return (np.append(neck, 0.0), axis, length,
            0.5 * float(np.linalg.norm(neck_right - neck_left)),
            0.5 * float(np.linalg.norm(dome_right - dome_left)))


def _mesh(key: _Key):
    from coil_deploy.core.growth.aneurysm_mesh import (AneurysmMesh, closed_cylinder, conical_sac,
                                                dome_on_neck_sac)

    shape = key.get('growth.mesh')
    n_angular = key.get('growth.mesh_resolution')
    if n_angular % 2:
        raise _ProfileError(f"parameter 'growth.mesh_resolution' = {n_angular} must be even "
                            '(the vertices at 0 and pi lie in the bending plane)')
    origin, axis, wall_length, wall_neck, wall_dome = _sac_axis(key.get('model.wall_polygon'))
    neck_radius = key.get('growth.mesh_neck_radius') or wall_neck
    dome_radius = key.get('growth.mesh_dome_radius') or wall_dome
    dome_height = key.get('growth.mesh_dome_height') or dome_radius
    length = key.get('growth.mesh_length') or wall_length
    try:
        if shape == 'conical_sac':
            points = np.asarray(key.get('model.wall_polygon'), dtype=float).reshape(-1, 2)
            try:
                return conical_sac(points, n_angular=n_angular)
            except ValueError as exc:
                raise _ProfileError(f"parameter 'growth.mesh' = 'conical_sac' needs "
                                    f"'model.wall_polygon' to be the section of a circular "
                                    f'frustum: {exc}') from None
        if shape == 'cylinder':
            return closed_cylinder(neck_radius, length, origin=origin, axis=axis,
                                   n_angular=n_angular)
        if shape == 'dome':
            if dome_radius < neck_radius:
                raise _ProfileError(
                    f"parameter 'growth.mesh_dome_radius' = {dome_radius:g} m is smaller "
                    f"than the neck radius 'growth.mesh_neck_radius' = {neck_radius:g} m")
            dome_part = dome_height * (1.0 + math.sqrt(1.0 - (neck_radius / dome_radius) ** 2))
            neck_length = length - dome_part
            if neck_length <= 0.0:
                raise _ProfileError(
                    f"parameter 'growth.mesh_length' = {length:g} m leaves no neck: the dome "
                    f'(radius {dome_radius:g} m, height {dome_height:g} m) above a neck of '
                    f'radius {neck_radius:g} m is {dome_part:.6g} m long')
            return dome_on_neck_sac(neck_radius, neck_length, dome_radius, dome_height,
                                    origin=origin, axis=axis, n_angular=n_angular)
        # file
        try:
            mesh = AneurysmMesh.from_file(key.mesh_path, axis_origin=origin,
                                          axis_direction=axis)
        except (OSError, ValueError) as exc:
            raise _ProfileError(f"parameter 'growth.mesh_file' = "
                                f"{key.get('growth.mesh_file')!r}: {exc}") from None
        scale = key.get('growth.mesh_file_scale')
        if scale != 1.0:
            mesh = AneurysmMesh(mesh.vertices * scale, mesh.faces,
                                name=f'{mesh.name} x {scale:g}', axis_origin=origin,
                                axis_direction=axis)
        return mesh
    except ValueError as exc:
        raise _ProfileError(f"parameter 'growth.mesh' = {shape!r}: the mesh cannot be built: "
                            f'{exc}') from None


def max_growth_rate(values: Mapping[str, Any], profile: Callable[[float], float] | None
                    ) -> float:
    """max_t r_t for beta* (Eq. 4-34): the injection rate times the largest sin(phi)."""
    p = params(values)
    tau = p.operator.injection_rate
    if p.growth.source == 'geometric' and profile is not None:
        return tau * float(getattr(profile, 'max_ratio', 1.0))
    return tau * p.growth.rate_ratio
