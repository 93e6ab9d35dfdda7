"""The safety supervisor's watch in wall time: when its rules about the other nodes and
the sensors are applied, outside the tick schedule.

The rules are core/safety's (pure, unit-tested without DDS): which watched node is lost
(lost_nodes.LostNodeJudge, on liveliness events, process bonds and silences), a hung node
in lockstep (liveness.LockstepWatchdog), a silent sensor stream in realtime
(supervisor.stale) and a watch pass too late to judge (sensor_checks.WatchStall). This
mixin of ros/nodes/safety_supervisor.py schedules them: a 5 ms steady timer (the
realtime watch or the lockstep watchdog), the liveliness callbacks of the watched
outputs, and a break decided between ticks (``_break_now``: lockstep re-issues the
verdict of the last computed tick as a break, so the plant, waiting on the tick before,
holds its commands and stops injection and base motion).
"""

from __future__ import annotations

import time

from rclpy.clock import Clock as RosClock, ClockType

from coil_deploy.contract.sros2_policy import edges
from coil_deploy.contract.topics import ARM_TICKS, LIVELINESS_GRACE_S
from coil_deploy.core.loop.steps import FBG, FLUORO, GROWTH, INJECTION, STATUS, TORQUE, WDOT, \
    SupervisorStep
from coil_deploy.core.safety.liveness import LivenessPolicy, LockstepWatchdog
from coil_deploy.core.safety.lost_nodes import LostNodeJudge, lost_text
from coil_deploy.core.safety.sensor_checks import WatchStall
from coil_deploy.ros.bond import BondWatch
from coil_deploy.ros.qos import node_lease

# The node outputs the supervisor watches (liveliness) and its names for them
# (topics.LIVELY_TOPICS: one per node; the joint controller's force estimate comes from
# the torque's process)
WATCHED = {GROWTH: ('growth',), TORQUE: ('torque', 'force_estimate'), WDOT: ('wdot',),
           INJECTION: ('injection',)}
WATCH_PERIOD_S = 0.005      # the watch pass (steady clock)


class SupervisorWatch:
    """Mixed into the supervisor node (a StepNode carrying SupervisorStep)."""

    def init_watch(self) -> None:
        p = self.p
        self.heartbeat_timeout = p.supervisor.heartbeat_timeout
        # the lockstep hung-node rule (core/safety/liveness.py); this node feeds it
        self.watchdog = LockstepWatchdog(self.heartbeat_timeout,
                                         p.supervisor.first_output_timeout)
        self._verdict_wall = time.monotonic()
        # which watched node is lost: the rules (core/safety/lost_nodes.py)
        self.lost_nodes = LostNodeJudge(
            LivenessPolicy(LIVELINESS_GRACE_S, p.supervisor.node_silence), WATCHED,
            self.heartbeat_timeout, ARM_TICKS * self.P, self.P, self.realtime)
        # the watched nodes' process bonds (ros/bond.py), by watched topic
        # (the node the wiring names as each output's publisher: its bond is named after it)
        wiring = edges()
        self.node_bonds = {topic: BondWatch(wiring[topic][0][0]) for topic in WATCHED}
        self._first_stamp = None            # realtime: the first FBG stamp (plant start)
        # realtime: a staleness verdict of a watch pass that ran more than half a sensor
        # timeout late is put off once (core/safety/sensor_checks.py WatchStall)
        self.watch_stall = WatchStall(0.5 * p.supervisor.sensor_timeout)

    def start_watch(self) -> None:
        """The watch pass timer (on configure)."""
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WATCH_PERIOD_S,
                          self._realtime_watch if self.realtime else self._watchdog,
                          clock=steady)

    def _now_t(self) -> float:
        """The time a break decided now is stamped with: the control tick whose verdict
        comes next (lockstep), the ROS time (realtime)."""
        if self.realtime:
            return self.get_clock().now().nanoseconds * 1e-9
        return self.next_tick * self.sched.h

    def _publish_now(self) -> None:
        """Realtime: a break decided outside a sensor callback goes out at once."""
        self._publish(self._encoded(self.get_clock().now().nanoseconds,
                                    self.step.verdict_now()))

    def _realtime_watch(self) -> None:
        """Realtime: a sensor stream silent for longer than supervisor.sensor_timeout
        (wall time since its last sample arrived) breaks; so does a lost node."""
        may_judge = self.watch_stall.may_judge(time.monotonic())
        fbg = self.core.streams.get('/fbg/joint_states')
        if fbg is None or fbg.stamp is None:
            return                          # not started
        if self._first_stamp is None:
            self._first_stamp = fbg.stamp
        if (fbg.stamp - self._first_stamp) / self.sched.h >= self.end_tick - self.P:
            return                          # the procedure is over: the plant has stopped
        self._check_lost()
        if time.monotonic() - self._verdict_wall > 0.02:
            self._publish_now()             # no sample to answer: the verdict still goes out
        if not may_judge:
            # this 5 ms watch ran late: the supervisor's own process had not run, and the
            # silence it would measure is its own (the samples are still queued here);
            # the next pass judges
            if self.watch_stall.deferred == 1:
                self.get_logger().warning(
                    'staleness verdict put off one pass: this process had not run for '
                    f'{1e3 * self.watch_stall.late_by:.0f} ms (counted, not logged again)')
            return
        was = self.core.state.broken
        self.core.stale(time.monotonic(), self._now_t(), 'wall time')
        if self.core.state.broken and not was:
            self._publish_now()

    def _on_liveliness(self, topic: str, event) -> None:
        """A watched writer's liveliness changed. No writer alive means its process is
        gone (kill -9, a crash) - or, on an overloaded machine, that DDS missed the lease
        (measured here: at start-up, and rarely mid-run). So a loss breaks only when that
        output is also due and missing (``_check_lost``); a writer alive again is cleared."""
        now = time.monotonic()
        if event.alive_count > 0:
            if self.lost_nodes.liveliness(topic, True, now):
                self.get_logger().warning(
                    f'{topic}: writer alive again after a liveliness loss (a lease '
                    'missed under load, not the node; counted, not logged again)')
        elif event.not_alive_count_change > 0:
            self.lost_nodes.liveliness(topic, False, now)

    def _check_lost(self) -> None:
        """Is a watched node lost (core/safety/lost_nodes.py)? Then break naming it."""
        if self.step.last_inputs is None:
            return          # (before the start, start-up load can starve DDS of a lease)
        for bond in self.node_bonds.values():
            bond.poll()
        k = self.next_tick
        loss = self.lost_nodes.judge(
            time.monotonic(), k, self.end_tick,
            bonds_lost={t for t, b in self.node_bonds.items() if b.lost},
            bonds_connected={t for t, b in self.node_bonds.items() if b.connected},
            silent=set(self.step.silent), last_arrival=self.last_arrival,
            due=lambda: self._lost_candidates(k))
        if loss is None:
            return
        if not self.realtime:
            self._lost(k, list(loss.outputs), None, loss.since, loss.how)
        elif not self.core.state.broken:
            text = (self._lost_text(list(loss.outputs), waited=loss.since) if loss.silence
                    else self._lost_text(list(loss.outputs), since=loss.since, how=loss.how))
            self.core.force_break(self._now_t(), text)
            self._publish_now()

    def _watchdog(self) -> None:
        """Lockstep heartbeat check (steady clock): the plant's sensors of the tick have
        arrived but a node's output of the tick before has not, for longer than the
        timeout: that node is lost. Break, naming it; then work from the sensors alone."""
        self._check_lost()
        k = self.next_tick
        if self.realtime or self.step.silent or k > self.end_tick or k == 0:
            return
        found = self.watchdog.check(k, self._sensors_in(k), self._missing(k),
                                    time.monotonic(), self._verdict_wall)
        if found:
            self._lost(k, *found)

    def _lost(self, k: int, missing: list[str], waited: float | None,
              since: float | None = None, how: str | None = None) -> None:
        """Break for a lost node (watchdog: ``waited`` s without its output; bond or
        liveliness: None) and go on from the sensors alone."""
        s = self.sched
        names = sorted(set(self.step.silent) | {m.split('@')[0] for m in missing})
        self.step.lost(names, self._lost_text(names, k - self.P, waited, since, how))
        if self._sensors_in(k):
            self.on_input()             # tick k computes without the lost outputs
            return
        # The plant is stuck on the tick before: the verdict already given for that tick
        # is re-issued as a break, so the plant can hold the lost command and stop
        # injection and base motion.
        prev = k - self.P
        state = self.core.force_break(prev * s.h, self.step.lost_reason)
        outputs = self._verdict(prev * s.h_ns, state, prev)
        status = self.pubs[STATUS]
        given = [d for p, d in self.done.get(prev, []) if p is status]
        if given != [d for p, d in outputs if p is status]:
            self._publish(outputs)          # (not when that verdict was a break already)
            self.done[prev] = outputs

    def _lost_text(self, names: list[str], tick: int | None = None, waited=None,
                   since=None, how=None) -> str:
        return lost_text(names, None if tick is None else tick * self.sched.h, waited, since,
                         how, node_lease(self))

    def _sensors_in(self, k: int) -> bool:
        """Whether the plant's sensor samples of tick k (if it has any) have arrived."""
        s = self.sched
        return not s.sensors_at(k) or (self.stores[FBG].get(s.fbg_tick(k)) is not None and
                                       self.stores[FLUORO].get(s.fluoro_tick(k)) is not None)

    def _missing(self, k: int) -> list[tuple[str, bool]]:
        """The inputs tick k lacks: ('name@tick', whether that stream has delivered)."""
        return [(f'{SupervisorStep.NAMES[topic]}@{tick}', store.latest_tick is not None)
                for topic, store, tick in self.requirements(k)
                if tick is not None and store.get(tick) is None]

    def _lost_candidates(self, k: int) -> list[str]:
        """Missing inputs of tick k from streams that have delivered before: a node that
        has not yet spoken is not 'lost' by its lease (the watchdog's first-output rule
        covers it)."""
        return [m for m, delivered in self._missing(k) if delivered]

    def _break_now(self, reason: str) -> None:
        """Break outside the tick schedule and say so at once (lockstep: the verdict of
        the last computed tick is re-issued as a break, as for a lost node)."""
        if self.core.state.broken:
            return
        if self.realtime:
            self.core.force_break(self._now_t(), reason)
            self._publish_now()
            return
        prev = self.next_tick - self.P
        state = self.core.force_break(max(prev, 0) * self.sched.h, reason)
        if prev >= 0:
            outputs = self._verdict(prev * self.sched.h_ns, state, prev)
            self._publish(outputs)
            self.done[prev] = outputs
