"""Geometric growth-rate map of the coil's helix length (thesis Eq. A-5, Eq. 2-35).

Helix length t_c in the geometric model
---------------------------------------
Algorithm 2 (:mod:`coil_deploy.core.growth.coil_trajectory`) winds the coil about the helix axis ``a``
(the sac axis, pointing the way the coil grows). Each virtual segment of length Delta_l has
winding angle phi_i, its elevation above the plane normal to ``a``, so it advances exactly
``Delta_l sin(phi_i)`` along ``a`` (Eq. A-4). The helix length t_c of the dynamic model
(Eqs. 2-19, 2-32) is the coil's extent along the sac axis; in the geometric model

    t_c(s) - t_c(0) = sum over the segments injected up to s of Delta_l sin(phi_i),

the axial coordinate of the coil head relative to the start point h_0 (phi_i >= 0, so the head
is always the coil's axial extreme). ``s`` is the injected coil length, ``i Delta_l`` after
segment i. Hence ``dt_c/ds = sin(phi(s))``, and for an injection velocity tau_in = ds/dt

    r_t = dt_c/dt = sin(phi(s)) tau_in,                                       (Eq. A-5)

which for the constant rate tau_in = n_coil Delta_l / t_deploy of the thesis is
r_t(t_i) = sin(phi_i) tau_in at t_i = i Delta_l / tau_in. The mass grows as
r_m = rho_c tau_in (Eq. 2-35). Because the map is a function of s, any injection schedule
tau_in(t) gives r_t(t) = sin(phi(s(t))) tau_in(t) with s(t) the integral of tau_in.

Within a segment sin(phi) is constant (t_c is piecewise linear in s), so the map is piecewise
constant: segment i covers s in ((i - 1) Delta_l, i Delta_l], and s = 0 belongs to segment 1.

Where the sac narrows the coil has to turn faster to follow the wall, the mean turn of
Eq. A-3 grows, and with it phi and r_t: on a wall of radius rho (minus d_col) the mean turn is
about Delta_l / rho, so sin(phi) is about alpha Delta_l / rho (thesis observation on Fig. 2-11).
"""

from __future__ import annotations

import numpy as np

from .aneurysm_mesh import AneurysmMesh, conical_sac
from .coil_trajectory import CoilTrajectory, predict_coil_trajectory

__all__ = [
    "CONICAL_SAC_COIL",
    "GeometricGrowthProfile",
    "conical_sac_profile",
    "mass_growth_rate",
]

#: Algorithm 2 parameters for the scenario's conical sac (thesis scale: 0.2 m long, 80 mm neck,
#: 140 mm dome). The thesis gives no values; these wind a 2 m coil (1000 segments) in about
#: six loops from the dome towards the neck with the free loop (radius delta_l / delta_theta =
#: 80 mm) wider than the sac, so the coil follows the wall everywhere.
CONICAL_SAC_COIL = {
    "delta_theta": 0.025,  # rad per segment (free loop radius 80 mm)
    "delta_l": 2e-3,  # m
    "n_coil": 1000,
    "d_col": 2e-3,  # m
    "w_col": 15e-3,  # m, >= max(d_col, delta_l) + longest edge (12.6 mm) of the default mesh
    "i_max": 60,
    "alpha": 2.5,  # about 2 pi alpha delta_l = 31 mm advance per loop
    "n_prev": 60,
}


def mass_growth_rate(rho_c, tau_in):
    """Coil mass growth rate r_m = rho_c tau_in (Eq. 2-35).

    Parameters
    ----------
    rho_c : float
        Coil mass per unit length (kg/m), >= 0.
    tau_in : float or array_like
        Injection velocity (m/s), >= 0.

    Returns
    -------
    float or ndarray
        r_m (kg/s).
    """
    if not np.isfinite(rho_c) or rho_c < 0.0:
        raise ValueError(f"rho_c must be finite and >= 0 kg/m, got {rho_c}")
    return rho_c * _injection_rate(tau_in)


class GeometricGrowthProfile:
    """Growth of the helix length t_c as a function of the injected coil length (Eq. A-5).

    Parameters
    ----------
    trajectory : CoilTrajectory
        Output of Algorithm 2.
    mesh : AneurysmMesh, optional
        The mesh the trajectory was computed in (kept for figures and axial positions).

    Notes
    -----
    See the module docstring for what t_c means here and how phi relates to it.
    """

    def __init__(self, trajectory, mesh=None):
        if not isinstance(trajectory, CoilTrajectory):
            raise ValueError(f"trajectory must be a CoilTrajectory, got "
                             f"{type(trajectory).__name__}")
        if mesh is not None and not isinstance(mesh, AneurysmMesh):
            raise ValueError(f"mesh must be an AneurysmMesh, got {type(mesh).__name__}")
        self.trajectory = trajectory
        self.mesh = mesh
        self._sin_phi = np.sin(trajectory.phi)
        # Segment end points in injected length: segment i ends at i delta_l.
        self._segment_end = trajectory.delta_l * np.arange(1, trajectory.n_coil + 1)
        self._helix_length = trajectory.helix_length

    @classmethod
    def from_mesh(cls, mesh, *, delta_theta, h_0, direction, delta_l, n_coil, d_col, w_col,
                  i_max, alpha, n_prev, helix_axis=None):
        """Run Algorithm 2 in ``mesh`` and build the profile (arguments as
        :func:`~coil_deploy.core.growth.coil_trajectory.predict_coil_trajectory`)."""
        trajectory = predict_coil_trajectory(
            mesh, delta_theta, h_0, direction, delta_l, n_coil, d_col, w_col, i_max,
            alpha=alpha, n_prev=n_prev, helix_axis=helix_axis)
        return cls(trajectory, mesh)

    @property
    def coil_length(self):
        """Total coil length n_coil Delta_l (m): the largest injected length the map covers."""
        return float(self._segment_end[-1])

    @property
    def sin_phi(self):
        """sin(phi_i) of each segment, shape (n_coil,) (a copy)."""
        return self._sin_phi.copy()

    def growth_rate_per_injected_length(self, s):
        """dt_c/ds = sin(phi) at injected length ``s`` (dimensionless, r_t / tau_in).

        Parameters
        ----------
        s : float or array_like
            Injected coil length (m), in [0, coil_length].

        Returns
        -------
        float or ndarray
        """
        return self._sin_phi[self._segment_index(s)]

    def rate(self, s, tau_in):
        """Helix growth rate r_t = sin(phi(s)) tau_in (Eq. A-5), in m/s.

        Parameters
        ----------
        s : float or array_like
            Injected coil length (m), in [0, coil_length].
        tau_in : float or array_like
            Injection velocity (m/s), >= 0; broadcast against ``s``.
        """
        return self.growth_rate_per_injected_length(s) * _injection_rate(tau_in)

    def max_rate(self, tau_in):
        """Largest r_t over the whole coil for the injection velocity ``tau_in`` (m/s)."""
        return float(np.max(self._sin_phi)) * _injection_rate(tau_in)

    def helix_length(self, s):
        """Growth of the helix length t_c(s) - t_c(0) along the sac axis (m).

        Piecewise linear in ``s``: the integral of :meth:`growth_rate_per_injected_length`.
        """
        s = self._check_length(s)
        return np.interp(s, self.trajectory.injected_length, self._helix_length)

    def rates_for_deploy_time(self, t_deploy):
        """Eq. A-5 as printed: r_t(t_i) for the constant rate tau_in = n_coil Delta_l / t_deploy.

        Parameters
        ----------
        t_deploy : float
            Time to deploy the whole coil (s), > 0.

        Returns
        -------
        t : ndarray, shape (n_coil,)
            End time t_i = i Delta_l / tau_in of each segment (s).
        r_t : ndarray, shape (n_coil,)
            Growth rate during each segment (m/s).
        """
        if not np.isfinite(t_deploy) or t_deploy <= 0.0:
            raise ValueError(f"t_deploy must be finite and > 0 s, got {t_deploy}")
        tau_in = self.coil_length / t_deploy
        return self._segment_end / tau_in, self._sin_phi * tau_in

    def axial_position(self, s):
        """Position of the coil head along the mesh's sac axis at injected length ``s`` (m).

        Measured from the mesh's ``axis_origin`` (the neck centre of the generators) along its
        ``axis_direction``; needs the mesh and its axis.
        """
        if self.mesh is None:
            raise ValueError("axial_position needs the profile's mesh")
        s = self._check_length(s)
        heads_axial = self.mesh.axial_coordinate(self.trajectory.heads)
        return np.interp(s, self.trajectory.injected_length, heads_axial)

    def _check_length(self, s):
        s = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(s)):
            raise ValueError(f"injected length s must be finite, got {s}")
        # A relative 1e-12 slack absorbs the rounding of s = n_coil * delta_l.
        if np.any(s < 0.0) or np.any(s > self.coil_length * (1.0 + 1e-12)):
            bad = s[(s < 0.0) | (s > self.coil_length * (1.0 + 1e-12))].ravel()[0]
            raise ValueError(f"injected length s = {bad} m is outside the coil, "
                             f"[0, {self.coil_length:.6g}] m")
        return s

    def _segment_index(self, s):
        s = self._check_length(s)
        index = np.searchsorted(self._segment_end, s, side="left")
        return np.minimum(index, len(self._segment_end) - 1)


def conical_sac_profile(mesh=None, **overrides):
    """Growth profile of the scenario's conical sac (C_wall) with :data:`CONICAL_SAC_COIL`.

    The coil starts at the dome, next to the wall in the bending plane, and grows towards the
    neck: in the dynamic model t_c grows along -n_perp, and n_perp is the sac axis direction
    (neck towards dome) of C_wall (Eq. 4-12, errata 17).

    Parameters
    ----------
    mesh : AneurysmMesh, optional
        A mesh from :func:`~coil_deploy.core.growth.aneurysm_mesh.conical_sac`; the default one if
        omitted.
    **overrides
        Replace entries of :data:`CONICAL_SAC_COIL`.

    Returns
    -------
    GeometricGrowthProfile
    """
    unknown = set(overrides) - set(CONICAL_SAC_COIL)
    if unknown:
        raise ValueError(f"unknown Algorithm 2 parameters {sorted(unknown)}; "
                         f"known: {sorted(CONICAL_SAC_COIL)}")
    params = {**CONICAL_SAC_COIL, **overrides}
    if mesh is None:
        mesh = conical_sac()
    if mesh.axis_direction is None:
        raise ValueError(f"mesh {mesh.name} has no sac axis")
    axis = mesh.axis_direction
    # The dome cap: vertices at the far end of the sac axis, and their distance to the axis.
    axial = mesh.axial_coordinate(mesh.vertices)
    length = float(np.max(axial))
    relative = mesh.vertices - mesh.axis_origin
    radial = np.linalg.norm(relative - np.outer(relative @ axis, axis), axis=1)
    # 1e-6 of the length absorbs the float32 rounding of STL files.
    dome_radius = float(np.max(radial[axial > length * (1.0 - 1e-6)]))
    dome_centre = mesh.axis_origin + length * axis
    # Start in the bending plane z = 0, on the dome-right side, 3 d_col from cap and wall.
    across = np.cross(axis, (0.0, 0.0, 1.0))
    if np.linalg.norm(across) < 1e-9:
        raise ValueError(f"mesh {mesh.name}: the sac axis must lie in the bending plane z = 0")
    across /= np.linalg.norm(across)
    margin = 3.0 * params["d_col"]
    h_0 = dome_centre - margin * axis + (dome_radius - margin) * across
    return GeometricGrowthProfile.from_mesh(mesh, h_0=h_0, direction=np.cross(-axis, across),
                                            helix_axis=-axis, **params)


def _injection_rate(tau_in):
    tau_in = np.asarray(tau_in, dtype=float)
    if not np.all(np.isfinite(tau_in)) or np.any(tau_in < 0.0):
        raise ValueError(f"injection velocity tau_in must be finite and >= 0 m/s, got {tau_in}")
    return tau_in[()] if tau_in.ndim == 0 else tau_in
