"""The plant's lockstep driver: after publishing control tick k it waits until the
torque, base velocity, injection and supervisor verdict stamped k have arrived, applies
them and integrates to the next control tick (core/loop/steps.py PlantStep); a tick held
too long re-sends its samples (lockstep.stall_recovery); tick 0 waits for its readers.

A mixin of ros/nodes/plant_simulator.py's PlantSimulator, whose state it drives (the
plant, its step, the per-tick input stores, the publishers, the dead-man switch)."""

from __future__ import annotations

import time

from rclpy.clock import Clock as RosClock, ClockType
from std_msgs.msg import Header

from coil_deploy.contract.graph import WIRING
from coil_deploy.contract.topics import RECORDER_PROGRESS
from coil_deploy.core.loop.steps import CLOCK, FBG, FLUORO, INJECTION, STATUS, TORQUE, WDOT
from coil_deploy.core.safety.sensor_checks import resends_allowed
from coil_deploy.ros.inputs import tick_of
from coil_deploy.ros.publications import repeating
from coil_deploy.ros.qos import qos

# after a break, a missing command is awaited this long before it is held (a live node's
# comes within milliseconds; two of the 30 ms leases this was first measured with)
HOLD_AFTER_S = 0.06


class LockstepDriving:
    def init_lockstep(self) -> None:
        """The driver's state (in the constructor, both modes: the callbacks read it)."""
        p = self.p
        self.stall_recovery = p.lockstep.stall_recovery
        self.max_resends = resends_allowed(self.values)     # re-sends of one stalled tick
        self._resends: dict[int, int] = {}      # tick -> re-sends of its samples
        self._wait_tick, self._wait_wall = -1, 0.0
        self.held: set[int] = set()             # commands held after a break (lost nodes)
        self.recorder_lag = int(round(p.sim.recorder_lag / self.sched.h))
        self.recorded_tick = -1
        self._first_tick_pending = False        # tick 0 waits for matched readers

    def configure_lockstep(self) -> None:
        """The recorder's progress (flow control) and the driver's steady timers; they
        idle until /plant/start (created in the configure transition's callback: the
        EventsExecutor of rclpy 7.1.6 takes them, measured)."""
        if self.recorder_lag:
            self.create_subscription(Header, RECORDER_PROGRESS.name, self._on_recorder,
                                     qos(RECORDER_PROGRESS.role))
        steady = RosClock(clock_type=ClockType.STEADY_TIME)   # not sim time: it stalls
        self.create_timer(self.stall_recovery / 4, self._resend_if_stalled, clock=steady)
        self.create_timer(0.005, self._watch, clock=steady)

    def start_lockstep(self) -> None:
        self._first_tick_pending = True         # sent by _watch once the readers match
        self._watch()

    def _on_recorder(self, msg: Header) -> None:
        self.recorded_tick = tick_of(msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec,
                                     self.h_ns)
        self._on_input()

    def _on_input(self) -> None:
        if self.realtime or not self.started or self.finished:
            return
        k = self.plant.tick
        if k % self.P:
            return
        if self.recorder_lag and k - self.recorded_tick > self.recorder_lag:
            return                          # let the recorder catch up: nothing is lost
        got = [self.torque.get(k), self.wdot.get(k), self.injection.get(k), self.status.get(k)]
        if got[3] is True:
            # the break: injection and base motion stop now, whatever else is missing
            self.step.stop(k)
        if any(g is None for g in got):
            if not self._hold_allowed(k, got):
                return
            # after a break a lost node's command is held (ZOH; injection and base are
            # stopped anyway); without a verdict the dead-man switch has stopped the run
            held = (self.plant.tau, self.plant.wdot, self.plant.injection, True)
            got = [g if g is not None else hv for g, hv in zip(got, held)]
        tau, wdot, inj, broken = got
        t_in = time.perf_counter()
        for store in (self.torque, self.wdot, self.injection, self.status):
            store.by_tick.pop(k - 4 * self.P, None)
        # Apply tick k and integrate to the next control tick, publishing on the way
        published = self.step.step(k, {TORQUE: tau, WDOT: wdot, INJECTION: inj,
                                       STATUS: broken})
        if self.step.ended:
            self._finish()
            return
        self._publish_tick(published)
        self._last_progress = time.monotonic()
        self.profile.add('step_and_publish', time.perf_counter() - t_in)

    def _hold_allowed(self, k: int, got) -> bool:
        """Commands may be held at tick k once the supervisor has broken (its verdict of k
        says so) and the missing ones have been awaited for HOLD_AFTER_S (a live
        node's command arrives within milliseconds)."""
        if got[3] is not True:
            return False
        missing = {i for i, g in enumerate(got[:3]) if g is None}
        if missing <= self.held:
            return True                 # held before: that node is gone, do not wait again
        if self._wait_tick != k:
            self._wait_tick, self._wait_wall = k, time.monotonic()
            return False
        if time.monotonic() - self._wait_wall > HOLD_AFTER_S:
            self.held |= missing
            return True
        return False

    def _readers_matched(self) -> bool:
        """Every reader the wiring names for the plant's volatile lockstep streams (the
        sensors, /clock) is matched with this node's writer (DDS-level, not the graph)."""
        return all(self.pub[t].get_subscription_count() >= len(WIRING[t][1])
                   for t in (FBG, FLUORO, CLOCK))

    def _send_first_tick(self) -> None:
        """Tick 0 goes out once every wiring reader of the sensors and /clock is matched,
        or after lockstep.stall_recovery (then the re-sends take over). The orchestrator
        activates the plant once its own graph shows every endpoint, but a reader can be
        matched with the plant's writer later than that: a volatile tick-0 sample sent
        before is lost for it, and three re-sends 0.25 s apart did not always cover the gap
        (a lockstep stuck at tick 0, make faults 2026-12-18)."""
        waited = time.monotonic() - self.t_wall0
        if not self._readers_matched() and waited < self.stall_recovery:
            return
        self._first_tick_pending = False
        if waited >= self.stall_recovery:
            self.get_logger().warning(
                f'lockstep start: not every reader of the sensors and /clock matched after '
                f'{waited * 1e3:.0f} ms; tick 0 sent (re-sent while unanswered)')
        self._publish_tick()
        self._last_progress = time.monotonic()

    def _watch(self) -> None:
        """Steady 5 ms check in lockstep: the first tick; re-try a held tick; the dead-man
        switch."""
        if self.realtime or not self.started or self.finished:
            return
        if self._first_tick_pending:
            self._send_first_tick()
            return
        k = self.plant.tick
        self._on_input()
        if self.finished or self.plant.tick != k:
            return
        self._check_supervisor()
        if self.finished:
            return
        if self._wait_tick != k:
            self._wait_tick, self._wait_wall = k, time.monotonic()
        how = self.deadman.silent(           # a hung supervisor (deadman.py, line 3)
            time.monotonic(), spoken=self.status.latest_tick is not None,
            waiting_since=self._wait_wall if self.status.get(k) is None else None)
        if how:
            self._deadman(how)


    def _resend_if_stalled(self) -> None:
        """Waiting lockstep.stall_recovery for a command (a message lost while discovery
        settled):
        publish the waiting tick's sensor samples and /clock again, and say what is
        missing. The nodes repeat their own outputs likewise (ControlNode)."""
        if self.finished or self.realtime or not self.started or self._first_tick_pending:
            return
        last = getattr(self, '_last_progress', self.t_wall0)
        if time.monotonic() - last > self.stall_recovery:
            k = self.plant.tick
            # as long as a heartbeat timeout (a reader that matched after the first copies
            # went out gets none of them; with two re-sends only, a CI graph hung at tick 0),
            # and no more: the supervisor takes more copies for a sensor_burst
            # (core/safety/sensor_checks.py resends_allowed)
            resends = self._resends.get(k, 0)
            if resends >= self.max_resends:
                return
            resends += 1
            self._resends = {k: resends}          # (the count of this tick only)
            missing = [n for n, s in (('torque', self.torque), ('wdot', self.wdot),
                                      ('injection', self.injection), ('status', self.status))
                       if s.get(k) is None]
            behind = (f', recorder at tick {self.recorded_tick}' if self.recorder_lag and
                      k - self.recorded_tick > self.recorder_lag else '')
            self.get_logger().warning(f'lockstep waiting at tick {k} for {missing}{behind}: '
                                      f'repeating its sensor samples and /clock ({resends})')
            with repeating(self):
                for topic, data in self._last_sent:
                    self.pub[topic].publish(data)
            self._last_progress = time.monotonic()
