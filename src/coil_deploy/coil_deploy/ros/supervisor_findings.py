"""The safety supervisor's answer to writers that do not belong: its own writer guard's
findings (ros/writers.py) and the other nodes' (their `<node>/writers` status on
/diagnostics, core/safety/writers.py RemoteFindings) break the procedure with
`foreign_publisher`, name the intruder once its node name is known, and refuse
/safety/reset while an intruder is present.

A mixin of ros/nodes/safety_supervisor.py; the rules are core/safety/writers.py's, the
break between ticks is ros/supervisor_watch.py's ``_break_now``.
"""

from __future__ import annotations

import struct

from coil_deploy.contract import cdr, wire
from coil_deploy.core.safety.writers import FOREIGN_PUBLISHER, RemoteFindings, reset_refusal
from coil_deploy.ros.inputs import subscribe


class SupervisorFindings:
    """Mixed into the supervisor node."""

    def init_findings(self) -> None:
        self.remote = RemoteFindings(self.node_name)    # the other nodes' writer findings

    def configure_findings(self) -> None:
        # the other nodes' writer findings: a node whose participant discovered an
        # intruder first (measured: the supervisor's saw it > 1 s later, or never, while
        # the joint controller's dropped its samples and starved the lockstep)
        subscribe(self, '/diagnostics', self._on_diagnostics)

    def on_foreign_writer(self, finding) -> None:
        """A foreign writer on a safety-relevant input (ros/writers.py): break now, naming
        the topic and the intruder."""
        if finding.code != FOREIGN_PUBLISHER:
            return                          # elsewhere: dropped and reported only
        self._break_now(finding.text)

    def _on_diagnostics(self, data: bytes) -> None:
        """Another node's writer finding ('<node>/writers'): break now with its text,
        saying who saw it, or name in the break's reason the intruder its GID stood for."""
        if b'/writers' not in data:
            return                          # (cheap: most diagnostics are not findings)
        try:
            _, statuses = cdr.read_diagnostic_array(data)
        except (ValueError, IndexError, UnicodeDecodeError, struct.error):
            return
        for _, name, message, _, values in statuses:
            state = self.core.state
            action = self.remote.status(name, message, values, state.broken, state.reason)
            if action is None:
                continue
            what, text = action
            if what == 'break':
                self._break_now(text)
            else:
                state.reason = text
                self._announce_amended()

    def _announce_amended(self) -> None:
        reason = self.core.state.reason
        self.get_logger().error(f'break reason amended: {reason}')
        ns = self.get_clock().now().nanoseconds
        self.pub_diag.publish(wire.diagnostics(ns, [wire.status_entry(
            self.node_name, 2, reason,
            [('broken', 'true'), ('reason', reason), ('amends', 'true')])]))

    def on_foreign_writer_named(self, finding, named, late_ms: float) -> None:
        """The intruder of a break reported by GID (its node name came later, under load
        up to ~100 ms measured here): the reason names its node from now on, and the
        amended reason goes out on /diagnostics at once ('amends': summary.json takes it)."""
        state, old = self.core.state, finding.writer.describe()
        if not state.broken or old not in state.reason:
            return
        state.reason = state.reason.replace(
            old, f'{named.describe()} (named {late_ms:.0f} ms after the break)', 1)
        self._announce_amended()

    def accept_foreign_samples(self, topic: str) -> bool:
        """Once broken, the verdict is a break whatever is computed: the samples of a topic
        with a foreign writer keep the lockstep schedule going (never /safety/*: they set
        when the run ends)."""
        return self.core.state.broken and not topic.startswith('/safety/')

    def reset_refused(self) -> str | None:
        """Why /safety/reset must be refused now: a foreign writer present, here or seen
        by another node (None: the rules decide)."""
        return reset_refusal(self.writer_guard.foreign_present(safety_only=False),
                             self.remote.seen_by(), self.core.state.reason)
