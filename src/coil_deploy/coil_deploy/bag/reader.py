"""Read a coil_deploy rosbag2 bag into numpy time series.

The topics, their types and their contents are the ones fixed in the
project's design contract (design.md, "Topics"). :func:`read_bag` decodes
every design topic it finds with :class:`rosbags.highlevel.AnyReader` and
returns a :class:`RunData`; topics that are not in the contract are ignored,
design topics that are absent (or empty) are listed in
:attr:`RunData.missing_topics`.

Times are in seconds (float64). ``stamp`` is the header stamp (the sim time
of the sample), ``log_time`` the bag's receive/log time. Every series is
sorted by stamp (stable), so plots and settling times run forward in sim time
even when a recorder received messages out of order.

Any problem with the bag itself (missing path, no metadata.yaml, truncated
or corrupt storage file, undecodable message) raises :class:`BagReadError`,
whose message names the file and the problem.

Examples
--------
>>> run = read_bag('runs/demo/bag')                        # doctest: +SKIP
>>> run.contact_force.stamp, run.contact_force.F_e         # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from coil_deploy.contract.topics import TOPICS

__all__ = [
    'DESIGN_TOPICS',
    'BagReadError',
    'DiagnosticRecord',
    'MarkerIndex',
    'MarkerScene',
    'MarkerShape',
    'PolygonSeries',
    'BoolEvents',
    'RunData',
    'TimeSeries',
    'read_bag',
    'read_marker_scenes',
]

#: The design.md topics and their message types (rosbags spelling): contract/topics.py.
DESIGN_TOPICS: dict[str, str] = {t.name: t.type for t in TOPICS}

#: RunData attribute holding each topic.
TOPIC_ATTRIBUTES: dict[str, str] = {
    '/fbg/joint_states': 'joint_states',
    '/fluoro/base_displacement': 'base_displacement',
    '/catheter/tendon_torque_cmd': 'tendon_torque_cmd',
    '/catheter/base_velocity_cmd': 'base_velocity_cmd',
    '/coil/injection_rate_cmd': 'injection_rate_cmd',
    '/coil/growth': 'coil_growth',
    '/controller/tip_target': 'tip_target',
    '/controller/joint_targets': 'joint_targets',
    '/contact/force_estimate': 'force_estimate',
    '/plant/contact_force': 'contact_force',
    '/plant/tip_position': 'tip_position',
    '/constraints/feasible_region': 'feasible_region',
    '/constraints/centre_line_error': 'centre_line_error',
    '/safety/break': 'safety_break',
    '/safety/status': 'safety_status',
    '/diagnostics': 'diagnostics',
    '/visualization/markers': 'markers',
    '/clock': 'clock',
}

MARKERS_TOPIC = '/visualization/markers'

# Joint names of design.md; used to order the arrays when the names are set.
_BEND_NAMES = ('tip_joint_1', 'tip_joint_2')
_BASE_NAMES = ('base_insertion',)
_GROWTH_NAMES = ('coil_helix_length', 'coil_mass')
_DELTA_W_NAMES = ('delta_w',)

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

# visualization_msgs/Marker type and action constants.
_SPHERE, _CYLINDER, _LINE_STRIP, _LINE_LIST, _SPHERE_LIST, _POINTS = 2, 3, 4, 5, 7, 8
_DELETE, _DELETEALL = 2, 3


class BagReadError(ValueError):
    """A bag cannot be read: missing, not a rosbag2 bag, truncated or corrupt.

    The message names the file and what is wrong. The underlying library error,
    if any, is kept in :attr:`original` instead of being chained, so that no
    rosbags traceback reaches the user.
    """

    def __init__(self, message: str, original: BaseException | None = None) -> None:
        super().__init__(message)
        self.original = original


@dataclass
class TimeSeries:
    """Samples of one topic.

    Parameters
    ----------
    topic : str
        Topic name.
    stamp : numpy.ndarray
        Header stamps, shape (N,), seconds.
    log_time : numpy.ndarray
        Bag log times, shape (N,), seconds.
    fields : dict of str to numpy.ndarray
        Decoded values, first axis N. Also readable as attributes
        (``series.F_e`` is ``series.fields['F_e']``).
    """

    topic: str
    stamp: np.ndarray
    log_time: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamp.shape[0])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def __getattr__(self, name: str) -> np.ndarray:
        # Only called when normal lookup fails; guard against recursion in copy/pickle.
        fields = self.__dict__.get('fields')
        if fields is not None and name in fields:
            return fields[name]
        raise AttributeError(f'{type(self).__name__} of {self.__dict__.get("topic")!r} '
                             f'has no field {name!r}')


@dataclass
class PolygonSeries:
    """Stamped polygons (``/constraints/feasible_region``).

    Parameters
    ----------
    topic : str
        Topic name.
    stamp, log_time : numpy.ndarray
        Shape (N,), seconds.
    polygons : list of numpy.ndarray
        One (K, 2) array of (x, y) vertices per message, m.
    """

    topic: str
    stamp: np.ndarray
    log_time: np.ndarray
    polygons: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.polygons)

    def nearest(self, t: float) -> tuple[float, np.ndarray] | None:
        """Return ``(stamp, polygon)`` of the message nearest in stamp to `t`, or None."""
        if not self.polygons:
            return None
        index = int(np.argmin(np.abs(self.stamp - t)))
        return float(self.stamp[index]), self.polygons[index]


@dataclass
class BoolEvents:
    """``std_msgs/Bool`` messages (no header): log time and value.

    Parameters
    ----------
    topic : str
        Topic name.
    log_time : numpy.ndarray
        Shape (N,), seconds.
    data : numpy.ndarray
        Shape (N,), bool.
    """

    topic: str
    log_time: np.ndarray
    data: np.ndarray

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def as_list(self) -> list[tuple[float, bool]]:
        """Return the messages as ``[(log_time, value), ...]``."""
        return [(float(t), bool(v)) for t, v in zip(self.log_time, self.data)]

    def first_true(self) -> float | None:
        """Return the log time of the first True message, or None."""
        hits = np.flatnonzero(self.data)
        return float(self.log_time[hits[0]]) if hits.size else None


@dataclass(frozen=True)
class DiagnosticRecord:
    """One ``diagnostic_msgs/DiagnosticStatus`` of a ``DiagnosticArray``.

    Parameters
    ----------
    stamp, log_time : float
        Header stamp of the array and bag log time, seconds.
    name : str
        Status name (the node).
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE.
    message : str
        Status message.
    values : dict of str to str
        The key-value pairs.
    hardware_id : str
        Hardware id.
    """

    stamp: float
    log_time: float
    name: str
    level: int
    message: str
    values: dict[str, str]
    hardware_id: str = ''


@dataclass
class MarkerIndex:
    """Where the ``MarkerArray`` messages are; they are decoded on demand.

    Parameters
    ----------
    topic : str
        Topic name.
    log_time : numpy.ndarray
        Log time of each MarkerArray in bag order, seconds.
    """

    topic: str
    log_time: np.ndarray

    def __len__(self) -> int:
        return int(self.log_time.shape[0])


@dataclass(frozen=True)
class MarkerShape:
    """A drawable marker in the plane.

    Parameters
    ----------
    ns : str
        Marker namespace ('wall', 'c_join', 'catheter', 'coil', 'target', ...).
    kind : str
        'line' (LINE_STRIP), 'segments' (LINE_LIST), 'points' (POINTS,
        SPHERE_LIST) or 'circle' (SPHERE, CYLINDER).
    points : numpy.ndarray
        (K, 2) world x, y in m (for a circle: its centre, K = 1).
    radius : float
        Circle radius (half of scale.x), m; 0 for other kinds.
    frame_id : str
        Header frame.
    """

    ns: str
    kind: str
    points: np.ndarray
    radius: float = 0.0
    frame_id: str = 'world'


@dataclass
class MarkerScene:
    """The markers of one MarkerArray, by namespace.

    Parameters
    ----------
    log_time : float
        Log time of the MarkerArray, seconds.
    stamp : float or None
        Header stamp of its first marker, seconds.
    shapes : dict of str to list of MarkerShape
        Shapes by namespace.
    """

    log_time: float
    stamp: float | None
    shapes: dict[str, list[MarkerShape]] = field(default_factory=dict)


@dataclass
class RunData:
    """Everything :func:`read_bag` decodes from one bag.

    Each topic attribute is None when its topic is missing. Fields of the
    :class:`TimeSeries` (shape (N, ...) with N samples):

    ======================  ==========================================================
    joint_states            position (N, 2): bends dq1, dq2 (rad)
    base_displacement       w (N,) (m)
    tendon_torque_cmd       effort (N, 2) (N m)
    base_velocity_cmd       wdot (N,) (m/s)
    injection_rate_cmd      tau_in (N,) (m/s)
    coil_growth             t_c (m), m_c (kg), r_t (m/s), r_m (kg/s), all (N,)
    tip_target              xy (N, 2) (m)
    joint_targets           position (N, 2): target bends (rad)
    force_estimate          force (N, 3) (N); F_e (N,) = -|force| (N)
    contact_force           force (N, 3) (N); F_e (N,) = -|force| (N)
    tip_position            xy (N, 2) (m)
    centre_line_error       delta_w (N,) (m)
    clock                   no fields; stamp is the clock time
    ======================  ==========================================================

    ``feasible_region`` is a :class:`PolygonSeries`, ``safety_break`` a
    :class:`BoolEvents`, ``safety_status`` (the supervisor's per-tick verdict) and
    ``diagnostics`` lists of :class:`DiagnosticRecord` (None when missing),
    ``markers`` a :class:`MarkerIndex`.

    Parameters
    ----------
    path : pathlib.Path or None
        The bag read (None for data built in memory).
    message_counts : dict of str to int
        Messages read per design topic present.
    missing_topics : list of str
        Design topics absent from the bag or without messages.
    ignored_topics : list of str
        Topics in the bag that are not design topics (not read).
    warnings : list of str
        Problems that did not stop reading (wrong type, malformed message).
    """

    path: Path | None = None
    joint_states: TimeSeries | None = None
    base_displacement: TimeSeries | None = None
    tendon_torque_cmd: TimeSeries | None = None
    base_velocity_cmd: TimeSeries | None = None
    injection_rate_cmd: TimeSeries | None = None
    coil_growth: TimeSeries | None = None
    tip_target: TimeSeries | None = None
    joint_targets: TimeSeries | None = None
    force_estimate: TimeSeries | None = None
    contact_force: TimeSeries | None = None
    tip_position: TimeSeries | None = None
    feasible_region: PolygonSeries | None = None
    centre_line_error: TimeSeries | None = None
    safety_break: BoolEvents | None = None
    safety_status: list[DiagnosticRecord] | None = None
    diagnostics: list[DiagnosticRecord] | None = None
    markers: MarkerIndex | None = None
    clock: TimeSeries | None = None
    message_counts: dict[str, int] = field(default_factory=dict)
    missing_topics: list[str] = field(default_factory=list)
    ignored_topics: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def topic(self, name: str) -> Any:
        """Return the data of design topic `name` (None if missing)."""
        if name not in TOPIC_ATTRIBUTES:
            raise KeyError(f'{name!r} is not a design.md topic')
        return getattr(self, TOPIC_ATTRIBUTES[name])

    def has(self, name: str) -> bool:
        """Return True if design topic `name` has at least one message."""
        data = self.topic(name)
        return data is not None and len(data) > 0

    def refresh_missing(self) -> list[str]:
        """Recompute :attr:`missing_topics` from the attributes (for data built in memory)."""
        self.missing_topics = [t for t in DESIGN_TOPICS if not self.has(t)]
        return self.missing_topics


# ---------------------------------------------------------------------------
# Field extraction, one function per message kind.


def _stamp(header: Any) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _pick(values: Sequence[float], names: Sequence[str], wanted: Sequence[str]) -> np.ndarray:
    """Return values in the order of `wanted` names; by index when the names do not match.

    Missing entries are NaN, so one malformed message does not shift the series.
    """
    out = np.full(len(wanted), np.nan)
    values = np.asarray(values, dtype=float)
    if names and all(n in names for n in wanted) and len(names) == values.size:
        for i, name in enumerate(wanted):
            out[i] = values[list(names).index(name)]
    else:
        n = min(len(wanted), values.size)
        out[:n] = values[:n]
    return out


class _Collector:
    """Accumulates the rows of one topic, then builds its data object."""

    def __init__(self, topic: str, extract: Callable[[Any], dict[str, Any]]) -> None:
        self.topic = topic
        self.extract = extract
        self.stamps: list[float] = []
        self.log_times: list[float] = []
        self.rows: dict[str, list[Any]] = {}

    def add(self, log_time: float, msg: Any) -> None:
        # Extract first: a malformed message must not leave the lists out of step.
        values = self.extract(msg)
        stamp = _stamp(msg.header)
        self.log_times.append(log_time)
        self.stamps.append(stamp)
        for key, value in values.items():
            self.rows.setdefault(key, []).append(value)

    def build(self) -> TimeSeries:
        stamp = np.asarray(self.stamps, dtype=float)
        order = np.argsort(stamp, kind='stable')
        fields = {k: np.asarray(v, dtype=float)[order] for k, v in self.rows.items()}
        return TimeSeries(self.topic, stamp[order],
                          np.asarray(self.log_times, dtype=float)[order], fields)


def _bends(msg: Any) -> dict[str, Any]:
    return {'position': _pick(msg.position, msg.name, _BEND_NAMES)}


def _efforts(msg: Any) -> dict[str, Any]:
    return {'effort': _pick(msg.effort, msg.name, _BEND_NAMES)}


def _base(msg: Any) -> dict[str, Any]:
    return {'w': _pick(msg.position, msg.name, _BASE_NAMES)[0]}


def _growth(msg: Any) -> dict[str, Any]:
    pos = _pick(msg.position, msg.name, _GROWTH_NAMES)
    vel = _pick(msg.velocity, msg.name, _GROWTH_NAMES)
    return {'t_c': pos[0], 'm_c': pos[1], 'r_t': vel[0], 'r_m': vel[1]}


def _delta_w(msg: Any) -> dict[str, Any]:
    return {'delta_w': _pick(msg.position, msg.name, _DELTA_W_NAMES)[0]}


def _twist_x(key: str) -> Callable[[Any], dict[str, Any]]:
    def extract(msg: Any) -> dict[str, Any]:
        return {key: msg.twist.linear.x}
    return extract


def _point(msg: Any) -> dict[str, Any]:
    return {'xy': (msg.point.x, msg.point.y)}


def _wrench(msg: Any) -> dict[str, Any]:
    f = msg.wrench.force
    norm = math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z)
    # Sign convention of errata 4: compression is negative; 0.0, not -0.0, without contact.
    return {'force': (f.x, f.y, f.z), 'F_e': -norm if norm > 0.0 else 0.0}


def _no_fields(msg: Any) -> dict[str, Any]:
    return {}


_EXTRACTORS: dict[str, Callable[[Any], dict[str, Any]]] = {
    '/fbg/joint_states': _bends,
    '/fluoro/base_displacement': _base,
    '/catheter/tendon_torque_cmd': _efforts,
    '/catheter/base_velocity_cmd': _twist_x('wdot'),
    '/coil/injection_rate_cmd': _twist_x('tau_in'),
    '/coil/growth': _growth,
    '/controller/tip_target': _point,
    '/controller/joint_targets': _bends,
    '/contact/force_estimate': _wrench,
    '/plant/contact_force': _wrench,
    '/plant/tip_position': _point,
    '/constraints/centre_line_error': _delta_w,
}


class _ClockCollector(_Collector):
    def add(self, log_time: float, msg: Any) -> None:
        self.log_times.append(log_time)
        self.stamps.append(msg.clock.sec + msg.clock.nanosec * 1e-9)


class _PolygonCollector(_Collector):
    def __init__(self, topic: str) -> None:
        super().__init__(topic, _no_fields)
        self.polygons: list[np.ndarray] = []

    def add(self, log_time: float, msg: Any) -> None:
        pts = msg.polygon.points
        polygon = np.array([(p.x, p.y) for p in pts], dtype=float).reshape(-1, 2)
        self.stamps.append(_stamp(msg.header))
        self.log_times.append(log_time)
        self.polygons.append(polygon)

    def build(self) -> PolygonSeries:  # type: ignore[override]
        stamp = np.asarray(self.stamps, dtype=float)
        order = np.argsort(stamp, kind='stable')
        return PolygonSeries(self.topic, stamp[order],
                             np.asarray(self.log_times, dtype=float)[order],
                             [self.polygons[i] for i in order])


class _BoolCollector(_Collector):
    def __init__(self, topic: str) -> None:
        super().__init__(topic, _no_fields)
        self.values: list[bool] = []

    def add(self, log_time: float, msg: Any) -> None:
        self.log_times.append(log_time)
        self.values.append(bool(msg.data))

    def build(self) -> BoolEvents:  # type: ignore[override]
        return BoolEvents(self.topic, np.asarray(self.log_times, dtype=float),
                          np.asarray(self.values, dtype=bool))


class _DiagnosticsCollector(_Collector):
    def __init__(self, topic: str) -> None:
        super().__init__(topic, _no_fields)
        self.records: list[DiagnosticRecord] = []
        self.count = 0

    def add(self, log_time: float, msg: Any) -> None:
        self.count += 1
        stamp = _stamp(msg.header)
        for status in msg.status:
            self.records.append(DiagnosticRecord(
                stamp=stamp, log_time=log_time, name=status.name, level=int(status.level),
                message=status.message, values={kv.key: kv.value for kv in status.values},
                hardware_id=status.hardware_id))

    def build(self) -> list[DiagnosticRecord]:  # type: ignore[override]
        return sorted(self.records, key=lambda r: r.stamp)


class _MarkerCounter(_Collector):
    """Only counts: MarkerArrays are large and decoded on demand (read_marker_scenes)."""

    def __init__(self, topic: str) -> None:
        super().__init__(topic, _no_fields)

    def add(self, log_time: float, msg: Any) -> None:
        self.log_times.append(log_time)

    def build(self) -> MarkerIndex:  # type: ignore[override]
        return MarkerIndex(self.topic, np.asarray(self.log_times, dtype=float))


def _make_collector(topic: str) -> _Collector:
    if topic == '/constraints/feasible_region':
        return _PolygonCollector(topic)
    if topic == '/safety/break':
        return _BoolCollector(topic)
    if topic in ('/diagnostics', '/safety/status'):
        return _DiagnosticsCollector(topic)
    if topic == MARKERS_TOPIC:
        return _MarkerCounter(topic)
    if topic == '/clock':
        return _ClockCollector(topic, _no_fields)
    return _Collector(topic, _EXTRACTORS[topic])


# ---------------------------------------------------------------------------
# Opening the bag, with every library error turned into a BagReadError.


def _resolve(path: str | Path) -> Path:
    """Check `path` names a rosbag2 directory (or an .mcap/.db3 file) and return it."""
    bag = Path(path)
    if not bag.exists():
        raise BagReadError(f'{bag}: no such bag (the path does not exist)')
    if bag.is_file() and bag.name == 'metadata.yaml':
        bag = bag.parent
    if bag.is_dir():
        if not (bag / 'metadata.yaml').is_file():
            hint = ''
            if (bag / 'bag' / 'metadata.yaml').is_file():
                hint = f' (did you mean {bag / "bag"}?)'
            raise BagReadError(f'{bag}: not a rosbag2 bag: the directory has no metadata.yaml'
                               f'{hint}')
    elif bag.suffix not in ('.mcap', '.db3'):
        raise BagReadError(f'{bag}: not a rosbag2 bag (expected a bag directory with '
                           'metadata.yaml, or an .mcap or .db3 file)')
    return bag


def _storage_files(bag: Path) -> str:
    """Name the storage file(s) of `bag` for error messages."""
    if bag.is_file():
        return str(bag)
    files = sorted(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3', '.zstd'))
    return ', '.join(str(p) for p in files) if files else f'{bag} (no storage file)'


def _describe(err: BaseException) -> str:
    """The library's reason on one line; the class name only where the text alone is vague."""
    text = ' '.join(str(a) for a in err.args) if err.args else ''
    text = ' '.join(text.split()).rstrip('.')
    if type(err).__module__.startswith('rosbags') and text:
        return text
    return f'{type(err).__name__}: {text}' if text else type(err).__name__


@contextmanager
def _open_reader(bag: Path) -> Iterator[AnyReader]:
    try:
        reader = AnyReader([bag], default_typestore=_TYPESTORE)
        reader.open()
    except Exception as err:  # rosbags raises many kinds on a damaged file
        reason = _describe(err)
        # Metadata problems explain themselves; storage-level ones usually mean damage.
        if not any(word in reason.lower() for word in ('metadata', 'missing', 'yaml')):
            reason += ' (truncated or corrupt file?)'
        raise BagReadError(f'{_storage_files(bag)}: cannot open the bag {bag}: {reason}',
                           err) from None
    try:
        yield reader
    finally:
        with suppress(Exception):
            reader.close()


def _iterate(reader: AnyReader, connections: list[Any], bag: Path
             ) -> Iterator[tuple[Any, int, bytes]]:
    """Yield raw messages; a storage error mid-file becomes a BagReadError."""
    messages = reader.messages(connections=connections)
    count = 0
    while True:
        try:
            item = next(messages)
        except StopIteration:
            return
        except Exception as err:
            raise BagReadError(f'{_storage_files(bag)}: the bag {bag} is truncated or corrupt '
                               f'after {count} messages: {_describe(err)}', err) from None
        count += 1
        yield item


def _deserialize(reader: AnyReader, raw: bytes, connection: Any, log_ns: int,
                 bag: Path) -> Any:
    try:
        return reader.deserialize(raw, connection.msgtype)
    except Exception as err:
        raise BagReadError(f'{_storage_files(bag)}: message on {connection.topic} at log time '
                           f'{log_ns * 1e-9:.9f} s cannot be decoded as {connection.msgtype}: '
                           f'{_describe(err)}', err) from None


def read_bag(path: str | Path) -> RunData:
    """Read the design.md topics of a rosbag2 bag.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag directory (with metadata.yaml), its metadata.yaml, or a single
        .mcap / .db3 storage file.

    Returns
    -------
    RunData
        The decoded series; see :class:`RunData` for the fields.

    Raises
    ------
    BagReadError
        If the path does not exist, is not a rosbag2 bag, or a file is
        truncated or corrupt. The message names the file and the problem.
    """
    bag = _resolve(path)
    run = RunData(path=bag)
    with _open_reader(bag) as reader:
        connections = []
        seen: dict[str, str] = {}
        for conn in reader.connections:
            expected = DESIGN_TOPICS.get(conn.topic)
            if expected is None:
                if conn.topic not in run.ignored_topics:
                    run.ignored_topics.append(conn.topic)
            elif conn.msgtype != expected:
                run.warnings.append(f'{conn.topic} has type {conn.msgtype}, expected {expected}: '
                                    'not read')
            else:
                connections.append(conn)
                seen[conn.topic] = conn.msgtype
        collectors = {topic: _make_collector(topic) for topic in seen}
        malformed: dict[str, int] = {}
        if connections:
            for conn, log_ns, raw in _iterate(reader, connections, bag):
                collector = collectors[conn.topic]
                if conn.topic == MARKERS_TOPIC:
                    collector.add(log_ns * 1e-9, None)
                    continue
                msg = _deserialize(reader, raw, conn, log_ns, bag)
                try:
                    collector.add(log_ns * 1e-9, msg)
                except (AttributeError, TypeError, ValueError, IndexError):
                    # Right type but unusable content (e.g. a ragged array): skip it.
                    malformed[conn.topic] = malformed.get(conn.topic, 0) + 1
    for topic, n in malformed.items():
        run.warnings.append(f'{topic}: {n} malformed message(s) skipped')
    for topic, collector in collectors.items():
        data = collector.build()
        setattr(run, TOPIC_ATTRIBUTES[topic], data)
        count = collector.count if isinstance(collector, _DiagnosticsCollector) else len(data)
        run.message_counts[topic] = count
        if count == 0:
            setattr(run, TOPIC_ATTRIBUTES[topic], None)
            run.warnings.append(f'{topic} is in the bag but has no messages')
    run.missing_topics = [t for t in DESIGN_TOPICS if not run.message_counts.get(t)]
    return run


# ---------------------------------------------------------------------------
# Markers, decoded only for the few times a figure needs.


def _quat_rotate(q: Any, pts: np.ndarray) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm == 0.0:
        return pts  # an all-zero quaternion is common for "unset": treat as identity
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return pts @ rot.T


def _marker_shape(marker: Any) -> MarkerShape | None:
    pos = marker.pose.position
    offset = np.array([pos.x, pos.y, pos.z])
    frame = marker.header.frame_id
    if marker.type in (_SPHERE, _CYLINDER):
        return MarkerShape(marker.ns, 'circle', offset[None, :2].copy(),
                           radius=0.5 * float(marker.scale.x), frame_id=frame)
    kinds = {_LINE_STRIP: 'line', _LINE_LIST: 'segments', _POINTS: 'points',
             _SPHERE_LIST: 'points'}
    if marker.type not in kinds:
        return None
    pts = np.array([(p.x, p.y, p.z) for p in marker.points], dtype=float).reshape(-1, 3)
    pts = _quat_rotate(marker.pose.orientation, pts) + offset
    radius = 0.5 * float(marker.scale.x) if marker.type == _SPHERE_LIST else 0.0
    return MarkerShape(marker.ns, kinds[marker.type], pts[:, :2], radius=radius, frame_id=frame)


def _scene(log_time: float, msg: Any) -> MarkerScene:
    scene = MarkerScene(log_time=log_time, stamp=None)
    for marker in msg.markers:
        if scene.stamp is None:
            scene.stamp = _stamp(marker.header)
        if marker.action == _DELETEALL:
            scene.shapes.clear()
            continue
        if marker.action == _DELETE:
            continue
        shape = _marker_shape(marker)
        if shape is not None:
            scene.shapes.setdefault(marker.ns, []).append(shape)
    return scene


def read_marker_scenes(run: RunData, times: Sequence[float]) -> list[MarkerScene | None]:
    """Decode the MarkerArray nearest in log time to each of `times`.

    Parameters
    ----------
    run : RunData
        A run read by :func:`read_bag` (it needs :attr:`RunData.path`).
    times : sequence of float
        Wanted times, seconds.

    Returns
    -------
    list of MarkerScene or None
        One entry per time; None when the run has no markers. Of several
        MarkerArrays with the same log time the last one is used.

    Raises
    ------
    BagReadError
        If the bag can no longer be read.
    """
    if run.markers is None or len(run.markers) == 0 or run.path is None:
        return [None] * len(times)
    log_time = run.markers.log_time
    wanted: dict[int, list[int]] = {}
    for k, t in enumerate(times):
        right = int(np.searchsorted(log_time, t, side='right'))
        # Candidates: the last message at or before t and the first after it.
        candidates = [i for i in (right - 1, right) if 0 <= i < log_time.size]
        best = min(candidates, key=lambda i: (abs(log_time[i] - t), -i))
        # Prefer the latest of equal log times ("latest MarkerArray per stamp").
        same = np.flatnonzero(log_time == log_time[best])
        wanted.setdefault(int(same[-1]), []).append(k)
    out: list[MarkerScene | None] = [None] * len(times)
    bag = _resolve(run.path)
    with _open_reader(bag) as reader:
        conns = [c for c in reader.connections
                 if c.topic == MARKERS_TOPIC and c.msgtype == DESIGN_TOPICS[MARKERS_TOPIC]]
        for index, (conn, log_ns, raw) in enumerate(_iterate(reader, conns, bag)):
            if index in wanted:
                scene = _scene(log_ns * 1e-9, _deserialize(reader, raw, conn, log_ns, bag))
                for k in wanted[index]:
                    out[k] = scene
            if index >= max(wanted):
                break
    return out
