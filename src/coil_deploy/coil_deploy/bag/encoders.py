"""Per-topic encoders: a step's output payload -> the message the graph publishes.

One table for the rclpy nodes (ros/) and the in-process bag sink (bag/writer.py), so the
two write the same bytes. Most topics encode straight to CDR bytes (contract/wire.py);
polygons and markers are built as message objects by a backend (rclpy classes in the
nodes, the rosbags typestore in the sink, bag/markers.py). The payload of each topic is
listed in core/loop/steps.py.
"""

from __future__ import annotations

from typing import Any, Callable

from coil_deploy.bag.markers import markers_from_plant, polygon_stamped, target_markers
from coil_deploy.contract import wire


def _message(build: Callable[..., Any]) -> Callable[[int, Any, Any], Any]:
    def encode(ns: int, payload: Any, backend: Any) -> Any:
        sec, nsec = divmod(ns, 1_000_000_000)
        return build(backend, payload, sec, nsec)
    return encode


def _markers(backend, payload, sec: int, nsec: int):
    kind, value = payload
    if kind == 'target':
        return target_markers(backend, sec, nsec, value)
    return markers_from_plant(backend, value, sec, nsec)         # ('scene', {...})


ENCODERS: dict[str, Callable[[int, Any, Any], Any]] = {
    '/fbg/joint_states': lambda ns, p, b: wire.fbg(ns, *p),
    '/fluoro/base_displacement': lambda ns, p, b: wire.fluoro(ns, *p),
    '/catheter/tendon_torque_cmd': lambda ns, p, b: wire.torque(ns, *p),
    '/controller/tip_target': lambda ns, p, b: wire.point(ns, *p),
    '/controller/joint_targets': lambda ns, p, b: wire.joint_targets(ns, *p),
    '/contact/force_estimate': lambda ns, p, b: wire.force(ns, *p),
    '/catheter/base_velocity_cmd': lambda ns, p, b: wire.base_velocity(ns, p),
    '/constraints/centre_line_error': lambda ns, p, b: wire.centre_line_error(ns, p),
    '/coil/injection_rate_cmd': lambda ns, p, b: wire.injection(ns, p),
    '/coil/growth': lambda ns, p, b: wire.growth(ns, *p),
    '/plant/contact_force': lambda ns, p, b: wire.force(ns, *p),
    '/plant/tip_position': lambda ns, p, b: wire.point(ns, *p),
    '/clock': lambda ns, p, b: wire.clock(ns),
    '/safety/status': lambda ns, p, b: wire.diagnostics(ns, [wire.supervisor_status(*p)]),
    '/safety/break': lambda ns, p, b: wire.safety_break(bool(p)),
    '/diagnostics': lambda ns, p, b: wire.diagnostics(ns, p),
    '/constraints/feasible_region': _message(lambda b, p, sec, nsec:
                                             polygon_stamped(b, p, sec, nsec)),
    '/visualization/markers': _message(_markers),
}


def encode(topic: str, ns: int, payload: Any, backend: Any = None) -> Any:
    """The message of ``topic`` stamped ``ns`` (CDR bytes or a backend message)."""
    return ENCODERS[topic](ns, payload, backend)
