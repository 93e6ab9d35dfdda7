"""Closed triangle surface mesh of the aneurysm sac (thesis Appendix A-1).

Algorithm 2 of the thesis works on the wall vertices V and the wall faces F, each face a plane
``a x + b y + c z - d = 0`` (Eq. A-2). :class:`AneurysmMesh` holds exactly that: vertices,
faces, outward unit normals ``(a, b, c)`` and plane offsets ``d``, plus the vertex-to-face
adjacency and a k-d tree over the vertices for the near-vertex filter of Eq. A-1.

Meshes come from 3D reconstruction angiography files (STL/OBJ/PLY, loaded with trimesh) or from
the generators here:

* :func:`conical_sac` - the conical sac of thesis Fig. 3-1, built as a frustum whose section in
  the bending plane z = 0 is the scenario wall polygon C_wall;
* :func:`dome_on_neck_sac` - a spherical or ellipsoidal dome on a cylindrical neck;
* :func:`closed_cylinder` - a straight closed cylinder (for tests);
* :func:`frustum` - the general truncated cone the first and last are made of.

Only closed (watertight), consistently wound meshes are accepted: an open mesh would let the
coil escape through the hole, and "inside" would be undefined.

Notes
-----
trimesh's ray-based ``contains`` and its proximity queries need the optional ``rtree`` package,
which this environment does not have. Containment is therefore decided here by the generalized
winding number (solid angles, exact for a closed mesh, pure numpy), and distances to the surface
use ``trimesh.proximity.closest_point_naive`` (exact, no spatial index).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from shapely.geometry import LineString
from shapely.ops import polygonize

__all__ = [
    "AneurysmMesh",
    "C_WALL",
    "closed_cylinder",
    "conical_sac",
    "dome_on_neck_sac",
    "frustum",
]

#: Scenario wall polygon C_wall in the bending plane z = 0 (m), in the order
#: dome-left, neck-left, neck-right, dome-right (spec/scenarios.md, Common model).
C_WALL = np.array([
    (0.0626757467, 0.2955568399),
    (0.1310925435, 0.1052435668),
    (0.2095574013, 0.1208405569),
    (0.1999892478, 0.3228515725),
])

# Winding-number points per chunk: keeps the (points x faces x 3) temporaries near 10 MB.
_WINDING_CHUNK_ELEMENTS = 400_000


class AneurysmMesh:
    """Closed, outward-oriented triangle mesh of the aneurysm wall.

    Parameters
    ----------
    vertices : array_like, shape (n_vertices, 3)
        Wall vertices V (m).
    faces : array_like of int, shape (n_faces, 3)
        Vertex indices of each wall face.
    name : str, optional
        Where the mesh came from (file name or generator), used in error messages.
    axis_origin, axis_direction : array_like, shape (3,), optional
        The sac axis: a point on it (the neck centre) and its direction (neck towards dome).
        Known for generated meshes; for a loaded file pass them if known, else they are None.

    Raises
    ------
    ValueError
        If the mesh is empty, not watertight (the message gives the number of open edges),
        not consistently wound, or encloses no volume.

    Attributes
    ----------
    vertices : ndarray, shape (n_vertices, 3)
    faces : ndarray, shape (n_faces, 3)
    normals : ndarray, shape (n_faces, 3)
        Outward unit normals (a, b, c) of the face planes (Eq. A-2).
    offsets : ndarray, shape (n_faces,)
        Plane offsets d, so that each face lies on ``a x + b y + c z - d = 0``.
    vertex_faces : ndarray of int, shape (n_vertices, max_valence)
        Faces around each vertex, padded with -1 (the "faces around v" of Algorithm 2, l. 24).
    vertex_tree : scipy.spatial.cKDTree
        k-d tree over the vertices for the filter of Eq. A-1.
    longest_edge : float
        Length of the longest mesh edge (m); bounds how far a face point is from its vertices.
    """

    def __init__(self, vertices, faces, *, name="<arrays>", axis_origin=None,
                 axis_direction=None):
        self.name = str(name)
        vertices = np.asarray(vertices, dtype=float)
        faces = np.asarray(faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
            raise ValueError(f"mesh {self.name}: vertices must be an (n >= 4, 3) array, "
                             f"got shape {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 4:
            raise ValueError(f"mesh {self.name}: faces must be an (n >= 4, 3) array, "
                             f"got shape {faces.shape}")
        # process=True merges coincident vertices (STL files store a triangle soup).
        tm = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
        self._check_closed(tm)
        if tm.volume < 0.0:
            # A closed mesh wound inwards: flip it so that normals point out of the sac.
            tm.invert()
        self._set_mesh(tm)
        self.axis_origin = None if axis_origin is None else _vector3(axis_origin, "axis_origin")
        self.axis_direction = None
        if axis_direction is not None:
            self.axis_direction = _unit(_vector3(axis_direction, "axis_direction"),
                                        "axis_direction")
        if (self.axis_origin is None) != (self.axis_direction is None):
            raise ValueError(f"mesh {self.name}: give both axis_origin and axis_direction "
                             "or neither")

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_file(cls, path, *, axis_origin=None, axis_direction=None):
        """Load an STL, OBJ or PLY surface with trimesh.

        Parameters
        ----------
        path : str or os.PathLike
            Mesh file.
        axis_origin, axis_direction : array_like, shape (3,), optional
            The sac axis if known (see :class:`AneurysmMesh`).

        Returns
        -------
        AneurysmMesh

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        ValueError
            If the file holds no single triangle mesh or the mesh is not closed.
        """
        path = Path(os.fspath(path))
        if not path.is_file():
            raise FileNotFoundError(f"aneurysm mesh file not found: {path}")
        try:
            loaded = trimesh.load(str(path), force="mesh", process=True)
        except Exception as exc:  # trimesh raises many types for malformed files
            raise ValueError(f"mesh file {path}: cannot be read as a triangle mesh ({exc})") \
                from exc
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ValueError(f"mesh file {path}: holds no triangle faces")
        return cls(loaded.vertices, loaded.faces, name=str(path), axis_origin=axis_origin,
                   axis_direction=axis_direction)

    def export(self, path):
        """Write the mesh to ``path`` (format from the suffix: .stl, .obj, .ply)."""
        self.trimesh.export(str(path))

    def _check_closed(self, tm):
        if len(tm.faces) == 0:
            raise ValueError(f"mesh {self.name}: no faces left after removing degenerate ones")
        if not tm.is_watertight:
            open_edges = trimesh.grouping.group_rows(tm.edges_sorted, require_count=1)
            raise ValueError(
                f"mesh {self.name} is not closed (not watertight): {len(open_edges)} open "
                f"edges (edges used by one face only); the coil could leave the sac through "
                f"the hole")
        if not tm.is_winding_consistent:
            raise ValueError(f"mesh {self.name}: face winding is inconsistent, so the "
                             "outward normals of Eq. A-2 are undefined")
        if abs(tm.volume) <= 0.0:
            raise ValueError(f"mesh {self.name}: encloses no volume")

    def _set_mesh(self, tm):
        self.trimesh = tm
        self.vertices = np.array(tm.vertices, dtype=float)
        self.faces = np.array(tm.faces, dtype=np.int64)
        self.normals = np.array(tm.face_normals, dtype=float)
        # d of Eq. A-2 from the first vertex of each face: a x + b y + c z - d = 0 on the face.
        self.offsets = np.einsum("ij,ij->i", self.normals, self.vertices[self.faces[:, 0]])
        self.vertex_faces = np.array(tm.vertex_faces, dtype=np.int64)
        self.vertex_tree = cKDTree(self.vertices)
        self.longest_edge = float(np.max(tm.edges_unique_length))
        self._triangles = self.vertices[self.faces]

    # -- queries ------------------------------------------------------------------------------

    @property
    def n_faces(self):
        """Number of wall faces."""
        return len(self.faces)

    @property
    def planes(self):
        """Face planes as rows ``(a, b, c, -d)``, so that ``[h 1] @ planes.T`` is Eq. A-2.

        With outward normals this is negative inside the sac; the clearance used by
        Algorithm 2 is its negative (see :meth:`plane_clearance`).
        """
        return np.column_stack([self.normals, -self.offsets])

    def plane_clearance(self, point, face_ids):
        """Distance of ``point`` to the planes of ``face_ids``, positive on the inner side.

        This is ``-d_F`` of Eq. A-2 with outward normals: the thesis compares d_F with the
        collision distance d_col (Algorithm 2, l. 25), which only makes sense for a distance
        that is positive inside the sac.
        """
        return self.offsets[face_ids] - self.normals[face_ids] @ point

    def winding_number(self, points):
        """Generalized winding number of each point (1 inside, 0 outside the closed mesh).

        Sum of the solid angles the faces subtend (Van Oosterom-Strackee formula), divided by
        4 pi; exact for a closed mesh and robust to how it is triangulated.
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        out = np.empty(len(points))
        chunk = max(1, _WINDING_CHUNK_ELEMENTS // max(1, self.n_faces))
        for start in range(0, len(points), chunk):
            p = points[start:start + chunk]
            rel = self._triangles[None, :, :, :] - p[:, None, None, :]  # (P, F, 3, 3)
            a, b, c = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
            la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
            numerator = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
            denominator = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc
                           + np.einsum("pfi,pfi->pf", a, c) * lb
                           + np.einsum("pfi,pfi->pf", b, c) * la)
            out[start:start + chunk] = np.arctan2(numerator, denominator).sum(axis=1) \
                / (2.0 * np.pi)
        return out

    def contains(self, points):
        """True for each point strictly inside the closed surface (winding number > 1/2)."""
        return self.winding_number(points) > 0.5

    def distance_to_surface(self, points):
        """Unsigned distance (m) from each point to the nearest wall face (trimesh, exact)."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        _, distance, _ = trimesh.proximity.closest_point_naive(self.trimesh, points)
        return np.asarray(distance, dtype=float)

    def signed_distance(self, points):
        """Distance (m) to the wall, positive inside the sac and negative outside."""
        distance = self.distance_to_surface(points)
        return np.where(self.contains(points), distance, -distance)

    def check_interior_point(self, point, clearance=0.0, what="point"):
        """Refuse a point that is outside the sac or closer than ``clearance`` to its wall.

        Parameters
        ----------
        point : array_like, shape (3,)
        clearance : float
            Required distance to the wall (m).
        what : str
            Name of the point in the message (e.g. "start point h_0").

        Raises
        ------
        ValueError
            Naming the point, its distance to the surface and the mesh.
        """
        point = _vector3(point, what)
        distance = float(self.distance_to_surface(point)[0])
        where = f"({point[0]:.6g}, {point[1]:.6g}, {point[2]:.6g}) m"
        if not bool(self.contains(point)[0]):
            raise ValueError(f"{what} {where} is outside the aneurysm mesh {self.name}, "
                             f"{distance * 1e3:.4g} mm from its surface")
        if distance < clearance:
            raise ValueError(f"{what} {where} is inside the aneurysm mesh {self.name} but only "
                             f"{distance * 1e3:.4g} mm from its wall, less than the required "
                             f"{clearance * 1e3:.4g} mm")

    def axial_coordinate(self, points):
        """Coordinate of each point along the sac axis, measured from ``axis_origin`` (m)."""
        self._require_axis()
        points = np.atleast_2d(np.asarray(points, dtype=float))
        return (points - self.axis_origin) @ self.axis_direction

    def cross_section_diameter(self, axial):
        """Equivalent diameter ``2 sqrt(A / pi)`` of the sac section at axial coordinates (m).

        The section is the mesh cut by the plane normal to the sac axis (trimesh), its area
        that of the polygons shapely forms from the cut segments; NaN where the plane misses
        the mesh.
        """
        self._require_axis()
        axial = np.atleast_1d(np.asarray(axial, dtype=float))
        a = self.axis_direction
        u = _unit(np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))]), "section basis")
        w = np.cross(a, u)
        diameters = np.full(axial.shape, np.nan)
        for i, z in enumerate(axial):
            origin = self.axis_origin + z * a
            segments = trimesh.intersections.mesh_plane(self.trimesh, a, origin)
            if len(segments) < 3:
                continue
            rel = segments - origin
            # Rounding to 1e-10 m joins the end points two faces compute for a shared edge.
            planar = np.round(np.stack([rel @ u, rel @ w], axis=-1), 10)
            area = sum(p.area for p in polygonize([LineString(s) for s in planar]))
            if area > 0.0:
                diameters[i] = 2.0 * np.sqrt(area / np.pi)
        return diameters

    def _require_axis(self):
        if self.axis_direction is None:
            raise ValueError(f"mesh {self.name} has no sac axis; pass axis_origin and "
                             "axis_direction when loading it")

    def __repr__(self):
        return (f"AneurysmMesh(name={self.name!r}, n_vertices={len(self.vertices)}, "
                f"n_faces={self.n_faces})")


# -- generators ---------------------------------------------------------------------------------


def frustum(neck_center, dome_center, neck_radius, dome_radius, *, n_angular=48, n_axial=None,
            reference_direction=None, name=None):
    """Truncated cone closed by two flat caps (a cylinder when the radii are equal).

    Parameters
    ----------
    neck_center, dome_center : array_like, shape (3,)
        Centres of the two end caps (m); the sac axis runs from the first to the second.
    neck_radius, dome_radius : float
        Radii of the circular ends (m), both > 0.
    n_angular : int
        Vertices per circle (even, >= 8): with an even count the directions at angles 0 and
        pi lie in the plane spanned by the axis and ``reference_direction``.
    n_axial : int, optional
        Rings along the side; by default chosen so that side faces are about as long as wide.
    reference_direction : array_like, shape (3,), optional
        Direction of the first vertex of each circle (its part normal to the axis is used).
    name : str, optional
        Name of the mesh for messages.

    Returns
    -------
    AneurysmMesh
    """
    neck_center = _vector3(neck_center, "neck_center")
    dome_center = _vector3(dome_center, "dome_center")
    axis = dome_center - neck_center
    length = float(np.linalg.norm(axis))
    if length <= 0.0:
        raise ValueError("neck_center and dome_center must differ")
    for label, value in (("neck_radius", neck_radius), ("dome_radius", dome_radius)):
        if not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"{label} must be > 0 m, got {value}")
    n_angular = _check_n_angular(n_angular)
    spacing = 2.0 * np.pi * max(neck_radius, dome_radius) / n_angular
    slant = float(np.hypot(length, dome_radius - neck_radius))
    if n_axial is None:
        n_axial = max(1, int(np.ceil(slant / spacing)))
    if int(n_axial) != n_axial or n_axial < 1:
        raise ValueError(f"n_axial must be an integer >= 1, got {n_axial}")
    fraction = np.linspace(0.0, 1.0, int(n_axial) + 1)
    axial = fraction * length
    radius = neck_radius + fraction * (dome_radius - neck_radius)
    vertices, faces = _surface_of_revolution(axial, radius, neck_center, axis / length,
                                             reference_direction, n_angular, spacing)
    if name is None:
        name = (f"frustum(r_neck={neck_radius:.4g} m, r_dome={dome_radius:.4g} m, "
                f"length={length:.4g} m)")
    return AneurysmMesh(vertices, faces, name=name, axis_origin=neck_center,
                        axis_direction=axis)


def conical_sac(c_wall=C_WALL, *, n_angular=48, n_axial=None):
    """Conical sac of thesis Fig. 3-1 whose bending-plane section is the polygon C_wall.

    The sac is a frustum: its axis runs from the neck midpoint to the dome midpoint of C_wall,
    its circular ends have the neck and dome widths as diameters, and flat caps close it. The
    circle vertices at angles 0 and pi lie in the plane z = 0, so the section of the mesh by
    z = 0 is exactly C_wall.

    Parameters
    ----------
    c_wall : array_like, shape (4, 2)
        Wall polygon in the plane z = 0 (m): dome-left, neck-left, neck-right, dome-right.
    n_angular, n_axial : int
        Angular and axial resolution (see :func:`frustum`); the defaults give about 3300 faces.

    Returns
    -------
    AneurysmMesh

    Raises
    ------
    ValueError
        If C_wall is not an isosceles trapezoid (neck and dome edges normal to the axis and
        centred on it), since no circular frustum then has it as its section.
    """
    c_wall = np.asarray(c_wall, dtype=float)
    if c_wall.shape != (4, 2) or not np.all(np.isfinite(c_wall)):
        raise ValueError(f"c_wall must be 4 finite (x, y) points, got shape {c_wall.shape}")
    dome_left, neck_left, neck_right, dome_right = c_wall
    neck_mid = 0.5 * (neck_left + neck_right)
    dome_mid = 0.5 * (dome_left + dome_right)
    axis = dome_mid - neck_mid
    length = float(np.linalg.norm(axis))
    if length <= 0.0:
        raise ValueError("c_wall: neck and dome midpoints coincide")
    axis /= length
    # In-plane normal of the axis pointing from the left to the right side.
    across = np.array([axis[1], -axis[0]])
    if (neck_right - neck_left) @ across < 0.0:
        across = -across
    neck_radius = 0.5 * float(np.linalg.norm(neck_right - neck_left))
    dome_radius = 0.5 * float(np.linalg.norm(dome_right - dome_left))
    expected = np.array([dome_mid - dome_radius * across, neck_mid - neck_radius * across,
                         neck_mid + neck_radius * across, dome_mid + dome_radius * across])
    deviation = float(np.max(np.linalg.norm(expected - c_wall, axis=1)))
    if deviation > 1e-6 * length:
        raise ValueError(f"c_wall is not an isosceles trapezoid about the neck-dome axis "
                         f"(a vertex is {deviation:.3g} m off), so it is not the section of "
                         f"a circular frustum")
    return frustum(np.append(neck_mid, 0.0), np.append(dome_mid, 0.0), neck_radius,
                   dome_radius, n_angular=n_angular, n_axial=n_axial,
                   reference_direction=np.append(across, 0.0),
                   name=f"conical_sac(C_wall, n_angular={n_angular})")


def closed_cylinder(radius, length, *, origin=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0),
                    n_angular=48, n_axial=None):
    """Straight cylinder of ``radius`` and ``length`` closed by flat caps.

    Parameters
    ----------
    radius, length : float
        Radius and length (m).
    origin : array_like, shape (3,)
        Centre of the first cap (the "neck").
    axis : array_like, shape (3,)
        Direction of the cylinder axis.
    n_angular, n_axial : int
        Resolution (see :func:`frustum`).

    Returns
    -------
    AneurysmMesh
    """
    if not np.isfinite(length) or length <= 0.0:
        raise ValueError(f"length must be > 0 m, got {length}")
    origin = _vector3(origin, "origin")
    direction = _unit(_vector3(axis, "axis"), "axis")
    return frustum(origin, origin + length * direction, radius, radius, n_angular=n_angular,
                   n_axial=n_axial,
                   name=f"closed_cylinder(radius={radius:.4g} m, length={length:.4g} m)")


def dome_on_neck_sac(neck_radius, neck_length, dome_radius, dome_height=None, *,
                     origin=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), n_angular=48):
    """Spherical or ellipsoidal dome on a cylindrical neck, closed by a flat cap at the neck.

    The dome is the part of the ellipsoid of revolution with equatorial semi-axis
    ``dome_radius`` and polar semi-axis ``dome_height`` beyond the circle where its radius
    equals ``neck_radius``; that circle is the top of the neck cylinder.

    Parameters
    ----------
    neck_radius, neck_length : float
        Neck cylinder radius and length (m).
    dome_radius : float
        Equatorial semi-axis of the dome (m), >= ``neck_radius``.
    dome_height : float, optional
        Polar semi-axis (m); ``dome_radius`` by default (a sphere).
    origin, axis : array_like, shape (3,)
        Centre of the neck cap and direction from the neck towards the dome.
    n_angular : int
        Vertices per circle (even, >= 8).

    Returns
    -------
    AneurysmMesh
    """
    if dome_height is None:
        dome_height = dome_radius
    for label, value in (("neck_radius", neck_radius), ("neck_length", neck_length),
                         ("dome_radius", dome_radius), ("dome_height", dome_height)):
        if not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"{label} must be > 0 m, got {value}")
    if dome_radius < neck_radius:
        raise ValueError(f"dome_radius ({dome_radius} m) must be >= neck_radius "
                         f"({neck_radius} m)")
    n_angular = _check_n_angular(n_angular)
    origin = _vector3(origin, "origin")
    direction = _unit(_vector3(axis, "axis"), "axis")
    spacing = 2.0 * np.pi * dome_radius / n_angular
    # Neck side, then the ellipse z = z_c + c sin(beta), r = R cos(beta) up to the apex.
    neck_axial = np.linspace(0.0, neck_length, max(1, int(np.ceil(neck_length / spacing))) + 1)
    beta_0 = -np.arccos(neck_radius / dome_radius)
    z_centre = neck_length + dome_height * np.sin(-beta_0)
    n_dome = max(2, int(np.ceil(0.5 * (np.pi / 2 - beta_0) * (dome_radius + dome_height)
                                / spacing)))
    beta = np.linspace(beta_0, np.pi / 2, n_dome + 1)[1:]
    axial = np.concatenate([neck_axial, z_centre + dome_height * np.sin(beta)])
    radius = np.concatenate([np.full(neck_axial.shape, float(neck_radius)),
                             dome_radius * np.cos(beta)])
    radius[-1] = 0.0  # the apex
    vertices, faces = _surface_of_revolution(axial, radius, origin, direction, None, n_angular,
                                             spacing)
    return AneurysmMesh(vertices, faces, axis_origin=origin, axis_direction=direction,
                        name=(f"dome_on_neck_sac(r_neck={neck_radius:.4g} m, "
                              f"r_dome={dome_radius:.4g} m)"))


def _surface_of_revolution(axial, radius, origin, axis, reference_direction, n_angular,
                           spacing):
    """Vertices and outward faces of the closed surface of revolution of a profile.

    The profile is ``(axial[k], radius[k])``; a zero radius at the last point is an apex, a
    positive radius at an end is closed by a flat cap meshed in concentric rings (so that no
    cap face is much larger than ``spacing``).
    """
    if reference_direction is None:
        # Any direction normal to the axis; the least aligned basis vector keeps it well posed.
        reference_direction = np.eye(3)[int(np.argmin(np.abs(axis)))]
    reference_direction = _vector3(reference_direction, "reference_direction")
    u = reference_direction - (reference_direction @ axis) * axis
    u = _unit(u, "reference_direction (normal to the axis)")
    w = np.cross(axis, u)
    angles = 2.0 * np.pi * np.arange(n_angular) / n_angular
    circle = np.outer(np.cos(angles), u) + np.outer(np.sin(angles), w)  # (n_angular, 3)
    # Exact zeros keep the ring vertices at 0 and pi in the reference plane (z = 0 for C_wall).
    circle[np.abs(circle) < 1e-15] = 0.0

    vertices = []
    faces = []

    def add_ring(z, r):
        start = sum(len(v) for v in vertices)
        vertices.append(origin + z * axis + r * circle)
        return start + np.arange(n_angular)

    def add_point(z):
        start = sum(len(v) for v in vertices)
        vertices.append((origin + z * axis)[None, :])
        return start

    def band(lower, upper):
        # Quad (lower_j, lower_j+1, upper_j+1, upper_j) as two triangles, outward normals.
        lower_next, upper_next = np.roll(lower, -1), np.roll(upper, -1)
        faces.append(np.column_stack([lower, lower_next, upper_next]))
        faces.append(np.column_stack([lower, upper_next, upper]))

    def fan(ring, apex, flip):
        ring_next = np.roll(ring, -1)
        tri = np.column_stack([ring, ring_next, np.full(n_angular, apex)])
        faces.append(tri[:, ::-1] if flip else tri)

    def cap(ring, z, r, flip):
        # Flat disc in concentric rings down to the centre. band(outer, inner) faces +axis;
        # flip=True (the cap at the start of the profile) faces -axis.
        n_rings = max(1, int(np.ceil(r / spacing)))
        outer = ring
        for m in range(1, n_rings):
            inner = add_ring(z, r * (n_rings - m) / n_rings)
            band(*((inner, outer) if flip else (outer, inner)))
            outer = inner
        fan(outer, add_point(z), flip)

    rings = [add_ring(z, r) for z, r in zip(axial[:-1], radius[:-1])]
    apex = radius[-1] <= 0.0
    rings.append(add_point(axial[-1]) if apex else add_ring(axial[-1], radius[-1]))
    for lower, upper in zip(rings[:-2], rings[1:-1]):
        band(lower, upper)
    if apex:
        fan(rings[-2], rings[-1], flip=False)
    else:
        band(rings[-2], rings[-1])
        cap(rings[-1], axial[-1], radius[-1], flip=False)
    cap(rings[0], axial[0], radius[0], flip=True)
    return np.vstack(vertices), np.vstack(faces)


def _check_n_angular(n_angular):
    if int(n_angular) != n_angular or n_angular < 8 or n_angular % 2:
        raise ValueError(f"n_angular must be an even integer >= 8, got {n_angular}")
    return int(n_angular)


def _vector3(value, label):
    vector = np.asarray(value, dtype=float).reshape(-1)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"{label} must be a finite 3-vector, got {value!r}")
    return vector


def _unit(vector, label):
    norm = float(np.linalg.norm(vector))
    if norm <= 1e-12:
        raise ValueError(f"{label} must be a non-zero vector, got {vector!r}")
    return vector / norm
