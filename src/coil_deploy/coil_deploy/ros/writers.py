"""Writer identity in a running node: drop samples while a foreign writer is present.

Every subscription a node makes goes through ros.inputs.subscribe, which hands each
sample to ``WriterGuard.admit`` first. The rules are core.safety.writers.WriterIdentity's
(who may publish what: contract.sros2_policy.publishers_of, from graph.py); this module
feeds it what rclpy shows:

* the publishers of each input topic (get_publishers_info_by_topic: node name, namespace,
  endpoint GID), read at once when a subscription reports a new matched publisher (the
  ``matched`` event, which DDS raises before the new writer's first sample is delivered:
  measured here 0.7 ms before it), and polled every POLL_S on the steady clock. The poll
  reads the full list only where it can have changed: the topic's publisher count changed
  (count_publishers, 6 us here against 64 us for the list, whose QoS objects rclpy builds
  in Python), a writer of it awaits its name, the node is not active yet, an expected
  writer is still missing, or FULL_READ_S has passed. Reading every list every 50 ms took
  34 % of a composed lockstep container's executor thread (py-spy, 2026-12-23);
* activation on the first /safety/status a node receives: the plant has been started,
  so every expected writer is there; they are pinned then.

Per-sample identity: rclpy 7.1.6's MessageInfo carries no publisher GID, and the
EventsExecutor the nodes spin (ros.runner.make_executor) does not pass MessageInfo at all
(a callback taking it raises SystemError there; measured), so the publication sequence
number cannot be used either. A sample is therefore accepted only while every publisher
of its topic is pinned (WriterIdentity.sample with gid None); while a foreign one is
present every sample of that topic is dropped (counted, on /diagnostics). A new writer
whose node name the graph does not know yet (rmw_fastrtps learns names from the
participant's ros_discovery_info, which arrives ~1 ms after the endpoint) makes its topic
``suspect`` before activation (samples judged at activation); once the node is active
it is reported by GID at once, and again by name when the name is known.

The node reacts to findings through ``node.on_foreign_writer(finding)`` (the supervisor
breaks, the plant stops, the controllers stop commanding); a node may accept samples
from a foreign-writer topic anyway once it has broken (``node.accept_foreign_samples()``:
the supervisor, whose verdict is a break whatever it computes, keeps the lockstep going).
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

from rclpy.clock import Clock as RosClock, ClockType

from coil_deploy.contract import wire
from coil_deploy.contract.sros2_policy import publishers_of
from coil_deploy.contract.topics import SAFETY_RELEVANT
from coil_deploy.core.safety.writers import FOREIGN_PUBLISHER, WriterIdentity, gid_key

POLL_S = 0.05                     # graph check at 20 Hz (besides the matched events)
FULL_READ_S = 0.5                 # every input's publisher list read at least this often
# Activation waits (samples judged as before it meanwhile) while a writer is nameless in
# this node's graph: measured here, a legitimate writer's name stayed unknown to one node
# for longer than 50 ms at start-up
ACTIVATION_WAIT_S = 2.0
UNKNOWN = ('_NODE_NAME_UNKNOWN_', '_NODE_NAMESPACE_UNKNOWN_')
ACTIVATION_TOPIC = '/safety/status'
# COIL_DEPLOY_WRITERS_DEBUG=1: log every graph read (what get_publishers_info_by_topic gave)
DEBUG = os.environ.get('COIL_DEPLOY_WRITERS_DEBUG') == '1'


class WriterGuard:
    """The writer-identity state of one node (one per node, made by ``guard_of``)."""

    def __init__(self, node) -> None:
        self.node = node
        self.name = node.get_name()
        self.expected: dict[str, tuple[str, ...]] = {}
        self._ids: WriterIdentity | None = None
        self.nameless: dict[bytes, float] = {}      # GID -> monotonic first seen
        self.suspect: set[str] = set()
        self.dropped = 0
        self._reported: tuple = (0, 0, {}, ())   # (dropped, foreign, matched, when) sent
        self.findings: list = []
        self.unnamed: dict = {}     # (topic, GID key) -> a finding that named no node
        self.activation_asked: float | None = None
        # input topic -> system time (time.time()) of its reader's latest new match: when a
        # writer's samples could first reach this node (an outside tool, a test, counts an
        # intruder's detection latency from the first such match in the graph: DDS
        # discovery before it is not the graph's)
        self.matched_wall: dict[str, float] = {}
        self._judge_nameless = False
        self._read: dict[str, tuple[int, float]] = {}   # topic -> (count, when) last read
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        # created in the node's __init__ (the first subscribe): the events executor takes
        # no timers created later
        node.create_timer(POLL_S, self.poll, clock=steady)

    # -- set-up ---------------------------------------------------------------------------
    def add(self, topic: str) -> None:
        if self._ids is not None and self._ids.active:
            raise RuntimeError(f'{self.name}: subscription to {topic} after activation')
        # writers.also_trust: nodes that may also publish every input of this node (a bag
        # replayer feeding a node run alone: launch_scripts/replay.py is 'bag_replay')
        extra = tuple(n.strip() for n in str(getattr(self.node, 'values', {}).get(
            'writers.also_trust', '') or '').split(',') if n.strip())
        self.expected[topic] = tuple(publishers_of(topic)) + extra
        self._ids = None                             # rebuilt with the new input

    @property
    def ids(self) -> WriterIdentity:
        if self._ids is None:
            self._ids = WriterIdentity(self.name, self.expected,
                                       [t for t in self.expected if t in SAFETY_RELEVANT])
        return self._ids

    # -- graph ----------------------------------------------------------------------------
    def refresh(self, topic: str, now: float | None = None) -> None:
        """Read the publishers of ``topic`` from the graph into WriterIdentity."""
        now = time.monotonic() if now is None else now
        endpoints, nameless = [], False
        inp = self.ids.inputs[topic]
        infos = self.node.get_publishers_info_by_topic(topic)
        self._read[topic] = (len(infos), now)       # the poll compares the count with it
        for info in infos:
            gid = bytes(info.endpoint_gid)
            who = (info.node_name, info.node_namespace)
            key = gid_key(gid)
            if (who[0] == UNKNOWN[0] or who[1] == UNKNOWN[1]) and key in inp.pinned \
                    and inp.known.get(key, ('', ''))[0]:
                # a pinned writer shown nameless for a moment (the graph re-reads the names
                # when another participant joins): it is still the writer pinned, not a
                # suspect whose samples would be dropped (a lockstep R3-A with a bystander
                # joining lost the FBG samples of one tick this way and broke on
                # heartbeat_lost: fresh-clone CI, 2026-12-18)
                who = inp.known[key]
            if who[0] == UNKNOWN[0] or who[1] == UNKNOWN[1]:
                first = self.nameless.setdefault(gid, now)
                waited = now - max(first, self.activation_asked or now)
                # Once active, a new writer is foreign whatever its name (every expected
                # writer is pinned or missing): reported by GID at once, the report amended
                # when the name comes (_named). Waiting 50 ms for the name, as until
                # 2026-12-24, was most of the detection latency: the graph's first match
                # to the break 58-91 ms in 24 runs of test_foreign_writer, 3.6-11.8 ms
                # without it. But a writer expected and not seen at activation (this
                # participant discovered it late: measured 60 ms after activation, named
                # 95 ms after appearing) may be it: its name is awaited as at activation
                if (not self.ids.active and not self._judge_nameless) \
                        or (inp.missing and waited < ACTIVATION_WAIT_S):
                    nameless = True                  # judged once its name is known
                    continue
                who = ('', '')
            if self.ids.active and who[0] in inp.missing and who[1].rstrip('/') == '':
                # the expected node's writer, discovered after activation: pinned as it
                # would have been then (names are what the graph says, as at activation)
                inp.pinned.add(gid_key(gid))
                inp.missing = tuple(m for m in inp.missing if m != who[0])
                self.node.get_logger().info(f'writer identity: {topic} <- {who[0]} pinned '
                                            '(discovered after activation)')
            endpoints.append((who[0], who[1], gid))
            if who[0] and self.unnamed:
                self._named(topic, gid, who)
        if DEBUG:
            seen = ([(n, ns, g.hex()[:8]) for n, ns, g in endpoints], nameless)
            if self.__dict__.setdefault('_seen', {}).get(topic) != seen:
                self._seen[topic] = seen
                self.node.get_logger().info(f'writers {topic}: graph {seen[0]}'
                                            f'{" + nameless" if nameless else ""} '
                                            f'(active {self.ids.active})')
        if nameless:
            self.suspect.add(topic)
        else:
            self.suspect.discard(topic)
        self._handle(self.ids.publishers_seen(topic, endpoints, now))

    def _named(self, topic: str, gid: bytes, who: tuple[str, str]) -> None:
        """A writer reported by GID (its name was not known when it was seen) has
        a name now: report it again, named, and let the node amend its break reason."""
        finding = self.unnamed.pop((topic, gid_key(gid)), None)
        if finding is None:
            return
        named = replace(finding.writer, node=who[0], namespace=who[1])
        late_ms = 1e3 * (time.monotonic() - finding.t)
        text = f'{finding.text}: it is {named.describe()} (named {late_ms:.0f} ms later)'
        self.node.get_logger().error(f'{self.name}: {text}')
        react = getattr(self.node, 'on_foreign_writer_named', None)
        if react is not None:
            react(finding, named, late_ms)
        self.report(replace(finding, writer=named, text=text))

    def poll(self) -> None:
        if self.activation_asked is not None and not self.ids.active:
            self.activate()
            return
        now = time.monotonic()
        for topic in self.expected:
            if self._may_have_changed(topic, now):
                self.refresh(topic, now)
        if not self.ids.active:
            return
        # reported when a count changed: also when a foreign writer left (the supervisor's
        # /safety/reset waits for it), and when a writer was matched or pinned
        # (matched_writers)
        state = (self.dropped, len(self.ids.foreign_present()), self.matched_writers(),
                 tuple(sorted(self.matched_wall.items())))
        if state != self._reported:
            self._reported = state
            self.report(None)

    def _may_have_changed(self, topic: str, now: float) -> bool:
        """Whether the poll must read ``topic``'s publisher list again (module docstring)."""
        count, when = self._read.get(topic, (-1, -FULL_READ_S))
        inp = self.ids.inputs[topic]
        return (not self.ids.active or topic in self.suspect or bool(inp.missing)
                or any(t == topic for t, _ in self.unnamed)
                or now - when >= FULL_READ_S or self.node.count_publishers(topic) != count)

    def matched(self, topic: str, event) -> None:
        """A publisher matched (or left) one of our subscriptions: look now."""
        if getattr(event, 'current_count_change', 0) > 0:
            self.matched_wall[topic] = time.time()
        self.refresh(topic)

    def matched_writers(self) -> dict[str, tuple[int, int]]:
        """Input topic -> (writers its reader has matched, writers pinned and usable now).

        The reader's own side of each match (Subscription.get_publisher_count): DDS
        discovery is not symmetric, so a writer that sees this node's reader may still
        send samples this reader drops. On /diagnostics (report) an outside tool, a test
        that injects a sample, can wait until every reader has matched and pinned it."""
        subs = self.node.__dict__.get('input_subscriptions', {})
        out = {}
        for topic, inp in self.ids.inputs.items():
            sub = subs.get(topic)
            if sub is not None:
                usable = 0 if topic in self.suspect else len(inp.pinned)
                out[topic] = (sub.get_publisher_count(), usable)
        return out

    def activate(self) -> None:
        """Pin the writers present now, once every one of them has a name (or after
        ACTIVATION_WAIT_S: then the nameless are foreign)."""
        now = time.monotonic()
        if self.activation_asked is None:
            self.activation_asked = now
        for topic in self.expected:
            self.refresh(topic, now)
        if self.suspect and now - self.activation_asked < ACTIVATION_WAIT_S:
            return                               # poll() tries again
        if self.suspect:
            self._judge_nameless = True          # waited long enough: foreign, by GID
            self.activation_asked = now
            for topic in self.expected:
                self.refresh(topic, now)
        self._handle(self.ids.activate(now))
        missing = {t: i.missing for t, i in self.ids.inputs.items() if i.missing}
        self.node.get_logger().info(
            f'writer identity active ({1e3 * (time.monotonic() - now):.1f} ms): ' + ', '.join(
                f'{t} <- {len(i.pinned)} pinned' for t, i in sorted(self.ids.inputs.items()))
            + (f'; missing at activation: {missing}' if missing else ''))

    # -- samples --------------------------------------------------------------------------
    def admit(self, topic: str) -> bool:
        """Whether to use a sample of ``topic`` that has just arrived."""
        if topic == ACTIVATION_TOPIC and self.activation_asked is None:
            self.activate()
        inp = self.ids.inputs[topic]
        if topic in self.suspect or not inp.present:
            self.refresh(topic)                  # a new writer, or no graph read yet
        if not self.ids.active:
            # before activation (the plant has not started): only a named writer of a node
            # the wiring does not expect drops a sample. A writer still nameless here is
            # judged at activation; dropping its sample would lose a transient-local
            # tick-0 output for good (measured: growth@0 at start-up, a stalled lockstep)
            ok = not any(w.topic == topic and w.node for w in self.ids.foreign_present())
            inp.accepted += ok
            inp.dropped += not ok
        elif topic in self.suspect:
            inp.dropped += 1
            ok = False
        elif not inp.present and inp.missing:
            # no writer in this node's graph yet, the expected one missing since activation:
            # the sample comes from a writer DDS matched before the graph showed it
            # (measured: the plant's FBG writer 560 ms late in a joint controller's graph;
            # dropping them stalled lockstep / broke realtime control). Judged once shown
            ok = True
            inp.accepted += 1
        else:
            ok = self.ids.sample(topic, None, time.monotonic()).accepted
        if not ok:
            self.dropped += 1
            accept = getattr(self.node, 'accept_foreign_samples', None)
            if accept is not None and accept(topic):
                return True
        return ok

    # -- findings -------------------------------------------------------------------------
    def _handle(self, findings) -> None:
        for f in findings:
            self.findings.append(f)
            if not f.writer.node:
                self.unnamed[(f.topic, f.writer.gid)] = f
            self.node.get_logger().error(f'{self.name}: {f.text}')
            react = getattr(self.node, 'on_foreign_writer', None)
            if react is not None:
                react(f)
            self.report(f)

    def report(self, finding) -> None:
        """The counters (and the finding) on /diagnostics, as status '<node>/writers'."""
        pub = getattr(self.node, 'pub_diag', None) or getattr(self.node, 'pub', {}).get(
            '/diagnostics')
        if pub is None or not self.node.context.ok():
            return
        level = 0 if finding is None and not self.ids.foreign_present() else (
            2 if finding is not None and finding.code == FOREIGN_PUBLISHER else 1)
        message = finding.text if finding is not None else (
            f'{self.dropped} samples from foreign writers dropped')
        values = [('writers_dropped_total', str(self.dropped))] + self.ids.diagnostic_values()
        values += [(f'writers_matched{topic}', f'{m} matched, {p} pinned')
                   for topic, (m, p) in sorted(self.matched_writers().items())]
        values += [(f'writers_matched_at{topic}', f'{t:.6f}')
                   for topic, t in sorted(self.matched_wall.items())]
        if finding is not None:
            values += [('code', finding.code), ('topic', finding.topic),
                       ('intruder', finding.writer.describe())]
        ns = self.node.get_clock().now().nanoseconds
        pub.publish(wire.diagnostics(ns, [wire.status_entry(f'{self.name}/writers', level,
                                                            message, values)]))

    def foreign_present(self, safety_only: bool = True) -> list:
        return self.ids.foreign_present(safety_only)


def guard_of(node) -> WriterGuard:
    guard = node.__dict__.get('writer_guard')
    if guard is None:
        guard = node.__dict__['writer_guard'] = WriterGuard(node)
    return guard
