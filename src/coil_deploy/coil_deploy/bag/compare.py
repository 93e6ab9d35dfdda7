"""Compare two bags topic by topic: message counts, stamps and values.

Used by the agreement test (graph versus in-process), the determinism test (two graph
runs) and ``make golden`` (a new recording versus the committed one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader

from coil_deploy.bag.writer import TYPESTORE

# Topics whose messages come from several publishers or at free times: compared as sets
# of stamps, not one by one.
UNORDERED = ('/diagnostics', '/visualization/markers')


@dataclass
class TopicDiff:
    topic: str
    count_a: int
    count_b: int
    identical: int           # messages whose wire bytes are equal
    max_abs_diff: float      # largest difference of any numeric field (NaN: not compared)
    first_diff_stamp: float | None

    @property
    def equal(self) -> bool:
        return self.count_a == self.count_b and self.identical == self.count_a

    def line(self) -> str:
        mark = 'same' if self.equal else 'DIFFERS'
        return (f'{self.topic:34s} {mark:7s} n {self.count_a:6d} / {self.count_b:6d}, '
                f'identical {self.identical:6d}, max |diff| {self.max_abs_diff:.3g}'
                + (f', first at t = {self.first_diff_stamp:.4f} s'
                   if self.first_diff_stamp is not None else ''))


def read_messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """{topic: [(header stamp or log time ns, raw bytes)]} in bag order."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with AnyReader([Path(bag)], default_typestore=TYPESTORE) as reader:
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            out_stamp = _stamp(msg)
            stamp = log_ns if out_stamp is None else out_stamp
            out.setdefault(conn.topic, []).append((stamp, bytes(raw), msg))
    return out


def _stamp(msg) -> int | None:
    """The sample time a message describes: its header stamp (a MarkerArray's first
    marker's, a Clock's clock); None if it has none (Bool)."""
    for holder in (msg, *(getattr(msg, 'markers', None) or [])[:1]):
        header = getattr(holder, 'header', None)
        if header is not None:
            return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
    clock = getattr(msg, 'clock', None)
    if clock is not None:
        return clock.sec * 1_000_000_000 + clock.nanosec
    return None


def _numbers(msg) -> list[float]:
    """Every numeric leaf of a message, in field order."""
    vals: list[float] = []

    def walk(x):
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            vals.append(float(x))
        elif hasattr(x, '__dataclass_fields__'):
            for name in x.__dataclass_fields__:
                walk(getattr(x, name))
        elif isinstance(x, (list, tuple)):
            for y in x:
                walk(y)
        elif hasattr(x, 'dtype'):
            vals.extend(float(v) for v in x.ravel())
    walk(msg)
    return vals


def _padded(raw: bytes) -> bytes:
    """CDR allows end padding to a 4-byte boundary; the middleware adds it on the wire."""
    return raw + b'\x00' * (-len(raw) % 4)


def compare(bag_a: Path, bag_b: Path, topics=None) -> list[TopicDiff]:
    a, b = read_messages(bag_a), read_messages(bag_b)
    names = sorted(set(a) | set(b)) if topics is None else list(topics)
    diffs = []
    for topic in names:
        ma = sorted(a.get(topic, []), key=lambda m: m[0])
        mb = sorted(b.get(topic, []), key=lambda m: m[0])
        if topic in UNORDERED:
            sa, sb = sorted(s for s, *_ in ma), sorted(s for s, *_ in mb)
            same = sum(1 for x, y in zip(sa, sb) if x == y)
            diffs.append(TopicDiff(topic, len(ma), len(mb), same if len(sa) == len(sb)
                                   else min(same, len(ma)), math.nan, None))
            continue
        identical, worst, first = 0, 0.0, None
        for (sa, ra, xa), (sb, rb, xb) in zip(ma, mb):
            if _padded(ra) == _padded(rb):
                identical += 1
                continue
            na, nb = _numbers(xa), _numbers(xb)
            d = max((abs(p - q) for p, q in zip(na, nb)), default=math.inf)
            if len(na) != len(nb):
                d = math.inf
            worst = max(worst, d)
            if first is None:
                first = min(sa, sb) * 1e-9
        diffs.append(TopicDiff(topic, len(ma), len(mb), identical, worst, first))
    return diffs
