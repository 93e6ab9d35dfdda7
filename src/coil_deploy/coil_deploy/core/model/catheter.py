"""Model constants of the catheter-coil-wall system (Table 3-1, corrected by errata.md).

``Model`` holds plain floats so that the inner loop (dynamics.py, 1 kHz RK4) reads
attributes without numpy overhead. It is built from validated scenario values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from coil_deploy.core.errors import ScenarioError
from coil_deploy.core.params.views import params


@dataclass(frozen=True)
class Model:
    """Constants of the PRB 2R catheter, the coil and the wall.

    Symbols follow the thesis: q0 base angle, (x0, y0) base point at w = 0, l = L/3 link
    length, m link mass, k, d joint stiffness and damping, k_c, d_c coil spring and damper,
    dl0 = Delta_l0, k_e wall stiffness, delta_max indentation depth of the contact point
    e = (xe, ye), n_perp the unit vector of Eq. 3-9, q_max the bend limit.
    """

    q0: float
    x0: float
    y0: float
    l: float
    m: float
    k: float
    d: float
    g: float
    k_c: float
    d_c: float
    dl0: float
    k_e: float
    delta_max: float
    xe: float
    ye: float
    nx: float
    ny: float
    q_max: float
    wall: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        # Constants the per-tick code reads, computed once as it computed them each time
        # (cos q0, sin q0, m g l): the same floats, fewer calls
        object.__setattr__(self, 'cos_q0', math.cos(self.q0))
        object.__setattr__(self, 'sin_q0', math.sin(self.q0))
        object.__setattr__(self, 'mgl', self.m * self.g * self.l)

    @property
    def inertia(self) -> float:
        """Link inertia about its centre, m l^2 / 12 (errata 8)."""
        return self.m * self.l * self.l / 12.0

    @property
    def c0(self) -> tuple[float, float]:
        return math.cos(self.q0), math.sin(self.q0)

    @property
    def n_perp(self) -> tuple[float, float]:
        """n_perp = [[0, -1], [1, 0]] n (Eq. 3-9)."""
        return -self.ny, self.nx

    @property
    def k_s(self) -> float:
        """Series stiffness of coil and wall, 1 / (1/k_e + 1/k_c) (Eq. 3-8)."""
        return 1.0 / (1.0 / self.k_e + 1.0 / self.k_c)

    def base_point(self, w: float) -> tuple[float, float]:
        """b = (x0, y0) + w (cos q0, sin q0) (Eq. 4-1)."""
        return self.x0 + w * math.cos(self.q0), self.y0 + w * math.sin(self.q0)


def model_from_values(values: Mapping[str, Any]) -> Model:
    """Build the Model from validated scenario values (see params.SPECS)."""
    p = params(values)
    nx, ny = p.model.contact_plane
    norm = math.hypot(nx, ny)
    if norm < 1e-12:
        raise ScenarioError("parameter 'model.contact_plane' is a zero vector")
    flat = p.model.wall_polygon
    wall = tuple((flat[i], flat[i + 1]) for i in range(0, len(flat), 2))
    x0, y0 = p.model.base_position
    xe, ye = p.model.contact_point
    return Model(
        q0=p.model.base_angle, x0=x0, y0=y0,
        l=p.model.catheter_length / 3.0, m=p.model.link_mass,
        k=p.model.joint_stiffness, d=p.model.joint_damping,
        g=p.model.gravity, k_c=p.model.coil_stiffness,
        d_c=p.model.coil_damping, dl0=p.model.coil_rest_length,
        k_e=p.model.wall_stiffness, delta_max=p.model.max_indentation,
        xe=xe, ye=ye, nx=nx / norm, ny=ny / norm, q_max=p.model.max_bend, wall=wall)
