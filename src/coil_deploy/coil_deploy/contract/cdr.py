"""Fast CDR encoders for the high-rate messages of the in-process simulation's bag.

rosbags' serialize_cdr costs about 10 us a message; the deployment writes ~10^5 of them.
For a fixed layout (frame id, joint names, array sizes) every byte but the stamp and the
values is constant, so an encoder is a few precomputed byte strings joined with
struct-packed numbers. test_cdr.py checks each encoder byte for byte against rosbags.
"""

from __future__ import annotations

import struct
from typing import Callable, Sequence

ENCAPSULATION = b'\x00\x01\x00\x00'   # CDR little endian


class _Layout:
    """Walks a message layout, tracking the CDR offset (alignment counts from after the
    4-byte encapsulation header), collecting constant bytes and dynamic struct formats."""

    def __init__(self) -> None:
        self.parts: list = []        # bytes, or a struct.Struct for dynamic values
        self.offset = 0
        self._const = bytearray()

    def _align(self, n: int) -> None:
        pad = (-self.offset) % n
        self._const += b'\x00' * pad
        self.offset += pad

    def const_u32(self, value: int) -> None:
        self._align(4)
        self._const += struct.pack('<I', value)
        self.offset += 4

    def const_string(self, text: str) -> None:
        data = text.encode() + b'\x00'
        self.const_u32(len(data))
        self._const += data
        self.offset += len(data)

    def dynamic(self, fmt: str, align: int, size: int) -> None:
        self._align(align)
        self._flush()
        self.parts.append(struct.Struct('<' + fmt))
        self.offset += size

    def _flush(self) -> None:
        if self._const:
            self.parts.append(bytes(self._const))
            self._const = bytearray()

    def header(self, frame_id: str) -> None:
        self.dynamic('iI', 4, 8)                 # builtin_interfaces/Time
        self.const_string(frame_id)

    def doubles(self, n: int) -> None:
        self.const_u32(n)
        if n:
            self.dynamic(f'{n}d', 8, 8 * n)

    def build(self) -> Callable[..., bytes]:
        self._flush()
        parts = [ENCAPSULATION] + self.parts
        structs = [(i, p) for i, p in enumerate(parts) if isinstance(p, struct.Struct)]
        sizes = [len(p.unpack(bytes(p.size))) for _, p in structs]   # values per struct

        def encode(*values: float) -> bytes:
            out = list(parts)
            pos = 0
            for (i, st), n in zip(structs, sizes):
                out[i] = st.pack(*values[pos:pos + n])
                pos += n
            return b''.join(out)
        return encode


def joint_state(frame_id: str, names: Sequence[str], n_position: int, n_velocity: int,
                n_effort: int) -> Callable[..., bytes]:
    """sensor_msgs/JointState: encode(sec, nanosec, *position, *velocity, *effort)."""
    lay = _Layout()
    lay.header(frame_id)
    lay.const_u32(len(names))
    for name in names:
        lay.const_string(name)
    lay.doubles(n_position)
    lay.doubles(n_velocity)
    lay.doubles(n_effort)
    return lay.build()


def point_stamped(frame_id: str) -> Callable[..., bytes]:
    """geometry_msgs/PointStamped: encode(sec, nanosec, x, y, z)."""
    lay = _Layout()
    lay.header(frame_id)
    lay.dynamic('3d', 8, 24)
    return lay.build()


def twist_stamped(frame_id: str) -> Callable[..., bytes]:
    """geometry_msgs/TwistStamped: encode(sec, nanosec, vx, vy, vz, wx, wy, wz)."""
    lay = _Layout()
    lay.header(frame_id)
    lay.dynamic('6d', 8, 48)
    return lay.build()


def wrench_stamped(frame_id: str) -> Callable[..., bytes]:
    """geometry_msgs/WrenchStamped: encode(sec, nanosec, fx, fy, fz, tx, ty, tz)."""
    return twist_stamped(frame_id)   # same layout: header + 6 doubles


def clock() -> Callable[..., bytes]:
    """rosgraph_msgs/Clock: encode(sec, nanosec)."""
    lay = _Layout()
    lay.dynamic('iI', 4, 8)
    return lay.build()


def bool_msg(value: bool) -> bytes:
    """std_msgs/Bool."""
    return ENCAPSULATION + (b'\x01' if value else b'\x00')


def _string(text: str, offset: int) -> tuple[bytes, int]:
    data = text.encode() + b'\x00'
    pad = (-offset) % 4
    out = b'\x00' * pad + struct.pack('<I', len(data)) + data
    return out, offset + len(out)


def diagnostic_array(sec: int, nanosec: int, statuses: Sequence[tuple]) -> bytes:
    """diagnostic_msgs/DiagnosticArray; statuses are (level, name, message, hardware_id,
    [(key, value), ...])."""
    out = [ENCAPSULATION, struct.pack('<iI', sec, nanosec)]
    off = 8
    s, off = _string('', off)
    out.append(s)
    pad = (-off) % 4
    out.append(b'\x00' * pad + struct.pack('<I', len(statuses)))
    off += pad + 4
    for level, name, message, hwid, values in statuses:
        out.append(struct.pack('<B', level))
        off += 1
        for text in (name, message, hwid):
            s, off = _string(text, off)
            out.append(s)
        pad = (-off) % 4
        out.append(b'\x00' * pad + struct.pack('<I', len(values)))
        off += pad + 4
        for key, value in values:
            for text in (key, value):
                s, off = _string(text, off)
                out.append(s)
    return b''.join(out)


def stamp(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a time in nanoseconds."""
    return ns // 1_000_000_000, ns % 1_000_000_000


class Reader:
    """Minimal CDR (little endian) reader for the decoders below."""

    __slots__ = ('data', 'pos')

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[1] != 1:
            raise ValueError('not little-endian CDR')
        self.data = data
        self.pos = 4

    def _align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def u32(self) -> int:
        self._align(4)
        (v,) = struct.unpack_from('<I', self.data, self.pos)
        self.pos += 4
        return v

    def stamp_ns(self) -> int:
        self._align(4)
        sec, nsec = struct.unpack_from('<iI', self.data, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nsec

    def string(self) -> str:
        n = self.u32()
        s = self.data[self.pos:self.pos + n - 1].decode()
        self.pos += n
        return s

    def doubles(self, n: int | None = None) -> tuple[float, ...]:
        if n is None:
            n = self.u32()
        if not n:
            return ()
        self._align(8)
        v = struct.unpack_from(f'<{n}d', self.data, self.pos)
        self.pos += 8 * n
        return v

    def u8(self) -> int:
        v = self.data[self.pos]
        self.pos += 1
        return v


def read_header(r: Reader) -> int:
    ns = r.stamp_ns()
    r.string()                      # frame_id
    return ns


def read_joint_state(data: bytes) -> tuple[int, tuple[str, ...], tuple, tuple, tuple]:
    """sensor_msgs/JointState -> (stamp ns, names, position, velocity, effort)."""
    r = Reader(data)
    ns = read_header(r)
    names = tuple(r.string() for _ in range(r.u32()))
    return ns, names, r.doubles(), r.doubles(), r.doubles()


def read_stamped_vector(data: bytes, n: int) -> tuple[int, tuple[float, ...]]:
    """Header + n doubles: PointStamped (3), TwistStamped / WrenchStamped (6)."""
    r = Reader(data)
    ns = read_header(r)
    return ns, r.doubles(n)


def read_diagnostic_array(data: bytes) -> tuple[int, list[tuple]]:
    """diagnostic_msgs/DiagnosticArray -> (stamp ns, [(level, name, message, hwid,
    {key: value})])."""
    r = Reader(data)
    ns = read_header(r)
    out = []
    for _ in range(r.u32()):
        level = r.u8()
        name, message, hwid = r.string(), r.string(), r.string()
        values = {}
        for _ in range(r.u32()):
            key = r.string()
            values[key] = r.string()
        out.append((level, name, message, hwid, values))
    return ns, out
