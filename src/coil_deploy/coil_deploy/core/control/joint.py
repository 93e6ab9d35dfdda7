"""Augmented energy-shaping joint controller (Eqs. 3-8, 3-9, 3-12, 3-15..3-18, corrected).

Every control step: target tip x* from F*, t_c and w (Eq. 3-9, errata 20), joint target
q* by inverse kinematics (Eq. 3-12, errata 10), torques
Q = K q* + beta(q0) + g(q*) - J(q)^T f with f = k_s DeltaL(q) u (errata 11), and the
model-based force estimate F_e,est = k_s min(DeltaL(q), 0) (Eq. 3-16).
On a break the targets freeze: the same law keeps running on the frozen q*, so the
torque does not jump.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from coil_deploy.core.model.dynamics import gravity_torque, gravity_hessian
from coil_deploy.core.model.kinematics import IKResult, exact_key, inverse_kinematics
from coil_deploy.core.model.catheter import Model


def target_tip(model: Model, f_star: float, t_c: float, w: float = 0.0) -> tuple[float,
                                                                                  float]:
    """x* = e - (DeltaL* + t_c + Delta_l0 + delta_max) n_perp (Eqs. 3-8, 3-9).

    DeltaL* = F* (1/k_e + 1/k_c) < 0 for compression. The target does not depend on w:
    the contact point is fixed in the world; w enters through the inverse kinematics.
    """
    dL = f_star * (1.0 / model.k_e + 1.0 / model.k_c)                   # Eq. 3-8
    reach = dL + t_c + model.dl0 + model.delta_max
    npx, npy = model.n_perp
    return model.xe - reach * npx, model.ye - reach * npy               # Eq. 3-9


def compression(model: Model, q1: float, q2: float, t_c: float, w: float) -> tuple[
        float, float, float]:
    """DeltaL(q) = rho(q) - (t_c + Delta_l0 + delta_max) and the unit vector u (errata 11)."""
    l = model.l
    lw = l + w
    tx = model.x0 + lw * model.cos_q0 + l * (math.cos(q1) + math.cos(q2))
    ty = model.y0 + lw * model.sin_q0 + l * (math.sin(q1) + math.sin(q2))
    rx, ry = model.xe - tx, model.ye - ty
    rho = math.hypot(rx, ry)
    return rho - (t_c + model.dl0 + model.delta_max), rx / rho, ry / rho


class JointCommand(NamedTuple):
    """One output of the joint controller (a NamedTuple: built every control tick)."""

    tau: tuple[float, float]          # tendon torques (N m)
    target: tuple[float, float]       # x* (m)
    q_star: tuple[float, float]       # absolute joint targets (rad)
    force_estimate: float             # F_e,est (N, <= 0)
    force_direction: tuple[float, float]   # u: tip -> contact point
    ik: IKResult | None               # None while frozen


class JointController:
    """State: the frozen target after a break. Everything else is recomputed each step."""

    def __init__(self, model: Model, f_star: float) -> None:
        self.model = model
        self.f_star = f_star
        self.frozen: tuple[tuple[float, float], tuple[float, float]] | None = None
        # x*, its IK and Q_free depend on (t_c, w) only: kept while they repeat (a base
        # standing still, no growth)
        self._free_key: tuple | None = None
        self._free: tuple = ()

    def update(self, q1: float, q2: float, w: float, t_c: float, broken: bool) -> JointCommand:
        """Torques for measured absolute angles (q1, q2), base displacement w and t_c."""
        m = self.model
        ik = None
        if broken and self.frozen is not None:
            target, (qs1, qs2) = self.frozen
            tau1, tau2 = self._q_free(qs1, qs2)
        else:
            key = exact_key(t_c, w)
            if key == self._free_key:
                target, ik, tau1, tau2 = self._free
            else:
                target = target_tip(m, self.f_star, t_c, w)
                ik = inverse_kinematics(m, target[0], target[1], w)
                tau1, tau2 = self._q_free(ik.q1, ik.q2)
                self._free_key, self._free = key, (target, ik, tau1, tau2)
            qs1, qs2 = ik.q1, ik.q2
            if broken:
                self.frozen = (target, (qs1, qs2))
        # Q_F = -J(q)^T f, f = k_s DeltaL(q) u, zero without compression (errata 11)
        dL, ux, uy = compression(m, q1, q2, t_c, w)
        fe = m.k_s * dL if dL < 0.0 else 0.0
        l = m.l
        tau1 -= fe * l * (-math.sin(q1) * ux + math.cos(q1) * uy)
        tau2 -= fe * l * (-math.sin(q2) * ux + math.cos(q2) * uy)
        return JointCommand(tau=(tau1, tau2), target=target, q_star=(qs1, qs2),
                            force_estimate=fe, force_direction=(ux, uy), ik=ik)

    def _q_free(self, qs1: float, qs2: float) -> tuple[float, float]:
        """Q_free = K q* + beta(q0) + g(q*) (Eq. 3-15, errata 1)."""
        m = self.model
        g1, g2 = gravity_torque(m, qs1, qs2)
        return m.k * (2.0 * qs1 - qs2 - m.q0) + g1, m.k * (qs2 - qs1) + g2


def stiffness_check(model: Model, q1: float, q2: float) -> tuple[float, float]:
    """Eigenvalues of K + dg/dq at q* (errata 12): both must be positive for stability.

    The thesis's lambda_min(K) >= k_g (Eq. 3-21) fails with the symmetric K; positive
    definiteness of the Hessian of the shaped potential (Eq. 3-23) is what Theorem 3.1 uses.
    """
    k = model.k
    (h11, _), (_, h22) = gravity_hessian(model, q1, q2)
    a, b, c = 2.0 * k + h11, -k, k + h22
    mean, diff = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    return mean - diff, mean + diff
