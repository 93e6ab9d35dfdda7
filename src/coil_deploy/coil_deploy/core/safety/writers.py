"""Writer identity: a node takes each input only from the writers it expects.

Without DDS security any process on the domain may publish a plausible sample on any
topic. A node therefore knows from the wiring which node may publish each of its inputs
and, when it is activated, pins the writers (endpoint GIDs) of those nodes present then;
afterwards a sample is accepted only from a pinned writer. A sample from any other writer
is dropped and counted; on a safety-relevant topic (sensors, commands, /safety/*: the
caller says which) its first sample is a ``foreign_publisher`` finding that names the
topic and the intruder (node name and namespace from the graph, or the GID in hex when
the graph has not shown it), and so is a foreign writer that appears on such a topic even
before it sends anything. A writer that leaves the graph is no longer present
(``foreign_present``: /safety/reset refuses while it lists one). A restarted node has new
writers, so it is foreign until the node is activated again. Subscribers never matter:
only publishers are reported here.

ROS-free: the node passes what rclpy's graph introspection and message info say as plain
data (node name, namespace, GID bytes), the allowed publishers as node names, times as
seconds. Usage::

    ids = WriterIdentity('safety_supervisor', {'/fbg/joint_states': ['plant_simulator']},
                         safety_topics={'/fbg/joint_states'})
    ids.publishers_seen('/fbg/joint_states', [('plant_simulator', '/', gid)], t)
    ids.activate(t)
    verdict = ids.sample('/fbg/joint_states', gid, t)     # verdict.accepted
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

# GIDs are compared at this length: rmw's GID storage is 16 bytes since Iron (24 before);
# a shorter GID is padded with zeros so that one writer has one key on every binding.
GID_SIZE = 24
FOREIGN_PUBLISHER = 'foreign_publisher'    # a break (safety-relevant topic)
FOREIGN_SAMPLE = 'foreign_sample'          # a report only (other topics)


def gid_key(gid) -> bytes:
    """A GID as bytes of GID_SIZE (bytes, bytearray, or a sequence of ints 0..255, as
    rclpy's TopicEndpointInfo.endpoint_gid gives it)."""
    if isinstance(gid, (bytes, bytearray, memoryview)):
        raw = bytes(gid)
    elif isinstance(gid, (list, tuple)) and all(isinstance(b, int) for b in gid):
        if any(not 0 <= b <= 255 for b in gid):
            raise ValueError(f'GID {gid!r}: every element must be a byte (0..255)')
        raw = bytes(gid)
    else:
        raise TypeError(f'GID must be bytes or a sequence of ints, not {type(gid).__name__}')
    if not raw or len(raw) > GID_SIZE:
        raise ValueError(f'GID of {len(raw)} bytes: expected 1..{GID_SIZE}')
    return raw.ljust(GID_SIZE, b'\0')


def gid_hex(key: bytes) -> str:
    """A GID key in hex, without the zero padding of gid_key beyond 16 bytes."""
    return (key[:16] if not key[16:].strip(b'\0') else key).hex()


@dataclass(frozen=True)
class Writer:
    """One writer of one topic, as the graph showed it (node '' when it has not)."""

    topic: str
    gid: bytes                  # gid_key form
    node: str = ''
    namespace: str = ''
    safety: bool = False

    def describe(self) -> str:
        if not self.node:
            return f'an unknown writer (GID {gid_hex(self.gid)})'
        ns = self.namespace.rstrip('/')
        return f'node {ns}/{self.node} (GID {gid_hex(self.gid)})'


@dataclass(frozen=True)
class Finding:
    """A foreign writer reported once: ``code`` is FOREIGN_PUBLISHER on a safety-relevant
    topic (the supervisor breaks with it), FOREIGN_SAMPLE elsewhere (dropped, reported)."""

    code: str
    topic: str
    writer: Writer
    t: float
    text: str                   # 'code: ...', as the supervisor's reasons


@dataclass(frozen=True)
class Verdict:
    """What to do with one sample: use it only when ``accepted``."""

    accepted: bool
    reason: str                 # 'pinned', 'before_activation', 'foreign', 'unattributed'
    writer: Writer | None = None
    finding: Finding | None = None      # set on the first foreign sample of a writer


@dataclass
class _Input:
    allowed: frozenset[str]
    safety: bool
    present: dict[bytes, tuple[str, str]] = field(default_factory=dict)  # gid: (node, ns)
    known: dict[bytes, tuple[str, str]] = field(default_factory=dict)    # ever seen
    pinned: set[bytes] = field(default_factory=set)
    reported: set[bytes] = field(default_factory=set)
    missing: tuple[str, ...] = ()       # expected nodes absent at activation
    accepted: int = 0
    dropped: int = 0


class WriterIdentity:
    """The writer-identity rules of one node (see the module docstring).

    Parameters
    ----------
    node : str
        The node this runs in (for the texts).
    expected : mapping of str to iterable of str
        Every input topic of the node and the node names that may publish it (from
        contract.graph.WIRING, via contract.sros2_policy.publishers_of).
    safety_topics : iterable of str
        The inputs on which a foreign writer is a finding that breaks.
    namespace : str
        The namespace the expected publishers run in.
    """

    def __init__(self, node: str, expected: Mapping[str, Iterable[str]],
                 safety_topics: Iterable[str] = (), namespace: str = '/') -> None:
        if not isinstance(node, str) or not node:
            raise ValueError(f'node must be a non-empty name, not {node!r}')
        if isinstance(safety_topics, str):
            raise TypeError('safety_topics must be an iterable of topic names, not a str')
        self.node, self.namespace = node, namespace
        self.inputs: dict[str, _Input] = {}
        for topic, publishers in expected.items():
            if isinstance(publishers, str):
                raise TypeError(f'{topic}: the allowed publishers must be a sequence of '
                                f'node names, not the str {publishers!r}')
            self.inputs[topic] = _Input(frozenset(publishers), False)
        safety = set(safety_topics)
        for topic in sorted(safety):
            if topic not in self.inputs:
                raise ValueError(f"safety topic '{topic}' is not an input of {node} "
                                 f"(inputs: {', '.join(sorted(self.inputs))})")
            self.inputs[topic].safety = True
        self.active = False
        self.findings: list[Finding] = []

    # -- events ------------------------------------------------------------------------
    def publishers_seen(self, topic: str, endpoints: Iterable[Sequence], t: float
                        ) -> list[Finding]:
        """The publishers of ``topic`` now (every one: a writer missing from the list has
        left), as (node name, namespace, GID). Returns the new findings: a foreign writer
        present on a safety-relevant topic after activation."""
        inp = self._input(topic)
        present = {}
        for endpoint in endpoints:
            try:
                name, ns, gid = endpoint
            except (TypeError, ValueError):
                raise ValueError(f'{topic}: a publisher must be (node name, namespace, GID), '
                                 f'not {endpoint!r}') from None
            present[gid_key(gid)] = (str(name), str(ns))
        inp.present = present
        inp.known.update(present)
        if not self.active:
            return []                   # activation judges what is there then
        return [f for f in (self._on_present(topic, g, t) for g in present) if f]

    def activate(self, t: float) -> list[Finding]:
        """Pin, for every input, the writers of its expected publishers present now; the
        other writers present are foreign. May be called again (a restarted node's new
        writers are pinned then). Returns the new findings."""
        self.active = True
        out = []
        for topic, inp in self.inputs.items():
            inp.pinned = {g for g, who in inp.present.items() if self._expected(inp, who)}
            inp.reported -= inp.pinned
            have = {name for name, ns in (inp.present[g] for g in inp.pinned)}
            inp.missing = tuple(sorted(inp.allowed - have))
            out += [f for f in (self._on_present(topic, g, t) for g in inp.present) if f]
        return out

    def sample(self, topic: str, gid, t: float) -> Verdict:
        """One sample of ``topic`` from the writer ``gid``. ``gid`` None: the binding
        does not say (rclpy before MessageInfo.publisher_gid): accepted only while every
        writer present is pinned (a foreign one not yet seen in the graph goes through)."""
        inp = self._input(topic)
        if gid is None:
            if self.active:
                trusted = all(g in inp.pinned for g in inp.present)
            else:
                trusted = all(self._expected(inp, who) for who in inp.present.values())
            trusted = trusted and bool(inp.present)
            ok_reason = 'pinned' if self.active else 'before_activation'
            return self._count(inp, Verdict(trusted, ok_reason if trusted else 'unattributed'))
        key = gid_key(gid)
        if not self.active:
            who = inp.present.get(key)
            ok = who is not None and self._expected(inp, who)
            return self._count(inp, Verdict(ok, 'before_activation' if ok else 'foreign',
                                            None if ok else self._writer(topic, key)))
        if key in inp.pinned:
            return self._count(inp, Verdict(True, 'pinned'))
        writer = self._writer(topic, key)
        finding = None
        if key not in inp.reported:
            inp.reported.add(key)
            finding = self._finding(topic, writer, t, sent=True)
        return self._count(inp, Verdict(False, 'foreign', writer, finding))

    # -- state ---------------------------------------------------------------------------
    def foreign_present(self, safety_only: bool = False) -> list[Writer]:
        """The foreign writers in the graph now (before activation: those of nodes not
        expected), sorted by topic."""
        out = []
        for topic in sorted(self.inputs):
            inp = self.inputs[topic]
            if safety_only and not inp.safety:
                continue
            for key, who in sorted(inp.present.items(), key=lambda kv: (kv[1], kv[0])):
                if (key not in inp.pinned) if self.active else not self._expected(inp, who):
                    out.append(self._writer(topic, key))
        return out

    def summary(self) -> dict:
        """Counters for diagnostics: per input and in total."""
        topics = {}
        for topic in sorted(self.inputs):
            inp = self.inputs[topic]
            topics[topic] = {'accepted': inp.accepted, 'dropped': inp.dropped,
                             'pinned_writers': len(inp.pinned),
                             'foreign_present': [w.describe() for w in self.foreign_present()
                                                 if w.topic == topic],
                             'missing_at_activation': list(inp.missing)}
        return {'node': self.node, 'active': self.active,
                'accepted': sum(i.accepted for i in self.inputs.values()),
                'dropped': sum(i.dropped for i in self.inputs.values()),
                'foreign_present': len(self.foreign_present()),
                'findings': len(self.findings), 'topics': topics}

    def diagnostic_values(self) -> list[tuple[str, str]]:
        """summary() as DiagnosticStatus key/values (strings)."""
        s = self.summary()
        out = [('writers_accepted', str(s['accepted'])), ('writers_dropped', str(s['dropped'])),
               ('writers_foreign_present', str(s['foreign_present']))]
        for topic, c in s['topics'].items():
            if c['dropped'] or c['foreign_present'] or c['missing_at_activation']:
                out.append((f'writers{topic}', f"dropped {c['dropped']}; foreign present: "
                            f"{', '.join(c['foreign_present']) or 'none'}; missing at "
                            f"activation: {', '.join(c['missing_at_activation']) or 'none'}"))
        return out

    # -- helpers -------------------------------------------------------------------------
    def _input(self, topic: str) -> _Input:
        try:
            return self.inputs[topic]
        except KeyError:
            raise ValueError(f"'{topic}' is not an input of {self.node} (inputs: "
                             f"{', '.join(sorted(self.inputs))})") from None

    def _expected(self, inp: _Input, who: tuple[str, str]) -> bool:
        name, ns = who
        return name in inp.allowed and ns.rstrip('/') == self.namespace.rstrip('/')

    def _writer(self, topic: str, key: bytes) -> Writer:
        name, ns = self.inputs[topic].known.get(key, ('', ''))
        return Writer(topic, key, name, ns, self.inputs[topic].safety)

    def _on_present(self, topic: str, key: bytes, t: float) -> Finding | None:
        """A writer present after activation: foreign unless pinned; a finding the first
        time on a safety-relevant topic."""
        inp = self.inputs[topic]
        if key in inp.pinned or key in inp.reported or not inp.safety:
            return None
        inp.reported.add(key)
        return self._finding(topic, self._writer(topic, key), t, sent=False)

    def _finding(self, topic: str, writer: Writer, t: float, sent: bool) -> Finding:
        inp = self.inputs[topic]
        code = FOREIGN_PUBLISHER if inp.safety else FOREIGN_SAMPLE
        expected = ', '.join(sorted(inp.allowed)) or 'no node'
        if writer.node in inp.allowed:
            who = f'{writer.describe()}, a writer not pinned at activation (a restarted ' \
                  'node or an impostor)'
        else:
            who = writer.describe()
        what = 'sent a sample' if sent else 'appeared (nothing sent yet)'
        action = '' if inp.safety else ': dropped'
        finding = Finding(code, topic, writer, t,
                          f'{code}: {topic} (published by {expected} only): {who} {what}'
                          f'{action}')
        self.findings.append(finding)
        return finding

    @staticmethod
    def _count(inp: _Input, verdict: Verdict) -> Verdict:
        if verdict.accepted:
            inp.accepted += 1
        else:
            inp.dropped += 1
        return verdict


class RemoteFindings:
    """The other nodes' writer findings, from their '<node>/writers' statuses on
    /diagnostics: which nodes see a foreign writer now (a reset is refused while one
    does), and what the supervisor does with a new finding. A node's own participant may
    discover an intruder long before the supervisor's (measured: > 1 s later, or never)."""

    UNKNOWN = re.compile(r'an unknown writer \(GID ([0-9a-f]+)\)')

    def __init__(self, own: str) -> None:
        self.own = own
        self.present: dict[str, bool] = {}      # node -> it sees a foreign writer now

    def status(self, name: str, message: str, values: Mapping[str, str], broken: bool,
               reason: str) -> tuple[str, str] | None:
        """One status of another node: ('break', text) a finding to break with;
        ('amend', reason) the break's reason with the intruder its GID stood for named
        (the node's graph knew it); None: nothing to do."""
        node = name[:-len('/writers')]
        if not name.endswith('/writers') or node == self.own:
            return None
        self.present[node] = values.get('writers_foreign_present', '0') != '0' \
            or values.get('code') == FOREIGN_PUBLISHER
        if values.get('code') != FOREIGN_PUBLISHER:
            return None
        if not broken:
            return 'break', f"{message.split(': it is ')[0]} (seen by {node})"
        m = self.UNKNOWN.search(reason)
        intruder = values.get('intruder', '')
        if m and m.group(1) in intruder and not intruder.startswith('an unknown'):
            return 'amend', reason.replace(m.group(0), f'{intruder} (named by {node})', 1)
        return None

    def seen_by(self) -> list[str]:
        return sorted(n for n, present in self.present.items() if present)


def reset_refusal(local: Sequence[Writer], seen_by: Sequence[str], reason: str
                  ) -> str | None:
    """Why /safety/reset must keep the break while a foreign writer is present (``local``:
    on this node's inputs; ``seen_by``: other nodes that see one), None if none is."""
    head = 'break kept: foreign_publisher: a writer the wiring does not allow is '
    if local:
        return head + 'present: ' + '; '.join(f'{w.topic}: {w.describe()}' for w in local)
    if seen_by:
        return head + f'still present (seen by {", ".join(seen_by)}): {reason}'
    return None
