"""Synthetic coil_deploy bags for the bag reader and report tests.

:func:`synthetic_signals` computes plausible, known series (a first-order
F_e response to F*, bends converging to their targets, a base retracting
while the coil grows, an optional break) and :func:`write_bag` writes them
as a rosbag2 MCAP bag with the ROS 2 Jazzy typestore, on the design.md
topics, so that tests can compare what read_bag returns with what was
written.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types

F_STAR = -0.1
Q0 = math.pi / 4
BASE = (0.011, 0.011)
LINK = 0.1
CONTACT = np.array([0.127, 0.331])
WALL = [(0.0626757467, 0.2955568399), (0.1310925435, 0.1052435668),
        (0.2095574013, 0.1208405569), (0.1999892478, 0.3228515725)]
ALL_TOPICS = (
    '/fbg/joint_states', '/fluoro/base_displacement', '/catheter/tendon_torque_cmd',
    '/catheter/base_velocity_cmd', '/coil/injection_rate_cmd', '/coil/growth',
    '/controller/tip_target', '/controller/joint_targets', '/contact/force_estimate',
    '/plant/contact_force', '/plant/tip_position', '/constraints/feasible_region',
    '/constraints/centre_line_error', '/safety/break', '/safety/status', '/diagnostics',
    '/visualization/markers', '/clock',
)


@dataclass
class Signals:
    """Known series on a common time grid (seconds, SI units)."""

    t: np.ndarray
    f_e: np.ndarray
    u: np.ndarray
    bends: np.ndarray
    bend_targets: np.ndarray
    tip: np.ndarray
    tip_target: np.ndarray
    w: np.ndarray
    delta_w: np.ndarray
    wdot: np.ndarray
    tau: np.ndarray
    t_c: np.ndarray
    m_c: np.ndarray
    r_t: np.ndarray
    r_m: np.ndarray
    tau_in: np.ndarray
    break_time: float | None = None
    break_reason: str = 'target outside C_join'
    tau_f: float = 0.5
    t_contact: float = 0.25
    params: dict = field(default_factory=dict)


def tip_of(bends: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Forward kinematics t = b + l (c0 + c1 + c2), b = (x0, y0) + w c0."""
    q1 = Q0 + bends[:, 0]
    q2 = q1 + bends[:, 1]
    x = BASE[0] + (LINK + w) * math.cos(Q0) + LINK * (np.cos(q1) + np.cos(q2))
    y = BASE[1] + (LINK + w) * math.sin(Q0) + LINK * (np.sin(q1) + np.sin(q2))
    return np.column_stack([x, y])


def first_order_force(t: np.ndarray, f_star: float = F_STAR, tau: float = 0.5,
                      t_contact: float = 0.25) -> np.ndarray:
    """F_e = F* (1 - exp(-(t - t_contact) / tau)) after contact, 0 before."""
    s = np.clip(t - t_contact, 0.0, None)
    return np.where(t > t_contact, f_star * (1.0 - np.exp(-s / tau)), 0.0)


def synthetic_signals(duration: float = 12.0, rate: float = 100.0, growth: tuple = (5.0, 10.0),
                      break_time: float | None = None) -> Signals:
    """Plausible R4-A-like run on a grid of `rate` Hz from 0 to `duration` s."""
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    f_e = first_order_force(t)
    start = np.array([math.pi / 3.5 - Q0, math.pi / 3 - math.pi / 3.5])
    goal = np.array([0.162, 0.619])
    blend = 1.0 - np.exp(-t / 0.4)
    bends = start + blend[:, None] * (goal - start)
    targets = np.tile(goal, (n, 1))
    g0, g1 = growth
    growing = (t >= g0) & (t <= g1)
    r_t = np.where(growing, 0.05 / 12, 0.0)
    r_m = np.where(growing, 0.08 / 12, 0.0)
    t_c = 0.05 + np.clip(t - g0, 0.0, g1 - g0) * 0.05 / 12
    m_c = 0.08 + np.clip(t - g0, 0.0, g1 - g0) * 0.08 / 12
    wdot = np.where(t >= g0, -0.004 * np.tanh(4 * np.clip(t - g0, 0, None)), 0.0)
    w = np.concatenate([[0.0], np.cumsum(wdot[1:] / rate)])
    delta_w = np.where(t >= g0, 3e-4 * np.exp(-np.clip(t - g0, 0, None) / 1.5)
                       * np.sin(2 * (t - g0)), 0.0)
    tip = tip_of(bends, w)
    tip_target = tip_of(targets, w)
    u = CONTACT - tip
    u = u / np.linalg.norm(u, axis=1)[:, None]
    tau = np.column_stack([0.01 + 0.002 * np.sin(t), -0.004 * np.cos(t)])
    tau_in = np.where(growing, 0.004, 0.0)
    return Signals(t=t, f_e=f_e, u=u, bends=bends, bend_targets=targets, tip=tip,
                   tip_target=tip_target, w=w, delta_w=delta_w, wdot=wdot, tau=tau, t_c=t_c,
                   m_c=m_c, r_t=r_t, r_m=r_m, tau_in=tau_in, break_time=break_time)


# ---------------------------------------------------------------------------
# Message construction.


def _time(t: float):
    ns = int(round(t * 1e9))
    return T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(t: float, frame: str = 'world'):
    return T['std_msgs/msg/Header'](stamp=_time(t), frame_id=frame)


def joint_state(t: float, names: Iterable[str], position=(), velocity=(), effort=()):
    """A sensor_msgs/JointState."""
    return T['sensor_msgs/msg/JointState'](
        header=_header(t), name=list(names), position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64))


def _vec3(x=0.0, y=0.0, z=0.0):
    return T['geometry_msgs/msg/Vector3'](x=float(x), y=float(y), z=float(z))


def _point(x=0.0, y=0.0, z=0.0):
    return T['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=float(z))


def twist(t: float, x: float, frame: str = 'catheter_base'):
    """A geometry_msgs/TwistStamped with linear.x = x."""
    return T['geometry_msgs/msg/TwistStamped'](
        header=_header(t, frame),
        twist=T['geometry_msgs/msg/Twist'](linear=_vec3(x), angular=_vec3()))


def wrench(t: float, force):
    """A geometry_msgs/WrenchStamped with the given force vector."""
    return T['geometry_msgs/msg/WrenchStamped'](
        header=_header(t), wrench=T['geometry_msgs/msg/Wrench'](force=_vec3(*force),
                                                                torque=_vec3()))


def point_stamped(t: float, x: float, y: float):
    """A geometry_msgs/PointStamped."""
    return T['geometry_msgs/msg/PointStamped'](header=_header(t), point=_point(x, y))


def polygon_stamped(t: float, vertices):
    """A geometry_msgs/PolygonStamped."""
    pts = [T['geometry_msgs/msg/Point32'](x=float(x), y=float(y), z=0.0) for x, y in vertices]
    return T['geometry_msgs/msg/PolygonStamped'](
        header=_header(t), polygon=T['geometry_msgs/msg/Polygon'](points=pts))


def diagnostic_array(t: float, statuses):
    """A DiagnosticArray; statuses are (name, level, message, {key: value})."""
    status = [T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level, name=name, message=message, hardware_id='sim',
        values=[T['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in kv.items()])
        for name, level, message, kv in statuses]
    return T['diagnostic_msgs/msg/DiagnosticArray'](header=_header(t), status=status)


def marker(t: float, ns: str, mid: int, mtype: int, points=(), position=(0.0, 0.0),
           scale=0.002):
    """A visualization_msgs/Marker in frame world."""
    m = T['visualization_msgs/msg/Marker']
    pose = T['geometry_msgs/msg/Pose'](
        position=_point(*position),
        orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    return m(header=_header(t), ns=ns, id=mid, type=mtype, action=0, pose=pose,
             scale=_vec3(scale, scale, scale),
             color=T['std_msgs/msg/ColorRGBA'](r=1.0, g=0.0, b=0.0, a=1.0),
             lifetime=T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0),
             frame_locked=False, points=[_point(x, y) for x, y in points], colors=[],
             texture_resource='',
             texture=T['sensor_msgs/msg/CompressedImage'](header=_header(t), format='',
                                                          data=np.zeros(0, dtype=np.uint8)),
             uv_coordinates=[], text='', mesh_resource='',
             mesh_file=T['visualization_msgs/msg/MeshFile'](filename='',
                                                           data=np.zeros(0, dtype=np.uint8)),
             mesh_use_embedded_materials=False)


def marker_array(t: float, sig: Signals, k: int):
    """Wall, C_join, catheter, coil and target markers at sample k."""
    q0 = np.array([math.cos(Q0), math.sin(Q0)])
    b = np.array(BASE) + sig.w[k] * q0
    q1 = Q0 + sig.bends[k, 0]
    q2 = q1 + sig.bends[k, 1]
    links = [b, b + LINK * q0]
    links.append(links[-1] + LINK * np.array([math.cos(q1), math.sin(q1)]))
    links.append(links[-1] + LINK * np.array([math.cos(q2), math.sin(q2)]))
    coil_centre = sig.tip[k] + 0.06 * sig.u[k]
    markers = [
        marker(t, 'wall', 0, 4, points=WALL + WALL[:1]),
        marker(t, 'c_join', 0, 4, points=feasible_polygon(sig.w[k]) + feasible_polygon(
            sig.w[k])[:1]),
        marker(t, 'catheter', 0, 4, points=[tuple(p) for p in links]),
        marker(t, 'coil', 0, 2, position=tuple(coil_centre), scale=sig.t_c[k]),
        marker(t, 'target', 0, 2, position=tuple(sig.tip_target[k]), scale=0.004),
    ]
    return T['visualization_msgs/msg/MarkerArray'](markers=markers)


def feasible_polygon(w: float):
    """A plausible C_join: a quadrilateral inside the wall, moving with w along q0."""
    shift = w * np.array([math.cos(Q0), math.sin(Q0)])
    base = [(0.095, 0.24), (0.13, 0.17), (0.19, 0.18), (0.175, 0.29)]
    return [(x + shift[0], y + shift[1]) for x, y in base]


# ---------------------------------------------------------------------------
# Writing.


def write_bag(path: Path, sig: Signals, topics: Iterable[str] = ALL_TOPICS,
              extra_topic: bool = False, marker_stride: int = 50,
              polygon_stride: int = 10, diagnostics_stride: int = 100) -> Path:
    """Write `sig` on `topics` as an MCAP rosbag2 bag at `path`; return `path`.

    Log time equals the stamp (the in-process simulation's convention).
    """
    topics = list(topics)
    rows: list[tuple[int, str, object]] = []
    t = sig.t

    def add(topic: str, k_or_time, msg) -> None:
        time = t[k_or_time] if isinstance(k_or_time, (int, np.integer)) else k_or_time
        rows.append((int(round(time * 1e9)), topic, msg))

    broken = sig.break_time
    for k, tk in enumerate(t):
        tk = float(tk)
        add('/fbg/joint_states', k, joint_state(tk, ('tip_joint_1', 'tip_joint_2'),
                                                sig.bends[k]))
        add('/fluoro/base_displacement', k, joint_state(tk, ('base_insertion',), [sig.w[k]]))
        add('/catheter/tendon_torque_cmd', k,
            joint_state(tk, ('tip_joint_1', 'tip_joint_2'), effort=sig.tau[k]))
        add('/catheter/base_velocity_cmd', k, twist(tk, sig.wdot[k]))
        add('/coil/injection_rate_cmd', k, twist(tk, sig.tau_in[k], 'catheter_tip'))
        add('/coil/growth', k, joint_state(tk, ('coil_helix_length', 'coil_mass'),
                                           [sig.t_c[k], sig.m_c[k]], [sig.r_t[k], sig.r_m[k]]))
        add('/controller/tip_target', k, point_stamped(tk, *sig.tip_target[k]))
        add('/controller/joint_targets', k, joint_state(tk, ('tip_joint_1', 'tip_joint_2'),
                                                        sig.bend_targets[k]))
        force = -sig.f_e[k] * sig.u[k]  # |F_e| along u
        add('/plant/contact_force', k, wrench(tk, (force[0], force[1], 0.0)))
        add('/contact/force_estimate', k, wrench(tk, (1.01 * force[0], 1.01 * force[1], 0.0)))
        add('/plant/tip_position', k, point_stamped(tk, *sig.tip[k]))
        add('/constraints/centre_line_error', k, joint_state(tk, ('delta_w',), [sig.delta_w[k]]))
        add('/clock', k, T['rosgraph_msgs/msg/Clock'](clock=_time(tk)))
        if k % polygon_stride == 0:
            add('/constraints/feasible_region', k, polygon_stamped(tk, feasible_polygon(sig.w[k])))
        if k % marker_stride == 0:
            add('/visualization/markers', k, marker_array(tk, sig, k))
        level, message, kv = 0, 'ok', {}
        if broken is not None and tk >= broken:
            level, message, kv = 2, 'break issued', {'reason': sig.break_reason}
        add('/safety/status', k, diagnostic_array(tk, [('safety_supervisor', level, message,
                                                        kv)]))
        if k % diagnostics_stride == 0:
            add('/diagnostics', k, diagnostic_array(tk, [
                ('safety_supervisor', level, message, kv), ('joint_controller', 0, 'ok', {})]))
    add('/safety/break', 0.0, T['std_msgs/msg/Bool'](data=False))
    if broken is not None:
        add('/safety/break', broken, T['std_msgs/msg/Bool'](data=True))
    if extra_topic:
        add('/unknown/extra', 0.5, T['std_msgs/msg/String'](data='not a design topic'))
        topics.append('/unknown/extra')

    rows = [r for r in rows if r[1] in topics]
    rows.sort(key=lambda r: r[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for _, topic, msg in rows:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msg.__msgtype__,
                                                           typestore=TYPESTORE)
        for ns, topic, msg in rows:
            writer.write(connections[topic], ns, TYPESTORE.serialize_cdr(msg, msg.__msgtype__))
    return path


def storage_file(bag: Path) -> Path:
    """The single .mcap file of a bag directory."""
    (mcap,) = sorted(bag.glob('*.mcap'))
    return mcap
