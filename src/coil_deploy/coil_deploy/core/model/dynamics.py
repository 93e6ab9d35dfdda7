"""Equations of motion of the catheter-coil-wall system (Eqs. 2-28, 3-3, 4-2, corrected).

State x = (q1, q2, qc, q1_dot, q2_dot, qc_dot): absolute link angles and the coil's
distance from the tip along the tip-contact line. Inputs: tendon torques (tau1, tau2).
Quasi-static parameters (Eq. 2-34, 4-3): coil helix length t_c, coil mass m_c, base
displacement w; they enter as arguments, their rates do not enter the kinetic energy.

The terms are closed form, derived with the virtual-power (TMT) method of Eq. 2-6:
M(psi) = T_psi^T diag(m) T_psi and C(psi, psi_dot) psi_dot = T_psi^T diag(m) a_conv with
a_conv the convective acceleration of each body (the acceleration when psi_ddot = 0).
The coil's CoM is x_c = t + qc u, u = (e - t)/rho, so with v = u rotated by +90 degrees
and s = 1 - qc/rho: x_c_dot = (u.t_dot + qc_dot) u + s (v.t_dot) v.

Plain floats on purpose: numpy on 3-vectors costs more than the arithmetic (1 kHz loop).
"""

from __future__ import annotations

import math
from typing import Sequence

from coil_deploy.core.model.catheter import Model

State = tuple  # (q1, q2, qc, q1d, q2d, qcd)


def derivative(model: Model, x: Sequence[float], tau1: float, tau2: float, t_c: float,
               m_c: float, w: float) -> tuple[float, ...]:
    """x_dot = f(x, u; t_c, m_c, w) (Eq. 4-2 with errata 1, 2, 3, 6).

    M psi_ddot = [Q; 0] - C psi_dot - (K q + beta) - D q_dot - g(q)
                 - [0; k_c Delta_l + d_c qc_dot] - k_e delta [d delta/dq; -1] [delta <= 0]
    """
    q1, q2, qc, q1d, q2d, qcd = x
    p = model
    l = p.l
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    # Tip and the tip-contact line (Eq. 3-2, 2-18)
    lw = l + w
    tx = p.x0 + lw * math.cos(p.q0) + l * (c1 + c2)
    ty = p.y0 + lw * math.sin(p.q0) + l * (s1 + s2)
    rx, ry = p.xe - tx, p.ye - ty
    rho = math.sqrt(rx * rx + ry * ry)
    ux, uy = rx / rho, ry / rho
    vx, vy = -uy, ux
    # Tip Jacobian columns J_i = l (-sin qi, cos qi) in the (u, v) frame
    a1 = l * (-s1 * ux + c1 * uy)
    a2 = l * (-s2 * ux + c2 * uy)
    b1 = l * (-s1 * vx + c1 * vy)
    b2 = l * (-s2 * vx + c2 * vy)
    s = 1.0 - qc / rho
    # Mass matrix (Eq. 2-29): links (m, inertia m l^2/12) + coil
    ml2 = p.m * l * l
    c21 = math.cos(q2 - q1)
    sn21 = math.sin(q2 - q1)
    ss = s * s
    M11 = ml2 * (4.0 / 3.0) + m_c * (a1 * a1 + ss * b1 * b1)
    M12 = 0.5 * ml2 * c21 + m_c * (a1 * a2 + ss * b1 * b2)
    M22 = ml2 / 3.0 + m_c * (a2 * a2 + ss * b2 * b2)
    M13 = m_c * a1
    M23 = m_c * a2
    M33 = m_c
    # Convective terms C psi_dot (Eq. 2-29, errata 6)
    q1d2, q2d2 = q1d * q1d, q2d * q2d
    atx = -l * (c1 * q1d2 + c2 * q2d2)          # tip convective acceleration
    aty = -l * (s1 * q1d2 + s2 * q2d2)
    ut = a1 * q1d + a2 * q2d                     # u . t_dot
    vt = b1 * q1d + b2 * q2d                     # v . t_dot
    ua = ux * atx + uy * aty
    va = vx * atx + vy * aty
    acu = ua - qc * vt * vt / (rho * rho)
    acv = s * va - 2.0 * vt * (qcd + qc * ut / rho) / rho
    h1 = -0.5 * ml2 * sn21 * q2d2 + m_c * (a1 * acu + s * b1 * acv)
    h2 = 0.5 * ml2 * sn21 * q1d2 + m_c * (a2 * acu + s * b2 * acv)
    h3 = m_c * acu
    # Potential and dissipative forces
    k, d = p.k, p.d
    mgl = p.m * p.g * l
    dl = qc - 0.5 * t_c - p.dl0                                  # Eq. 2-19, errata 3
    delta = rho - p.delta_max - qc - 0.5 * t_c                   # Eq. 2-25
    fe = p.k_e * delta if delta <= 0.0 else 0.0                  # Eq. 2-24 (F_e <= 0)
    # d delta/dq = -u^T J = -(a1, a2); d delta/d qc = -1 (errata 2)
    r1 = tau1 - h1 - k * (2.0 * q1 - q2 - p.q0) - d * (2.0 * q1d - q2d) \
        - 1.5 * mgl * c1 + fe * a1                               # K q + beta, Eq. 3-5
    r2 = tau2 - h2 - k * (q2 - q1) - d * (q2d - q1d) - 0.5 * mgl * c2 + fe * a2
    r3 = -h3 - p.k_c * dl - p.d_c * qcd + fe
    # Solve the symmetric 3x3 system by cofactors
    A11 = M22 * M33 - M23 * M23
    A12 = M13 * M23 - M12 * M33
    A13 = M12 * M23 - M13 * M22
    A22 = M11 * M33 - M13 * M13
    A23 = M12 * M13 - M11 * M23
    A33 = M11 * M22 - M12 * M12
    inv_det = 1.0 / (M11 * A11 + M12 * A12 + M13 * A13)
    return (q1d, q2d, qcd,
            (A11 * r1 + A12 * r2 + A13 * r3) * inv_det,
            (A12 * r1 + A22 * r2 + A23 * r3) * inv_det,
            (A13 * r1 + A23 * r2 + A33 * r3) * inv_det)


def rk4_step(model: Model, x: Sequence[float], h: float, tau1: float, tau2: float,
             t_c: float, m_c: float, w: float) -> tuple[float, ...]:
    """One classical Runge-Kutta step of size h (Eq. 2-14); inputs held over the step."""
    f = derivative
    k1 = f(model, x, tau1, tau2, t_c, m_c, w)
    hh = 0.5 * h
    x2 = [xi + hh * ki for xi, ki in zip(x, k1)]
    k2 = f(model, x2, tau1, tau2, t_c, m_c, w)
    x3 = [xi + hh * ki for xi, ki in zip(x, k2)]
    k3 = f(model, x3, tau1, tau2, t_c, m_c, w)
    x4 = [xi + h * ki for xi, ki in zip(x, k3)]
    k4 = f(model, x4, tau1, tau2, t_c, m_c, w)
    h6 = h / 6.0
    return tuple(xi + h6 * (a + 2.0 * b + 2.0 * c + e)
                 for xi, a, b, c, e in zip(x, k1, k2, k3, k4))


def mass_matrix(model: Model, x: Sequence[float], m_c: float, w: float) -> list[list[float]]:
    """M(psi) as a 3x3 nested list (same closed form as in ``derivative``)."""
    q1, q2, qc = x[0], x[1], x[2]
    l = model.l
    tx, ty = _tip(model, q1, q2, w)
    rx, ry = model.xe - tx, model.ye - ty
    rho = math.hypot(rx, ry)
    ux, uy = rx / rho, ry / rho
    vx, vy = -uy, ux
    s1, c1, s2, c2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
    a1 = l * (-s1 * ux + c1 * uy)
    a2 = l * (-s2 * ux + c2 * uy)
    b1 = l * (-s1 * vx + c1 * vy)
    b2 = l * (-s2 * vx + c2 * vy)
    ss = (1.0 - qc / rho) ** 2
    ml2 = model.m * l * l
    M11 = ml2 * 4.0 / 3.0 + m_c * (a1 * a1 + ss * b1 * b1)
    M12 = 0.5 * ml2 * math.cos(q2 - q1) + m_c * (a1 * a2 + ss * b1 * b2)
    M22 = ml2 / 3.0 + m_c * (a2 * a2 + ss * b2 * b2)
    return [[M11, M12, m_c * a1], [M12, M22, m_c * a2], [m_c * a1, m_c * a2, m_c]]


def convective_force(model: Model, x: Sequence[float], m_c: float, w: float) -> list[float]:
    """C(psi, psi_dot) psi_dot: ``derivative``'s h terms, obtained with every other force
    switched off (zero torques, springs, gravity, damping) so M psi_ddot = -C psi_dot."""
    import dataclasses
    free = dataclasses.replace(model, k=0.0, d=0.0, g=0.0, k_c=0.0, d_c=0.0, k_e=0.0)
    acc = derivative(free, x, 0.0, 0.0, 0.0, m_c, w)[3:]
    M = mass_matrix(model, x, m_c, w)
    return [-sum(M[i][j] * acc[j] for j in range(3)) for i in range(3)]


def _tip(model: Model, q1: float, q2: float, w: float) -> tuple[float, float]:
    lw = model.l + w
    return (model.x0 + lw * model.cos_q0 + model.l * (math.cos(q1) + math.cos(q2)),
            model.y0 + lw * model.sin_q0 + model.l * (math.sin(q1) + math.sin(q2)))


def contact(model: Model, x: Sequence[float], t_c: float, w: float) -> dict:
    """Contact quantities: rho, u, indentation delta (Eq. 2-25) and F_e (Eq. 2-24, <= 0)."""
    tx, ty = _tip(model, x[0], x[1], w)
    rx, ry = model.xe - tx, model.ye - ty
    rho = math.hypot(rx, ry)
    delta = rho - model.delta_max - x[2] - 0.5 * t_c
    fe = model.k_e * delta if delta <= 0.0 else 0.0
    return {'tip': (tx, ty), 'rho': rho, 'u': (rx / rho, ry / rho), 'delta': delta, 'F_e': fe}


def energy(model: Model, x: Sequence[float], t_c: float, m_c: float, w: float) -> float:
    """Total energy: kinetic + joint springs + gravity + coil spring + wall (Eqs. 2-9, 2-19,
    2-24). Conserved when d = d_c = 0 and no torque acts (tested)."""
    M = mass_matrix(model, x, m_c, w)
    v = x[3:6]
    kinetic = 0.5 * sum(v[i] * M[i][j] * v[j] for i in range(3) for j in range(3))
    return kinetic + potential(model, x, t_c, w)


def potential(model: Model, x: Sequence[float], t_c: float, w: float) -> float:
    q1, q2, qc = x[0], x[1], x[2]
    k = model.k
    springs = 0.5 * k * ((q1 - model.q0) ** 2 + (q2 - q1) ** 2)
    gravity = model.m * model.g * model.l * (1.5 * math.sin(q1) + 0.5 * math.sin(q2))
    dl = qc - 0.5 * t_c - model.dl0
    delta = contact(model, x, t_c, w)['delta']
    wall = 0.5 * model.k_e * delta * delta if delta <= 0.0 else 0.0
    return springs + gravity + 0.5 * model.k_c * dl * dl + wall


def gravity_torque(model: Model, q1: float, q2: float) -> tuple[float, float]:
    """g(q) = T_q^T F = m g l (1.5 cos q1, 0.5 cos q2) (Eq. 2-12, errata 6)."""
    mgl = model.mgl
    return 1.5 * mgl * math.cos(q1), 0.5 * mgl * math.cos(q2)


def gravity_hessian(model: Model, q1: float, q2: float) -> tuple[tuple[float, float],
                                                                  tuple[float, float]]:
    """dg/dq (diagonal): -m g l (1.5 sin q1, 0.5 sin q2)."""
    mgl = model.m * model.g * model.l
    return ((-1.5 * mgl * math.sin(q1), 0.0), (0.0, -0.5 * mgl * math.sin(q2)))
