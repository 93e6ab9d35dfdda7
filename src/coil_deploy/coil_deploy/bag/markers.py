"""Composite messages (C_join polygon, RViz markers) built once for two message libraries.

The in-process bag uses rosbags' message classes, the nodes use rclpy's; both get the
same content from the same function through a small backend with ``make(type, **fields)``.
rosbags classes need every field, so its backend fills the ones not given with defaults
from the typestore's field definitions.
"""

from __future__ import annotations

import importlib
import math
from typing import Any, Sequence

import numpy as np

from coil_deploy.core.control.constraints import polygon_points  # noqa: F401 (re-used here)

LINE_STRIP, SPHERE = 4, 2
_NUMERIC = {'bool': np.bool_, 'int8': np.int8, 'uint8': np.uint8, 'byte': np.uint8,
            'char': np.uint8, 'int16': np.int16, 'uint16': np.uint16, 'int32': np.int32,
            'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64,
            'float32': np.float32, 'float64': np.float64}


class RosbagsBackend:
    """Messages of a rosbags typestore."""

    def __init__(self, typestore) -> None:
        self.ts = typestore

    def make(self, typename: str, **fields: Any) -> Any:
        _consts, defs = self.ts.fielddefs[typename]
        for name, (nodetype, detail) in defs:
            if name not in fields:
                fields[name] = self._default(nodetype, detail)
            elif nodetype in (3, 4) and detail[0][0] == 1 and detail[0][1][0] != 'string':
                fields[name] = np.asarray(fields[name], dtype=_NUMERIC[detail[0][1][0]])
        return self.ts.types[typename](**fields)

    def _default(self, nodetype: int, detail: Any) -> Any:
        if nodetype == 1:                                  # base type
            base = detail[0]
            return '' if base == 'string' else False if base == 'bool' else 0.0 if \
                base.startswith('float') else 0
        if nodetype == 2:                                  # nested message
            return self.make(detail)
        sub, length = detail                               # array (3) or sequence (4)
        if sub[0] == 1 and sub[1][0] != 'string':
            return np.zeros(length if nodetype == 3 else 0, dtype=_NUMERIC[sub[1][0]])
        if nodetype == 3:
            return [self._default(*sub) for _ in range(length)]
        return []


class RclpyBackend:
    """Messages of the rclpy Python packages (sensor_msgs.msg, ...)."""

    def make(self, typename: str, **fields: Any) -> Any:
        pkg, _, name = typename.split('/')
        cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
        return cls(**fields)


def _header(b, sec: int, nsec: int, frame: str = 'world'):
    return b.make('std_msgs/msg/Header', stamp=b.make('builtin_interfaces/msg/Time', sec=sec,
                                                      nanosec=nsec), frame_id=frame)


def polygon_stamped(b, points: Sequence[tuple[float, float]], sec: int, nsec: int):
    """geometry_msgs/PolygonStamped of a ring (last point not repeated)."""
    pts = [b.make('geometry_msgs/msg/Point32', x=float(x), y=float(y), z=0.0)
           for x, y in points]
    return b.make('geometry_msgs/msg/PolygonStamped', header=_header(b, sec, nsec),
                  polygon=b.make('geometry_msgs/msg/Polygon', points=pts))


def _marker(b, sec, nsec, ns: str, mid: int, mtype: int, points=(), position=(0.0, 0.0),
            scale=(0.002, 0.002, 0.002), color=(1.0, 1.0, 1.0, 1.0)):
    pose = b.make('geometry_msgs/msg/Pose',
                  position=b.make('geometry_msgs/msg/Point', x=float(position[0]),
                                  y=float(position[1]), z=0.0),
                  orientation=b.make('geometry_msgs/msg/Quaternion', x=0.0, y=0.0, z=0.0,
                                     w=1.0))
    pts = [b.make('geometry_msgs/msg/Point', x=float(x), y=float(y), z=0.0) for x, y in points]
    return b.make('visualization_msgs/msg/Marker', header=_header(b, sec, nsec), ns=ns, id=mid,
                  type=mtype, action=0, pose=pose,
                  scale=b.make('geometry_msgs/msg/Vector3', x=float(scale[0]),
                               y=float(scale[1]), z=float(scale[2])),
                  color=b.make('std_msgs/msg/ColorRGBA', r=float(color[0]), g=float(color[1]),
                               b=float(color[2]), a=float(color[3])),
                  points=pts, frame_locked=False)


def marker_array(b, sec: int, nsec: int, wall: Sequence[tuple[float, float]],
                 join: Sequence[tuple[float, float]], links: Sequence[tuple[float, float]],
                 coil_center: tuple[float, float], coil_size: float,
                 target: tuple[float, float] | None):
    """Wall, C_join, catheter links, coil and target for RViz / Foxglove (frame world)."""
    ring = list(wall) + [wall[0]] if wall else []
    jring = list(join) + [join[0]] if join else []
    markers = [
        _marker(b, sec, nsec, 'wall', 0, LINE_STRIP, ring, color=(0.6, 0.6, 0.6, 1.0)),
        _marker(b, sec, nsec, 'c_join', 1, LINE_STRIP, jring, color=(0.1, 0.7, 0.2, 1.0)),
        _marker(b, sec, nsec, 'catheter', 2, LINE_STRIP, links, scale=(0.004, 0.004, 0.004),
                color=(0.1, 0.3, 0.9, 1.0)),
        _marker(b, sec, nsec, 'coil', 3, SPHERE, position=coil_center,
                scale=(coil_size, coil_size, coil_size), color=(0.9, 0.6, 0.1, 0.6)),
    ]
    if target is not None and all(math.isfinite(v) for v in target):
        markers += target_markers(b, sec, nsec, target).markers
    return b.make('visualization_msgs/msg/MarkerArray', markers=markers)


def markers_from_plant(b, scene: dict, sec: int, nsec: int):
    """Markers of the plant's current state; ``scene`` holds plant, region, w, target."""
    from coil_deploy.core.model.kinematics import link_points
    plant, region, w = scene['plant'], scene['region'], scene['w']
    model = plant.model
    q1, q2, qc = plant.x[0], plant.x[1], plant.x[2]
    links = link_points(model, q1, q2, w)
    tx, ty = links[-1]
    rx, ry = model.xe - tx, model.ye - ty
    rho = math.hypot(rx, ry)
    coil = (tx + qc * rx / rho, ty + qc * ry / rho)                  # Eq. 2-18
    return marker_array(b, sec, nsec, list(model.wall), polygon_points(region.at(w)), links,
                        coil, plant.growth.state.t_c, None)


def target_markers(b, sec: int, nsec: int, target: tuple[float, float]):
    """The joint controller's target x* (namespace 'target'), published by that node."""
    return b.make('visualization_msgs/msg/MarkerArray', markers=[
        _marker(b, sec, nsec, 'target', 4, SPHERE, position=target,
                scale=(0.005, 0.005, 0.005), color=(0.9, 0.1, 0.1, 1.0))])
