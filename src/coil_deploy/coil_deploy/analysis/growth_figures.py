"""Figures of the geometric growth model in the style of thesis Figs. 2-10 and 2-11.

* ``fig_2_10_coil_in_sac.png``: the coil predicted by Algorithm 2 inside the translucent sac
  mesh, coloured by its growth rate r_t.
* ``fig_2_11_growth_rate.png``: r_t along the sac for a constant injection rate
  (tau_in = 5 mm/s as in the thesis), with the sac diameter for reference.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from coil_deploy.core.growth.geometric import GeometricGrowthProfile  # noqa: E402

__all__ = ["write_growth_figures"]

_MM = 1e3


def write_growth_figures(profile, out_dir, *, tau_in=5e-3, dpi=130):
    """Write Figs. 2-10 and 2-11 of ``profile`` as PNG files into ``out_dir``.

    Parameters
    ----------
    profile : GeometricGrowthProfile
        Growth profile with its mesh (the mesh needs its sac axis for Fig. 2-11).
    out_dir : str or os.PathLike
        Output directory, created if missing.
    tau_in : float
        Constant injection velocity for the growth rate (m/s).
    dpi : int
        Resolution of the PNG files.

    Returns
    -------
    list of pathlib.Path
        The PNG files written.
    """
    if not isinstance(profile, GeometricGrowthProfile):
        raise ValueError(f"profile must be a GeometricGrowthProfile, got "
                         f"{type(profile).__name__}")
    if profile.mesh is None:
        raise ValueError("the figures need the profile's mesh")
    if not np.isfinite(tau_in) or tau_in <= 0.0:
        raise ValueError(f"tau_in must be finite and > 0 m/s, got {tau_in}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [_coil_in_sac(profile, tau_in, out_dir / "fig_2_10_coil_in_sac.png", dpi),
             _growth_rate_along_sac(profile, tau_in, out_dir / "fig_2_11_growth_rate.png",
                                    dpi)]
    return paths


def _coil_in_sac(profile, tau_in, path, dpi):
    mesh, trajectory = profile.mesh, profile.trajectory
    heads = trajectory.heads * _MM
    rate = profile.sin_phi * tau_in * _MM  # mm/s per segment

    fig = plt.figure(figsize=(6.4, 6.0))
    ax = fig.add_subplot(projection="3d")
    wall = Poly3DCollection(mesh.vertices[mesh.faces] * _MM, facecolor=(0.85, 0.35, 0.35, 0.06),
                            edgecolor=(0.6, 0.2, 0.2, 0.08), linewidth=0.3)
    ax.add_collection3d(wall)
    segments = np.stack([heads[:-1], heads[1:]], axis=1)
    coil = Line3DCollection(segments, cmap="viridis", linewidth=1.6)
    coil.set_array(rate)
    ax.add_collection3d(coil)
    ax.scatter(*heads[0], color="k", s=18, depthshade=False, label="start $h_0$")
    if mesh.axis_direction is not None:
        length = float(np.max(mesh.axial_coordinate(mesh.vertices)))
        for label, z in (("neck", 0.0), ("dome", length)):
            ax.text(*((mesh.axis_origin + z * mesh.axis_direction) * _MM), label,
                    ha="center", fontsize=9)
    lower, upper = mesh.vertices.min(axis=0) * _MM, mesh.vertices.max(axis=0) * _MM
    ax.set_xlim(lower[0], upper[0])
    ax.set_ylim(lower[1], upper[1])
    ax.set_zlim(lower[2], upper[2])
    ax.set_box_aspect(upper - lower)
    ax.view_init(elev=18, azim=-60)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(loc="upper left")
    colorbar = fig.colorbar(coil, ax=ax, shrink=0.6, pad=0.1)
    colorbar.set_label(f"$r_t$ [mm/s] at $\\tau_{{in}}$ = {tau_in * _MM:g} mm/s")
    ax.set_title(f"Coil predicted by Algorithm 2: {trajectory.n_coil} segments of "
                 f"{trajectory.delta_l * _MM:g} mm", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _growth_rate_along_sac(profile, tau_in, path, dpi):
    mesh, trajectory = profile.mesh, profile.trajectory
    # Each segment's r_t at the axial position of its midpoint, measured from the neck.
    axial_heads = mesh.axial_coordinate(trajectory.heads) * _MM
    axial = 0.5 * (axial_heads[:-1] + axial_heads[1:])
    rate = profile.sin_phi * tau_in * _MM
    sac_length = float(np.max(mesh.axial_coordinate(mesh.vertices))) * _MM
    sample = np.linspace(0.0, sac_length, 81)[1:-1]
    diameter = mesh.cross_section_diameter(sample / _MM) * _MM

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    # The rate is a function of the injected length; drawn against the axial position it
    # shows where along the sac the coil grows fast.
    points = np.column_stack([axial, rate])
    line = LineCollection(np.stack([points[:-1], points[1:]], axis=1), colors="tab:blue",
                          linewidth=1.4, label="$r_t$ (Eq. A-5)")
    ax.add_collection(line)
    ax.set_xlim(0.0, sac_length)
    ax.set_ylim(0.0, 1.15 * float(np.max(rate)))
    ax.set_xlabel("position along the sac axis, from the neck [mm]")
    ax.set_ylabel(f"$r_t$ [mm/s] at $\\tau_{{in}}$ = {tau_in * _MM:g} mm/s", color="tab:blue")
    ax.tick_params(axis="y", colors="tab:blue")
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(sample, diameter, color="tab:gray", linestyle="--", label="sac diameter")
    twin.set_ylabel("sac diameter [mm]", color="tab:gray")
    twin.set_ylim(0.0, 1.15 * float(np.nanmax(diameter)))
    twin.tick_params(axis="y", colors="tab:gray")
    handles = [line] + twin.get_lines()
    ax.legend(handles, [h.get_label() for h in handles], loc="lower left")
    ax.set_title("Growth rate of the helix length along the sac", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
