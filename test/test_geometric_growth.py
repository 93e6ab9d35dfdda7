"""Geometric coil growth (thesis App. A-1): mesh, Algorithm 2 and the r_t map of Eq. A-5.

Plain pytest, no ROS. Run with
``PYTHONPATH=src/coil_deploy .venv/bin/python -m pytest test/test_geometric_growth.py -q``.
"""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.stats import spearmanr
from shapely.geometry import Point, Polygon

from coil_deploy.core.growth.aneurysm_mesh import (
    C_WALL,
    AneurysmMesh,
    closed_cylinder,
    conical_sac,
    dome_on_neck_sac,
    frustum,
)
from coil_deploy.core.growth.coil_trajectory import CoilStuckError, predict_coil_trajectory
from coil_deploy.core.growth.geometric import (
    CONICAL_SAC_COIL,
    GeometricGrowthProfile,
    conical_sac_profile,
    mass_growth_rate,
)

# A small coil in a small sac (mm scale): free loop radius delta_l / delta_theta = 15 mm, wider
# than the 10-12 mm sacs below, so the coil follows the wall everywhere.
N_ANGULAR = 48
COIL = dict(delta_theta=0.5e-3 / 15e-3, delta_l=0.5e-3, n_coil=1000, d_col=0.5e-3,
            w_col=3e-3, i_max=50, alpha=1.0, n_prev=50)
AXIS_Z = (0.0, 0.0, 1.0)
START = dict(h_0=(8e-3, 0.0, 1e-3), direction=(0.0, 1.0, 0.0), helix_axis=AXIS_Z)
TAU_IN = 5e-3  # m/s, as in thesis Fig. 2-11
CORE = Path(__file__).resolve().parents[1] / "src" / "coil_deploy" / "coil_deploy" / "core"


def run(mesh, **changes):
    arguments = {**COIL, **START, **changes}
    return predict_coil_trajectory(mesh, **arguments)


def transient_end(trajectory, n_prev):
    """First segment whose Eq. A-3 window holds only wall-following turns.

    Before the coil first touches the wall it winds flat (phi is the initial elevation 0 until
    n_prev turns exist). At the first touch it meets the wall at an angle and needs several
    Delta_theta turns in each of a few consecutive segments (the impact) before it runs along
    the wall. Every window of n_prev turns that contains an impact segment is start transient.
    """
    rotations = trajectory.collision_rotations
    first_contact = int(np.argmax(rotations > 0))
    assert rotations[first_contact] > 0, "the coil never met the wall"
    impact_end = first_contact + int(np.argmax(rotations[first_contact:] == 0))
    return impact_end + n_prev


def wall_following_sin_phi(alpha, delta_l, apothem, d_col, n_angular):
    """sin(phi) of a coil wound on a regular prism of ``n_angular`` faces at distance d_col.

    The head path is the regular polygon of apothem ``apothem - d_col``; a segment covers
    delta_l cos(phi) of its perimeter, so the mean turn is 2 pi delta_l cos(phi) / perimeter
    and Eq. A-3 gives phi = alpha * mean turn, a fixed point solved by iteration.
    """
    perimeter = 2.0 * n_angular * (apothem - d_col) * np.tan(np.pi / n_angular)
    phi = 0.0
    for _ in range(50):
        phi = alpha * 2.0 * np.pi * delta_l * np.cos(phi) / perimeter
    return np.sin(phi)


@pytest.fixture(scope="module")
def cylinder():
    return closed_cylinder(10e-3, 60e-3, n_angular=N_ANGULAR)


@pytest.fixture(scope="module")
def cone():
    # Narrows from 12 mm radius at the start to 6 mm at the far cap.
    return frustum((0.0, 0.0, 0.0), (0.0, 0.0, 40e-3), 12e-3, 6e-3, n_angular=N_ANGULAR)


@pytest.fixture(scope="module")
def cone_trajectory(cone):
    return run(cone, h_0=(10.5e-3, 0.0, 1e-3))


@pytest.fixture(scope="module")
def sac():
    return conical_sac()


@pytest.fixture(scope="module")
def sac_profile(sac):
    return conical_sac_profile(sac)


# -- meshes ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("make, volume", [
    (lambda: closed_cylinder(10e-3, 60e-3), np.pi * 10e-3 ** 2 * 60e-3),
    (lambda: frustum((0, 0, 0), (0, 0, 0.04), 12e-3, 6e-3),
     np.pi * 0.04 / 3 * (12e-3 ** 2 + 12e-3 * 6e-3 + 6e-3 ** 2)),
    (lambda: conical_sac(), np.pi * 0.2 / 3 * (0.04 ** 2 + 0.04 * 0.07 + 0.07 ** 2)),
    # Sphere of radius 20 mm on a neck of radius 10 mm: the sphere minus the cap below the
    # junction circle (height h = R - sqrt(R^2 - r^2)), plus the neck cylinder.
    (lambda: dome_on_neck_sac(10e-3, 10e-3, 20e-3),
     4 / 3 * np.pi * 0.02 ** 3 - np.pi * (0.02 - np.sqrt(3e-4)) ** 2
     * (3 * 0.02 - (0.02 - np.sqrt(3e-4))) / 3 + np.pi * 1e-4 * 0.01),
    (lambda: dome_on_neck_sac(10e-3, 10e-3, 20e-3, 30e-3), None),
])
def test_generated_meshes_are_closed_outward_and_have_the_right_volume(make, volume):
    mesh = make()
    assert mesh.trimesh.is_watertight and mesh.trimesh.is_winding_consistent
    assert mesh.n_faces <= 6000
    # Outward normals: the centroid is inside every face plane.
    centroid = mesh.trimesh.centroid
    assert np.all(mesh.plane_clearance(centroid, np.arange(mesh.n_faces)) > 0.0)
    np.testing.assert_allclose(mesh.planes[:, :3], mesh.normals)
    if volume is not None:
        # The polygonal circles are inscribed: area factor sin(2 pi/n) / (2 pi/n) = 0.9971.
        np.testing.assert_allclose(mesh.trimesh.volume, volume, rtol=1e-2)


def test_conical_sac_section_in_bending_plane_is_c_wall(sac):
    polygon = Polygon(C_WALL)
    boundary = [polygon.exterior.interpolate(f, normalized=True)
                for f in np.linspace(0.0, 1.0, 80, endpoint=False)]
    centre = np.asarray(polygon.centroid.coords[0])
    inside, outside = [], []
    for point in boundary:
        p = np.asarray(point.coords[0])
        towards_centre = (centre - p) / np.linalg.norm(centre - p)
        inside.append(np.append(p + 1e-5 * towards_centre, 0.0))
        outside.append(np.append(p - 1e-5 * towards_centre, 0.0))
    assert not polygon.contains(Point(outside[0][:2]))
    assert sac.contains(np.array(inside)).all()
    assert not sac.contains(np.array(outside)).any()
    # The vertices in z = 0 are the four corners of C_wall and points on its edges (C_wall is
    # an isosceles trapezoid to 1e-11 m, hence the 1e-8 relative slack).
    in_plane = sac.vertices[np.abs(sac.vertices[:, 2]) < 1e-12][:, :2]
    hull = Polygon(in_plane).convex_hull
    assert hull.symmetric_difference(polygon).area < 1e-8 * polygon.area
    for corner in C_WALL:
        assert np.min(np.linalg.norm(in_plane - corner, axis=1)) < 1e-9


def test_conical_sac_refuses_a_quadrilateral_that_is_no_frustum_section():
    skewed = C_WALL.copy()
    skewed[0] += (0.01, 0.0)
    with pytest.raises(ValueError, match="isosceles trapezoid"):
        conical_sac(skewed)


def test_mesh_with_a_hole_is_refused_naming_the_open_edges(cylinder, tmp_path):
    open_faces = cylinder.faces[1:]  # one face removed: its 3 edges are now open
    with pytest.raises(ValueError, match=r"not closed.*3 open edges"):
        AneurysmMesh(cylinder.vertices, open_faces, name="holed cylinder")
    path = tmp_path / "holed.stl"
    trimesh.Trimesh(cylinder.vertices, cylinder.faces[5:], process=False).export(path)
    with pytest.raises(ValueError, match=r"holed\.stl is not closed") as error:
        AneurysmMesh.from_file(path)
    assert "open edges" in str(error.value)


def test_start_point_outside_or_too_near_the_wall_is_refused(cylinder):
    outside = np.array([12e-3, 0.0, 30e-3])  # 2 mm beyond the wall of radius 10 mm
    distance_mm = float(cylinder.distance_to_surface(outside)[0]) * 1e3
    assert 1.9 < distance_mm < 2.1
    with pytest.raises(ValueError, match="start point h_0") as error:
        run(cylinder, h_0=outside)
    message = str(error.value)
    assert "outside" in message and f"{distance_mm:.4g} mm" in message
    assert "0.012" in message  # the point itself
    with pytest.raises(ValueError, match="less than the required"):
        run(cylinder, h_0=(9.8e-3, 0.0, 30e-3))  # inside, but 0.2 mm < d_col from the wall


@pytest.mark.parametrize("change, message", [
    (dict(delta_l=0.0), "delta_l"),
    (dict(n_coil=0), "n_coil"),
    (dict(i_max=2.5), "i_max"),
    (dict(delta_theta=4.0), "delta_theta"),
    (dict(w_col=1e-3), "w_col"),
    (dict(direction=(0.0, 1.0, -0.1)), "elevation"),
    (dict(direction=AXIS_Z), "elevation"),
    (dict(alpha=-1.0), "alpha"),
])
def test_invalid_algorithm_2_arguments_are_refused(cylinder, change, message):
    with pytest.raises(ValueError, match=message):
        run(cylinder, **change)


# -- Algorithm 2 ----------------------------------------------------------------------------------


def test_growth_rate_is_constant_along_a_straight_cylinder(cylinder):
    trajectory = run(cylinder)
    profile = GeometricGrowthProfile(trajectory, cylinder)
    rate = profile.rate(trajectory.injected_length[1:], TAU_IN)
    plateau = rate[transient_end(trajectory, COIL["n_prev"]):]
    assert len(plateau) > 800
    # Every turn is a whole number of Delta_theta, so phi of Eq. A-3 moves in quanta of
    # alpha Delta_theta / n_prev (one collision turn more or less in the window). In a steady
    # wall-following state the count of collision turns in a window of n_prev segments varies
    # by one or two, since the collision pattern's period does not divide n_prev: allow 3 quanta.
    quantum = COIL["alpha"] * COIL["delta_theta"] / COIL["n_prev"] * TAU_IN
    assert np.max(np.abs(plateau - np.median(plateau))) <= 3.0 * quantum
    # Drift: the first and last fifths of the plateau agree to one quantum.
    fifth = len(plateau) // 5
    assert abs(plateau[:fifth].mean() - plateau[-fifth:].mean()) <= quantum
    # The level: a coil kept d_col from the 48 faces of the prism (Eq. ). The model
    # neglects that a collision turn leaves the head slightly further in than d_col
    # (delta_l sin(delta_theta) = 0.017 mm, 0.2 % of the radius): 2 % covers it.
    expected = TAU_IN * wall_following_sin_phi(
        COIL["alpha"], COIL["delta_l"], 10e-3 * np.cos(np.pi / N_ANGULAR), COIL["d_col"],
        N_ANGULAR)
    np.testing.assert_allclose(plateau.mean(), expected, rtol=2e-2)


def test_growth_rate_grows_where_a_cone_narrows(cone_trajectory):
    trajectory = cone_trajectory
    sin_phi = np.sin(trajectory.phi)
    start = transient_end(trajectory, COIL["n_prev"])
    axial = trajectory.heads[1:, 2]
    wall_radius = 12e-3 - 6e-3 * axial / 40e-3
    # Thesis, Fig. 2-11: r_t increases where the diameter decreases.
    correlation = spearmanr(sin_phi[start:], wall_radius[start:]).statistic
    assert correlation < -0.95
    tenth = (len(sin_phi) - start) // 10
    narrowing = wall_radius[start] / wall_radius[-1]
    assert narrowing > 1.3  # the coil climbed far enough for the test to mean something
    growth = sin_phi[-tenth:].mean() / sin_phi[start:start + tenth].mean()
    assert growth > 1.2
    # Quantitatively sin(phi) ~ alpha delta_l / (rho - d_col) (module docstring); 5 % covers the
    # sloped wall (d_col normal to it is d_col / cos(8.5 deg) sideways) and the window lag.
    law = sin_phi[start:] * (wall_radius[start:] * np.cos(np.pi / N_ANGULAR) - COIL["d_col"]) \
        / (COIL["alpha"] * COIL["delta_l"])
    np.testing.assert_allclose(law, 1.0, atol=0.05)


@pytest.mark.parametrize("which", ["cone", "sac"])
def test_coil_stays_inside_the_mesh_at_every_segment(which, cone, cone_trajectory, sac,
                                                     sac_profile):
    mesh, trajectory = ((cone, cone_trajectory) if which == "cone"
                        else (sac, sac_profile.trajectory))
    heads = trajectory.heads
    assert len(heads) == trajectory.n_coil + 1 == 1001
    # Containment two ways: the generalized winding number, and (these meshes are convex)
    # the planes of trimesh's convex hull of the mesh.
    assert mesh.contains(heads).all()
    hull = mesh.trimesh.convex_hull
    np.testing.assert_allclose(hull.volume, mesh.trimesh.volume, rtol=1e-9)
    hull_offsets = np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0])
    assert np.all(heads @ hull.face_normals.T < hull_offsets)
    # Exact point-triangle distance (trimesh): every head keeps d_col from the wall.
    distance = mesh.distance_to_surface(heads)
    assert distance.min() >= trajectory.d_col * (1.0 - 1e-9)
    # The segments have the length delta_l and climb along the helix axis (phi >= 0).
    np.testing.assert_allclose(np.linalg.norm(np.diff(heads, axis=0), axis=1),
                               trajectory.delta_l, rtol=1e-12)
    assert np.all(np.diff(trajectory.helix_length) >= -1e-15)


def test_same_input_gives_the_same_trajectory(cylinder):
    first = run(cylinder)
    again = run(cylinder)
    rebuilt = run(closed_cylinder(10e-3, 60e-3, n_angular=N_ANGULAR))
    for other in (again, rebuilt):
        np.testing.assert_array_equal(other.heads, first.heads)
        np.testing.assert_array_equal(other.phi, first.phi)
        np.testing.assert_array_equal(other.collision_rotations, first.collision_rotations)


def test_stuck_coil_raises_naming_the_segment(cylinder):
    short = closed_cylinder(10e-3, 6e-3, n_angular=N_ANGULAR)
    with pytest.raises(CoilStuckError) as error:
        run(short)
    stuck = error.value
    assert isinstance(stuck, RuntimeError)
    assert 1 < stuck.segment <= COIL["n_coil"]
    assert f"segment {stuck.segment} of {COIL['n_coil']}" in str(stuck)
    assert f"i_max = {COIL['i_max']}" in str(stuck)
    x, y, z = stuck.position
    assert f"({x:.6g}, {y:.6g}, {z:.6g}) m" in str(stuck)
    # It got stuck under the far cap: the climb delta_l sin(phi) no longer fits.
    assert 6e-3 - COIL["d_col"] - COIL["delta_l"] < z < 6e-3 - COIL["d_col"] + 1e-12
    # The same coil fits in the long cylinder.
    assert run(cylinder).n_coil == COIL["n_coil"]


# -- growth map (Eq. A-5, Eq. 2-35) ----------------------------------------------------------------


def test_stl_file_and_generator_give_the_same_growth_rate(sac, sac_profile, tmp_path):
    path = tmp_path / "conical_sac.stl"
    sac.export(path)
    loaded = AneurysmMesh.from_file(path, axis_origin=sac.axis_origin,
                                    axis_direction=sac.axis_direction)
    assert loaded.n_faces == sac.n_faces and str(path) in loaded.name
    from_file = conical_sac_profile(loaded)
    # STL stores float32: the vertices move by < 1e-8 m, far below any clearance margin, so
    # the collision decisions and hence the rates are the same.
    s = np.linspace(0.0, sac_profile.coil_length, 2001)
    np.testing.assert_allclose(from_file.rate(s, TAU_IN), sac_profile.rate(s, TAU_IN),
                               rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(from_file.trajectory.heads, sac_profile.trajectory.heads,
                               atol=1e-6)


def test_growth_map_follows_eq_a5_for_any_injection_schedule(sac_profile):
    profile = sac_profile
    trajectory = profile.trajectory
    delta_l = CONICAL_SAC_COIL["delta_l"]
    n_coil = CONICAL_SAC_COIL["n_coil"]
    assert profile.coil_length == pytest.approx(n_coil * delta_l)
    sin_phi = np.sin(trajectory.phi)
    # Piecewise constant: segment i covers s in ((i - 1) delta_l, i delta_l].
    i = 437
    for s in (i * delta_l, (i - 0.5) * delta_l, (i - 1) * delta_l + 1e-9):
        assert profile.growth_rate_per_injected_length(s) == sin_phi[i - 1]
    assert profile.growth_rate_per_injected_length(0.0) == sin_phi[0]
    assert profile.rate(0.3, 2 * TAU_IN) == pytest.approx(2 * TAU_IN
                                                          * profile.rate(0.3, 1.0))
    assert profile.max_rate(TAU_IN) == pytest.approx(TAU_IN * sin_phi.max())
    # Eq. A-5 as printed for a constant rate tau_in = n_coil delta_l / t_deploy.
    t_deploy = profile.coil_length / TAU_IN
    t, r_t = profile.rates_for_deploy_time(t_deploy)
    np.testing.assert_allclose(t, np.arange(1, n_coil + 1) * delta_l / TAU_IN)
    np.testing.assert_allclose(r_t, sin_phi * TAU_IN)
    # A varying schedule: integrating r_t(t) = sin(phi(s(t))) tau_in(t) gives the axial extent.
    times = np.linspace(0.0, 300.0, 300_001)
    tau = 5e-3 + 3e-3 * np.sin(times / 20.0)
    injected = np.concatenate([[0.0], np.cumsum(0.5 * (tau[1:] + tau[:-1]) * np.diff(times))])
    keep = injected <= profile.coil_length
    rates = profile.rate(injected[keep], tau[keep])
    grown = np.sum(0.5 * (rates[1:] + rates[:-1]) * np.diff(times[keep]))
    expected = profile.helix_length(injected[keep][-1])
    assert grown == pytest.approx(expected, rel=2e-3)
    assert profile.helix_length(profile.coil_length) == pytest.approx(
        (trajectory.heads[-1] - trajectory.heads[0]) @ trajectory.helix_axis)
    with pytest.raises(ValueError, match="outside the coil"):
        profile.rate(profile.coil_length + 1e-3, TAU_IN)
    with pytest.raises(ValueError, match="tau_in"):
        profile.rate(0.1, -1e-3)
    assert mass_growth_rate(0.2, TAU_IN) == pytest.approx(1e-3)  # Eq. 2-35


def test_conical_sac_rate_grows_towards_the_narrow_neck(sac_profile):
    # The scenario's coil starts at the dome (140 mm) and grows towards the neck (80 mm).
    profile = sac_profile
    s = profile.trajectory.injected_length[1:]
    axial = profile.axial_position(s)
    late = axial < 60e-3
    early = (axial > 150e-3) & (s > 2 * CONICAL_SAC_COIL["n_prev"] * CONICAL_SAC_COIL["delta_l"])
    assert late.sum() > 50 and early.sum() > 50
    assert profile.rate(s[late], TAU_IN).mean() > 1.2 * profile.rate(s[early], TAU_IN).mean()


def test_core_modules_do_not_import_rclpy():
    for name in ("growth/aneurysm_mesh.py", "growth/coil_trajectory.py", "growth/geometric.py"):
        assert "rclpy" not in (CORE / name).read_text()


def test_growth_figures_are_written(sac_profile, tmp_path):
    from coil_deploy.analysis.growth_figures import write_growth_figures

    paths = write_growth_figures(sac_profile, tmp_path)
    assert [Path(p).name for p in paths] == ["fig_2_10_coil_in_sac.png",
                                             "fig_2_11_growth_rate.png"]
    for path in paths:
        assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert Path(path).stat().st_size > 20_000
