"""The plant's own stops: injection and base motion stop without a break from the
supervisor when the verdicts cannot be had or trusted.

* the dead-man switch (core/safety/deadman.py): the supervisor's process gone (its bond
  closed, line 1) or its verdicts' writer not alive and a verdict due and missing (line
  2); lockstep ends the procedure at once, realtime post_break later;
* a foreign writer on /safety/* (ros/writers.py): the verdicts are no longer trusted;
* the orchestrator gone (bringup.py and the recorder it holds: its bond closed without a
  goodbye): the procedure ends here, then the process leaves, since nobody else will
  stop it.

A mixin of ros/nodes/plant_simulator.py; the final report (``_finish``) carries the
reason (``deadman_reason``) and its values.
"""

from __future__ import annotations

import time

from rclpy.clock import Clock as RosClock, ClockType

from coil_deploy.contract.topics import ARM_TICKS, BOND_ORCHESTRATOR, LIVELINESS_GRACE_S
from coil_deploy.core.safety.deadman import SUPERVISOR, DeadmanSwitch
from coil_deploy.core.safety.liveness import LivenessPolicy
from coil_deploy.ros.bond import BondWatch


class PlantStops:
    """Mixed into the plant node."""

    def init_stops(self) -> None:
        p = self.p
        # the dead-man switch's rules (core/safety/deadman.py)
        self.deadman = DeadmanSwitch(
            LivenessPolicy(LIVELINESS_GRACE_S, p.supervisor.node_silence),
            p.supervisor.heartbeat_timeout, ARM_TICKS * self.P, p.graph.liveliness_lease,
            self.realtime)
        self.supervisor_bond = BondWatch('safety_supervisor')     # the dead-man's first line
        self.deadman_reason = ''
        self.deadman_values: list[tuple[str, str]] = []     # in the final report

    def start_stops(self) -> None:
        """On configure: watch the orchestrator's bond (bringup.py, which holds the
        recorder): gone mid-run, the procedure stops here on its own."""
        self.orchestrator_bond = BondWatch(BOND_ORCHESTRATOR)
        self.create_timer(0.01, self._watch_orchestrator,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def _on_supervisor_liveliness(self, topic: str, event) -> None:
        """The verdicts' writer lost or regained liveliness (the dead-man switch's second
        line)."""
        now = time.monotonic()
        if event.alive_count > 0:
            if self.deadman.liveliness(True, now):
                self.get_logger().warning('/safety/status: writer alive again after a '
                                          'liveliness loss (a lease missed under load, '
                                          'not the supervisor; counted, not logged again)')
        elif event.not_alive_count_change > 0:
            self.deadman.liveliness(False, now)

    def _check_supervisor(self) -> None:
        """Is the supervisor's process gone (core/safety/deadman.py, lines 1 and 2)?"""
        if not self.started or self.finished:
            return
        self.supervisor_bond.poll()
        k = self.plant.tick
        how = self.deadman.gone(
            time.monotonic(), bond_lost=self.supervisor_bond.check(),
            bond_connected=self.supervisor_bond.connected,
            last_verdict=self.last_arrival.get(SUPERVISOR),
            latest_verdict_tick=self.status.latest_tick,
            verdict_missing=k % self.P == 0 and self.status.get(k) is None)
        if how:
            self._deadman(how)

    def _deadman(self, how: str) -> None:
        if not self.started or self.finished or self.deadman_reason:
            return
        k = self.plant.tick
        # dead-man switch: injection and base motion stop (realtime: the run ends
        # post_break later; lockstep cannot go on without verdicts and ends now)
        if self.realtime:
            self.step.stop(k)
        else:
            self.plant.stop()
        self.deadman_reason = self.deadman.reason(how, k * self.sched.h)
        self.get_logger().error(self.deadman_reason)
        if not self.realtime:
            self._finish()

    def on_foreign_writer(self, finding) -> None:
        """A foreign writer on /safety/* (ros/writers.py): the verdicts can no longer be
        trusted: stop injection and base motion now (as the dead-man switch does)."""
        if not finding.topic.startswith('/safety/'):
            return                          # commands: dropped; the supervisor breaks
        if self.realtime:
            with self._rt_lock:
                self._stop_on_its_own(finding.text, end=False)
        else:
            # lockstep ends now: the controllers stop commanding on any /safety/* intruder
            # (ros/control_node.py), so no tick after this one could be computed
            self._stop_on_its_own(finding.text, end=True)

    def _stop_on_its_own(self, why: str, end: bool) -> None:
        """Injection and base motion stop; ``end``: the procedure ends now (lockstep cannot
        go on without trusted verdicts, nor anything without the orchestrator)."""
        if not self.started or self.finished or self.deadman_reason:
            return
        self.step.stop(self.plant.tick)
        self.plant.stop()
        self.deadman_reason = f'{why}: injection and base motion stopped by the plant'
        self.get_logger().error(self.deadman_reason)
        if end:
            self._finish()

    def _watch_orchestrator(self) -> None:
        """10 ms: the orchestrator's bond closed without a goodbye: bringup.py (and its
        recorder) is gone; stop the procedure, then leave (nobody else will stop us).
        Realtime: the loop thread asks the bond every pass first (check_orchestrator)."""
        watch = self.orchestrator_bond
        watch.poll()
        if not watch.lost:
            return
        if self.realtime:
            with self._rt_lock:
                self._orchestrator_lost()
        else:
            self._orchestrator_lost()
        stop = self.__dict__.get('stop_event')
        if time.monotonic() - watch.lost_at > 0.5 and stop is not None and not stop.is_set():
            stop.set()                      # the final report had time to go out

    def check_orchestrator(self) -> None:
        """Realtime, each loop pass (holding _rt_lock): the orchestrator's death mutex asked
        now. With the executor's 10 ms timer alone, a kill -9 of bringup.py took 105 ms to
        the stop: the bond reported 36 ms after the kill, the timer ran 43 ms after that
        (beside SCHED_FIFO nodes; measured 2026-12-24)."""
        if self.orchestrator_bond.check():
            self._orchestrator_lost()

    def _orchestrator_lost(self) -> None:
        """The procedure ends here (realtime: the caller holds _rt_lock)."""
        if not self.started or self.finished or self.deadman_reason:
            return
        watch = self.orchestrator_bond
        ago = time.monotonic() - watch.lost_at
        how = 'its death mutex' if watch.lost_by == 'owner died' else 'its bond socket closed'
        why = (f'orchestrator_lost: bringup.py (the orchestrator and the recorder) is gone '
               f'({how}; seen {ago * 1e3:.0f} ms later)')
        # when the bond saw it (a process killed with -9 has its memory unmapped before its
        # sockets close): the final report says, so a latency can be told apart
        self.deadman_values = [('bond_closed_wall', f'{watch.lost_wall:.6f}')]
        self._stop_on_its_own(why, end=True)
