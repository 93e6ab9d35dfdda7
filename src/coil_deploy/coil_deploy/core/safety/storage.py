"""The storage function of errata 13, watched from the measurements.

Along the closed loop with a fixed target q*, errata 13's storage function
    V = 1/2 psidot^T M psidot + 1/2 qt^T K qt + G(q) - G(q*) - g(q*)^T qt
        + 1/2 k_c Delta_l^2 + 1/2 k_e delta^2 [delta < 0] - 1/2 k_s min(DeltaL(q), 0)^2
satisfies dV/dt = -psidot^T diag(D, d_c) psidot <= 0: energy shaping cannot add energy.
A rise means energy enters from where it must not (a wrong gain or sign, a disturbance,
a sensor lying about the bends).

The supervisor measures only the bends (FBG), not the coil's state (Delta_l, its rate),
so it evaluates the catheter's part
    V_q = 1/2 qdot^T M_q qdot + 1/2 qt^T K qt + G(q) - G(q*) - g(q*)^T qt
with qdot from consecutive samples and M_q the catheter's own inertia (m_c = 0). The coil
terms are unmeasured: they exchange energy with V_q (the coil mass is not small), so V_q
may rise a little during contact transients; ``rise_limit`` allows that (the reference
runs R3-A and R4-A rise by at most 1.2e-5 J of 8.5e-3 J, measured by test_core_storage).
The watch restarts whenever q* moves by more than ``target_tolerance`` (growth, base
motion): V is a storage function only for a fixed target.
"""

from __future__ import annotations

import math

from coil_deploy.core.model.catheter import Model


def catheter_storage(model: Model, q: tuple[float, float], qdot: tuple[float, float],
                     q_star: tuple[float, float]) -> float:
    """V_q (errata 13 without the unmeasured coil terms), J."""
    k, ml2 = model.k, model.m * model.l * model.l
    mgl = model.m * model.g * model.l
    # M_q: the 2x2 catheter block of M(psi) with m_c = 0 (Eq. 2-28 corrected)
    m11, m12, m22 = ml2 * 4.0 / 3.0, 0.5 * ml2 * math.cos(q[1] - q[0]), ml2 / 3.0
    kinetic = 0.5 * (m11 * qdot[0] ** 2 + 2.0 * m12 * qdot[0] * qdot[1] + m22 * qdot[1] ** 2)
    e1, e2 = q[0] - q_star[0], q[1] - q_star[1]
    springs = 0.5 * (2.0 * k * e1 * e1 - 2.0 * k * e1 * e2 + k * e2 * e2)   # K = k[[2,-1],[-1,1]]
    gravity = mgl * (1.5 * (math.sin(q[0]) - math.sin(q_star[0]))
                     + 0.5 * (math.sin(q[1]) - math.sin(q_star[1])))
    g_star = mgl * (1.5 * math.cos(q_star[0]) * e1 + 0.5 * math.cos(q_star[1]) * e2)
    return kinetic + springs + gravity - g_star


class StorageMonitor:
    """V_q must not rise by more than ``rise_limit`` above its lowest value since q* last
    moved."""

    def __init__(self, model: Model, rise_limit: float, target_tolerance: float) -> None:
        self.model = model
        self.rise_limit, self.target_tolerance = rise_limit, target_tolerance
        self.reset()

    def reset(self) -> None:
        self.q_ref: tuple[float, float] | None = None
        self.v_min = math.inf
        self.prev: tuple[float, tuple[float, float]] | None = None     # (t, q)
        self.value = math.nan

    def update(self, t: float, q: tuple[float, float], q_star: tuple[float, float]
               ) -> str | None:
        """One measurement (t in s, absolute angles q) with the target q* of that tick."""
        prev = self.prev
        if prev is not None and q == prev[1] and q_star == self.q_ref:
            return None                 # the same sample held (a slower sensor, a dropout)
        self.prev = (t, q)
        if prev is None or t <= prev[0]:
            qdot = (0.0, 0.0)
        else:
            dt = t - prev[0]
            qdot = ((q[0] - prev[1][0]) / dt, (q[1] - prev[1][1]) / dt)
        v = catheter_storage(self.model, q, qdot, q_star)
        self.value = v
        ref = self.q_ref
        if ref is None or max(abs(q_star[0] - ref[0]), abs(q_star[1] - ref[1])) > \
                self.target_tolerance:
            self.q_ref, self.v_min = q_star, v          # a new target: a new watch
            return None
        self.v_min = min(self.v_min, v)
        rise = v - self.v_min
        if rise > self.rise_limit:
            return (f'storage_rise: the storage function (errata 13) rose by {rise:.3g} J '
                    f'to {v:.4g} J while the target was fixed (limit {self.rise_limit:.3g} '
                    'J): energy entered the closed loop')
        return None
