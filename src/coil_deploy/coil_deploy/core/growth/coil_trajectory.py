"""Geometric coil deployment, thesis Appendix A-1, Algorithm 2 (``predict_coil_trajectory``).

The coil is a chain of ``n_coil`` virtual segments of length Delta_l. Each new head segment turns
by the preshape angle Delta_theta about the helix axis; while the head would come closer than
d_col to the aneurysm wall it turns on by Delta_theta (at most i_max tries). The winding angle
phi, the elevation of the segments above the plane normal to the helix axis, follows the mean
turn of the last n_prev segments (Eq. A-3), so that a coil squeezed by a narrow sac turns faster
and climbs faster. The growth rate of Eq. A-5 is computed from phi in
:mod:`coil_deploy.core.growth.geometric`.

Choices the thesis leaves open are stated in comments beside the equation they concern and
summarised here:

* Eq. A-4, ``R(phi) R(theta) v``: theta is the azimuth about the helix axis, phi the elevation
  of the segment above the plane normal to it, applied in the azimuthal frame, i.e.
  ``d = cos(phi) (cos(theta) e1 + sin(theta) e2) + sin(phi) a``. With fixed-axis rotations
  (the literal product) the elevation would vary with theta and Eq. A-5 would not be the axial
  growth rate; with this reading every segment advances exactly ``Delta_l sin(phi)`` along the
  axis, which is what Eq. A-5 states.
* The helix axis ``a`` is an input (the thesis has it implicitly as the z-axis of R(.)); it is
  the direction in which the coil grows. ``e1`` is the initial direction's part normal to it.
* Eq. A-3: the sum runs over the last n_prev turns ``k = i - n_prev + 1 .. i`` (the printed
  upper limit n_prev is a typo; n_prev terms are averaged). Before n_prev turns exist, phi is
  the elevation of the initial direction.
* Delta_theta_k is the whole turn of segment k: the preshape turn (l. 38) plus the collision
  turns (l. 26), ``Delta_theta_k = (1 + m_k) Delta_theta``; for the first segment the preshape
  turn counts as already taken by the initial direction.
* Line 16 ``C_col is True or k < i_max`` is read as ``and``; i_max counts the collision checks
  of one segment, so a segment is stuck when i_max directions in a row all collide.
* Line 12 appends h_0 + v unchecked; here the first segment goes through the same collision
  search as the others, so no head is ever unchecked.
* Line 42 appends the head that passed the check; the turn of l. 38 and the phi of l. 40 apply
  to the next segment, whose head is checked in the next iteration.
* Eq. A-2 with outward normals is negative inside the sac; the clearance compared with d_col is
  its negative, the distance to the face plane on the inner side.
* Eq. A-1 filters vertices, not faces: a face within d_col of the head could have all its
  vertices farther than w_col. The filter cannot miss such a face, nor a face the segment has
  crossed, when ``w_col >= max(d_col, Delta_l) + longest mesh edge``; smaller w_col are refused.
  With that, every head is inside the mesh and at least d_col from every face.
* Only wall collisions are resolved, as in Algorithm 2; self-collisions of the coil (which the
  text of Section 2-3-2 mentions) are not in the algorithm and are not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .aneurysm_mesh import AneurysmMesh

__all__ = ["CoilStuckError", "CoilTrajectory", "predict_coil_trajectory"]


class CoilStuckError(RuntimeError):
    """The coil found no collision-free direction (Algorithm 2, l. 35-36).

    Attributes
    ----------
    segment : int
        Index i (1-based) of the segment that could not be placed.
    position : ndarray, shape (3,)
        Position of the coil head h_{i-1} the segment should start from (m).
    i_max : int
        Number of directions tried.
    """

    def __init__(self, segment, n_coil, position, i_max, d_col):
        self.segment = int(segment)
        self.position = np.array(position, dtype=float)
        self.i_max = int(i_max)
        x, y, z = self.position
        super().__init__(
            f"coil stuck at segment {self.segment} of {n_coil}: none of the i_max = {i_max} "
            f"head directions tried from h_{self.segment - 1} = ({x:.6g}, {y:.6g}, {z:.6g}) m "
            f"keeps d_col = {d_col * 1e3:.4g} mm from the aneurysm wall")


@dataclass(frozen=True)
class CoilTrajectory:
    """Result of Algorithm 2: the coil heads and the angles that produced them.

    Attributes
    ----------
    heads : ndarray, shape (n_coil + 1, 3)
        Coil head positions h_0 .. h_n (m).
    theta : ndarray, shape (n_coil,)
        Azimuth of each segment about the helix axis (rad).
    turn : ndarray, shape (n_coil,)
        Turn Delta_theta_k of each segment, preshape plus collision turns (rad).
    phi : ndarray, shape (n_coil,)
        Winding angle (elevation above the plane normal to the helix axis) of each segment.
    collision_rotations : ndarray of int, shape (n_coil,)
        Extra Delta_theta turns each segment needed to clear the wall.
    delta_l : float
        Segment length Delta_l (m).
    helix_axis : ndarray, shape (3,)
        Unit vector along which the helix grows.
    d_col : float
        Collision distance used (m).
    """

    heads: np.ndarray
    theta: np.ndarray
    turn: np.ndarray
    phi: np.ndarray
    collision_rotations: np.ndarray
    delta_l: float
    helix_axis: np.ndarray
    d_col: float

    @property
    def n_coil(self):
        """Number of segments."""
        return len(self.phi)

    @property
    def injected_length(self):
        """Injected coil length at each head, ``i Delta_l`` (m), shape (n_coil + 1,)."""
        return self.delta_l * np.arange(self.n_coil + 1)

    @property
    def helix_length(self):
        """Extent of the coil along the helix axis at each head (m), shape (n_coil + 1,).

        Every segment climbs ``Delta_l sin(phi) >= 0`` along the axis (Eq. A-4), so the extent
        of the first i segments is the axial coordinate of h_i relative to h_0.
        """
        return (self.heads - self.heads[0]) @ self.helix_axis


def predict_coil_trajectory(mesh, delta_theta, h_0, direction, delta_l, n_coil, d_col, w_col,
                            i_max, *, alpha, n_prev, helix_axis=None):
    """Predict the trajectory of a helical coil deployed in the sac (Algorithm 2).

    Parameters
    ----------
    mesh : AneurysmMesh
        Closed wall mesh: vertices V and faces F (Eq. A-2).
    delta_theta : float
        Helix preshape Delta_theta, the turn per segment of the unconstrained coil (rad), in
        (0, pi]. The free loop radius is about ``delta_l / delta_theta``; the coil follows the
        wall when that exceeds the sac radius.
    h_0 : array_like, shape (3,)
        Start point of the deployment (m); inside the mesh, at least d_col from the wall.
    direction : array_like, shape (3,)
        Initial coil direction (the ``v`` of l. 11). Its part normal to the helix axis is the
        reference azimuth theta = 0, its elevation the winding angle phi before Eq. A-3 applies;
        it must not point backwards along the axis (elevation in [0, pi/2)).
    delta_l : float
        Virtual segment length Delta_l (m).
    n_coil : int
        Number of virtual segments.
    d_col : float
        Collision distance d_col (m): every head keeps at least this distance to the wall.
    w_col : float
        Potential-collision distance w_col (m) of the vertex filter (Eq. A-1); at least
        ``max(d_col, delta_l) + mesh.longest_edge`` so that the filter misses no face.
    i_max : int
        Maximum number of path-search iterations (collision checks) per segment.
    alpha : float
        Factor alpha of Eq. A-3 (> 0). A coil wound on a wall of any radius advances about
        ``2 pi alpha delta_l`` along the axis per loop.
    n_prev : int
        Number of past segments the turn is averaged over (Eq. A-3).
    helix_axis : array_like, shape (3,), optional
        Direction in which the helix grows; the mesh's sac axis (neck towards dome) if omitted.

    Returns
    -------
    CoilTrajectory

    Raises
    ------
    ValueError
        For an invalid argument, a start point outside the mesh or nearer than d_col to the
        wall, or a winding angle that reaches pi/2 (alpha too large).
    CoilStuckError
        When a segment finds no collision-free direction within i_max tries.
    """
    if not isinstance(mesh, AneurysmMesh):
        raise ValueError(f"mesh must be an AneurysmMesh, got {type(mesh).__name__}")
    delta_theta = _positive(delta_theta, "delta_theta")
    if delta_theta > np.pi:
        raise ValueError(f"delta_theta must be in (0, pi] rad, got {delta_theta}")
    delta_l = _positive(delta_l, "delta_l")
    d_col = _positive(d_col, "d_col")
    w_col = _positive(w_col, "w_col")
    alpha = _positive(alpha, "alpha")
    n_coil = _count(n_coil, "n_coil")
    i_max = _count(i_max, "i_max")
    n_prev = _count(n_prev, "n_prev")
    w_col_min = max(d_col, delta_l) + mesh.longest_edge
    if w_col < w_col_min:
        raise ValueError(
            f"w_col = {w_col:.6g} m is too small for mesh {mesh.name}: the vertex filter of "
            f"Eq. A-1 can miss a colliding face unless w_col >= max(d_col, delta_l) + longest "
            f"edge = {w_col_min:.6g} m")
    if helix_axis is None:
        if mesh.axis_direction is None:
            raise ValueError(f"mesh {mesh.name} has no sac axis: pass helix_axis")
        helix_axis = mesh.axis_direction
    a = _unit(helix_axis, "helix_axis")
    start_direction = _unit(direction, "direction")
    sin_phi_0 = float(start_direction @ a)
    radial = start_direction - sin_phi_0 * a
    if sin_phi_0 < 0.0 or np.linalg.norm(radial) < 1e-9:
        raise ValueError(f"direction {np.asarray(direction).tolist()} must have elevation in "
                         f"[0, pi/2) above the plane normal to the helix axis {a.tolist()}")
    e1 = radial / np.linalg.norm(radial)
    e2 = np.cross(a, e1)  # theta grows counterclockwise about a
    h_0 = np.asarray(h_0, dtype=float).reshape(-1)
    mesh.check_interior_point(h_0, d_col, what="start point h_0")

    tree, vertex_faces = mesh.vertex_tree, mesh.vertex_faces
    normals, offsets = mesh.normals, mesh.offsets

    def clear_of_wall(head):
        # Eq. A-1: wall vertices within w_col of the head (closed ball; measure-zero change).
        near = tree.query_ball_point(head, w_col)
        if not near:
            return True  # l. 20-21: no wall nearby, no collision
        faces = vertex_faces[near].ravel()
        faces = faces[faces >= 0]
        # Eq. A-2: plane distances of the faces around the near vertices (inner side > 0);
        # l. 25: a collision when any is smaller than d_col.
        return float(np.min(offsets[faces] - normals[faces] @ head)) >= d_col

    heads = np.empty((n_coil + 1, 3))
    heads[0] = h_0
    theta_of = np.empty(n_coil)
    turn = np.empty(n_coil)
    phi_of = np.empty(n_coil)
    rotations = np.zeros(n_coil, dtype=np.int64)
    theta = 0.0
    phi = float(np.arcsin(sin_phi_0))
    for i in range(1, n_coil + 1):
        tail = heads[i - 1]
        cos_phi, sin_phi = np.cos(phi), np.sin(phi)
        checks = 0
        while True:  # l. 16 with "and": search while colliding and fewer than i_max tries
            checks += 1
            # Eq. A-4: h_i = h_{i-1} + R(phi) R(theta) v, phi applied in the azimuthal frame.
            head = tail + delta_l * (cos_phi * (np.cos(theta) * e1 + np.sin(theta) * e2)
                                     + sin_phi * a)
            if clear_of_wall(head):
                break
            if checks >= i_max:  # l. 35-36
                raise CoilStuckError(i, n_coil, tail, i_max, d_col)
            theta += delta_theta  # l. 26-27: rotate theta with Delta_theta, new orientation
        k = i - 1
        heads[i] = head
        theta_of[k] = theta
        phi_of[k] = phi
        rotations[k] = checks - 1
        turn[k] = checks * delta_theta  # Delta_theta_k = theta_k - theta_{k-1}
        theta += delta_theta  # l. 38: preshape turn of the next segment
        if i >= n_prev:  # l. 39-40, Eq. A-3 over the last n_prev turns
            phi = alpha * float(np.mean(turn[i - n_prev:i]))
            if phi >= 0.5 * np.pi:
                raise ValueError(
                    f"winding angle phi = {phi:.4g} rad reached pi/2 after segment {i} "
                    f"(Eq. A-3): alpha = {alpha} is too large for this coil in mesh "
                    f"{mesh.name}")
    return CoilTrajectory(heads=heads, theta=theta_of, turn=turn, phi=phi_of,
                          collision_rotations=rotations, delta_l=delta_l, helix_axis=a,
                          d_col=d_col)


def _positive(value, label):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a number, got {value!r}") from None
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{label} must be finite and > 0, got {value}")
    return value


def _count(value, label):
    try:
        whole = int(value) == value
    except (TypeError, ValueError):
        whole = False
    if isinstance(value, bool) or not whole or value < 1:
        raise ValueError(f"{label} must be an integer >= 1, got {value!r}")
    return int(value)


def _unit(value, label):
    vector = np.asarray(value, dtype=float).reshape(-1)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"{label} must be a finite 3-vector, got {value!r}")
    norm = float(np.linalg.norm(vector))
    if norm <= 1e-12:
        raise ValueError(f"{label} must be non-zero, got {value!r}")
    return vector / norm
