"""The wire form of every high-rate design.md topic: one encoder per topic.

The in-process simulation's bag and the nodes (rclpy publishes bytes as they are) use
these same functions, so equal values give byte-identical messages in both. Times are
integer nanoseconds of sim time. Forces follow design.md: the WrenchStamped force is
|F_e| along u (tip -> contact point), F_e <= 0 being compression.
"""

from __future__ import annotations

from coil_deploy.contract import cdr
from coil_deploy.contract.topics import (BASE_JOINT, FBG_JOINTS, FRAME_BASE, FRAME_WORLD,
                                GROWTH_NAMES)

_FBG = cdr.joint_state('', FBG_JOINTS, 2, 0, 0)
_FLUORO = cdr.joint_state('', (BASE_JOINT,), 1, 0, 0)
_TORQUE = cdr.joint_state('', FBG_JOINTS, 0, 0, 2)
_GROWTH = cdr.joint_state('', GROWTH_NAMES, 2, 2, 0)
_DELTA_W = cdr.joint_state('', ('delta_w',), 1, 0, 0)
_TWIST = cdr.twist_stamped(FRAME_BASE)
_POINT = cdr.point_stamped(FRAME_WORLD)
_WRENCH = cdr.wrench_stamped(FRAME_WORLD)
_CLOCK = cdr.clock()
_S = 1_000_000_000


def fbg(ns: int, dq1: float, dq2: float) -> bytes:
    """/fbg/joint_states: relative bends dq1 = q1 - q0, dq2 = q2 - q1."""
    return _FBG(ns // _S, ns % _S, dq1, dq2)


def fluoro(ns: int, w: float) -> bytes:
    """/fluoro/base_displacement: w along q0."""
    return _FLUORO(ns // _S, ns % _S, w)


def torque(ns: int, tau1: float, tau2: float) -> bytes:
    """/catheter/tendon_torque_cmd: effort (tau1, tau2)."""
    return _TORQUE(ns // _S, ns % _S, tau1, tau2)


def joint_targets(ns: int, dq1: float, dq2: float) -> bytes:
    """/controller/joint_targets: target bends dq1*, dq2*."""
    return _FBG(ns // _S, ns % _S, dq1, dq2)


def base_velocity(ns: int, wdot: float) -> bytes:
    """/catheter/base_velocity_cmd: twist.linear.x = wdot."""
    return _TWIST(ns // _S, ns % _S, wdot, 0.0, 0.0, 0.0, 0.0, 0.0)


def injection(ns: int, tau_in: float) -> bytes:
    """/coil/injection_rate_cmd: twist.linear.x = tau_in."""
    return _TWIST(ns // _S, ns % _S, tau_in, 0.0, 0.0, 0.0, 0.0, 0.0)


def growth(ns: int, t_c: float, m_c: float, r_t: float, r_m: float) -> bytes:
    """/coil/growth: position (t_c, m_c), velocity (r_t, r_m)."""
    return _GROWTH(ns // _S, ns % _S, t_c, m_c, r_t, r_m)


def point(ns: int, x: float, y: float) -> bytes:
    """/controller/tip_target, /plant/tip_position."""
    return _POINT(ns // _S, ns % _S, x, y, 0.0)


def force(ns: int, f_e: float, ux: float, uy: float) -> bytes:
    """/plant/contact_force, /contact/force_estimate: |F_e| u (F_e <= 0)."""
    return _WRENCH(ns // _S, ns % _S, -f_e * ux, -f_e * uy, 0.0, 0.0, 0.0, 0.0)


def centre_line_error(ns: int, delta_w: float) -> bytes:
    """/constraints/centre_line_error: Delta_w."""
    return _DELTA_W(ns // _S, ns % _S, delta_w)


def clock(ns: int) -> bytes:
    return _CLOCK(ns // _S, ns % _S)


def safety_break(value: bool) -> bytes:
    return cdr.bool_msg(value)


def status_entry(name: str, level: int, message: str, values=()) -> tuple:
    """One DiagnosticStatus: level 0 OK, 1 WARN, 2 ERROR."""
    return (level, name, message, 'coil_deploy', list(values))


def supervisor_status(broken: bool, reason: str) -> tuple:
    """The supervisor's verdict; on a break, level ERROR and the reason."""
    return status_entry('safety_supervisor', 2 if broken else 0, reason if broken else 'ok',
                        [('broken', 'true' if broken else 'false'), ('reason', reason)])


def diagnostics(ns: int, statuses) -> bytes:
    """/diagnostics and /safety/status: DiagnosticArray of status_entry tuples."""
    return cdr.diagnostic_array(ns // _S, ns % _S, statuses)
