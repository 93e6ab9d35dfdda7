"""plant_simulator: the patient and the robot (core.plant), at 1 kHz RK4.

Publishes the sensors (FBG bends, fluoroscopic w) at their rates with their latency and
noise, the ground truth, markers, and in lockstep /clock. Subscribes the commands and
the supervisor. Lockstep: after publishing control tick k it waits until the torque,
base velocity, injection and supervisor status stamped k have arrived, applies them and
integrates to the next control tick. Realtime: a wall timer integrates the ticks due,
commands held between arrivals. A break (or, in realtime, a silent supervisor: the
dead-man's switch) stops injection and base motion at once.
"""

from __future__ import annotations

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray
from rclpy.clock import Clock as RosClock, ClockType
from coil_deploy.ros.managed import ManagedNode

from coil_deploy.contract import wire
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.plant.physics import plant_from_values
from coil_deploy.core.safety.deadman import SUPERVISOR, DeadmanSwitch
from coil_deploy.core.safety.liveness import LivenessPolicy
from coil_deploy.core.safety.sensor_checks import resends_allowed
from coil_deploy.core.loop.steps import (CLOCK, FBG, FLUORO, INJECTION, STATUS, TORQUE, WDOT,
                                         PlantStep)
from coil_deploy.bag.encoders import encode
from coil_deploy.core.growth.source import profile_for_node
from coil_deploy.ros.profiling import TickProfile, realtime_report
from coil_deploy.ros.realtime import DeadlineLoop
from coil_deploy.ros.bond import BondServer, BondWatch
from coil_deploy.contract.graph import WIRING
from coil_deploy.contract.topics import BOND_ORCHESTRATOR, BOND_PLANT
from coil_deploy.ros.inputs import (TickInputs, bool_value, joint_values, status_broken, subscribe, tick_of, vector_values)
from coil_deploy.ros.parameters import declare_mode, declare_scenario_parameters
from coil_deploy.ros.qos import qos, topic_qos
from coil_deploy.ros.publications import repeating
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.writers import guard_of
from coil_deploy.contract.topics import (ARM_TICKS, FBG_JOINTS, LIVELINESS_GRACE_S,
                                LIVELINESS_LEASE_S, RECORDER_PROGRESS)
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.bag.markers import RclpyBackend

NAME = 'plant_simulator'
REALTIME_WARMUP_S = 0.5     # realtime: the longest warm-up before the 1 ms grid starts
WARMUP_ANSWERS = 25         # ... ended by this many FBG samples in a row answered
WARMUP_ANSWER_S = 0.002     # ... each within this time (one control period)


class PlantSimulator(ManagedNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__(NAME, **node_kwargs)
        v = declare_scenario_parameters(self, NAME)
        self.realtime = declare_mode(self)
        # realtime: physics runs in its own loop thread (_realtime_pass); every callback
        # that touches the plant's state holds this lock, as each loop pass does
        self._rt_lock = threading.Lock()
        self._rt_loop, self._rt_thread = None, None
        if self.realtime:
            for name in ('_on_torque', '_on_wdot', '_on_injection', '_on_status', '_on_break',
                         '_on_stop', '_on_supervisor_liveliness'):
                setattr(self, name, self._locked(getattr(self, name)))
        self.values = v
        self.model = model_from_values(v)
        self.plant = plant_from_values(v, self.model,
                                       growth_from_values(v, profile_for_node(v, NAME)))
        self.sched = Schedule.from_values(v)
        self.P = self.sched.period
        self.h_ns = self.sched.h_ns
        self.region = FeasibleRegion(self.model, v['base.centre_line_cuts'])
        # the plant's logic under the lockstep contract (core/loop/steps.py)
        h = v['sim.time_step']
        self.step = PlantStep(self.sched, self.plant, self.region,
                              int(round(v['scenario.duration'] / h)),
                              int(round(v['sim.post_break_duration'] / h)))
        self.backend = RclpyBackend()
        self._sent_tick = -1
        self._resends: dict[int, int] = {}     # tick -> re-sends of its samples
        self.torque, self.wdot, self.injection, self.status = (TickInputs() for _ in range(4))
        # the dead-man switch's rules (core/safety/deadman.py)
        self.deadman = DeadmanSwitch(
            LivenessPolicy(LIVELINESS_GRACE_S, v['supervisor.node_silence']),
            v['supervisor.heartbeat_timeout'], ARM_TICKS * self.P, LIVELINESS_LEASE_S,
            self.realtime)
        self.supervisor_bond = BondWatch('safety_supervisor')     # the dead-man's first line
        self.held: set[int] = set()         # commands held after a break (lost nodes)
        self.recorder_lag = int(round(v['sim.recorder_lag'] / self.sched.h))
        self.recorded_tick = -1
        self.started = False
        self._first_tick_pending = False    # lockstep: tick 0 waits for matched readers
        self.finished = False
        self.latencies: list[float] = []
        self.late_steps = 0                 # realtime: loop passes with > 1 tick due
        self.steps = 0
        self._last_sent: list = []
        self.last_status_wall = None
        self.verdicts = 0                   # /safety/status arrivals (realtime warm-up)
        self.profile = TickProfile()        # COIL_DEPLOY_PROFILE=1 (ros/profiling.py)
        self.stall_recovery = v['lockstep.stall_recovery']
        self.max_resends = resends_allowed(v)   # re-sends of one stalled tick
        self._wait_tick, self._wait_wall = -1, 0.0
        self.deadman_reason = ''
        self.get_logger().info(f'constructed ({"realtime" if self.realtime else "lockstep"}), '
                               f'T = {v["scenario.duration"]} s, control every {self.P} ticks')

    def configure_endpoints(self) -> None:
        def q(name):
            return topic_qos(name, self.realtime)
        self.pub = {n: self.profile.timed(self.create_publisher(t, n, q(n)), n) for n, t in (
            ('/fbg/joint_states', JointState), ('/fluoro/base_displacement', JointState),
            ('/plant/contact_force', WrenchStamped), ('/plant/tip_position', PointStamped),
            ('/visualization/markers', MarkerArray), ('/diagnostics', DiagnosticArray))}
        if not self.realtime:
            self.pub['/clock'] = self.profile.timed(self.create_publisher(Clock, '/clock',
                                                                   q('/clock')), '/clock')
        subscribe(self, '/catheter/tendon_torque_cmd', self._on_torque)
        subscribe(self, '/catheter/base_velocity_cmd', self._on_wdot)
        subscribe(self, '/coil/injection_rate_cmd', self._on_injection)
        # the dead-man's switch: the supervisor's verdicts carry a liveliness lease
        subscribe(self, '/safety/status', self._on_status, self._on_supervisor_liveliness)
        if self.recorder_lag and not self.realtime:
            self.create_subscription(Header, RECORDER_PROGRESS.name, self._on_recorder,
                                     qos(RECORDER_PROGRESS.role))
        subscribe(self, '/safety/break', self._on_break)
        # process bonds (ros/bond.py): the controllers and the supervisor learn at once
        # that this process is gone; this one watches the orchestrator (bringup.py, which
        # holds the recorder): gone mid-run, the procedure stops here on its own
        self.bond = BondServer(BOND_PLANT)
        self.orchestrator_bond = BondWatch(BOND_ORCHESTRATOR)
        self.create_timer(0.01, self._watch_orchestrator,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.create_service(Trigger, '/plant/start', self._on_start)
        self.create_service(Trigger, '/plant/stop', self._on_stop)
        # The timers idle until /plant/start (created here, in the configure transition's
        # callback: the EventsExecutor of rclpy 7.1.6 takes them, measured)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)   # not sim time: it stalls
        if self.realtime:
            # absolute 1 ms deadlines (no drift) in a loop thread, not a timer
            # (ros/realtime.py); the thread starts with /plant/start
            self._rt_loop = DeadlineLoop(self.h_ns, self._realtime_pass)
        else:
            self.create_timer(self.stall_recovery / 4, self._resend_if_stalled, clock=steady)
            self.create_timer(0.005, self._watch, clock=steady)

    # -- inputs ------------------------------------------------------------------------
    def _on_torque(self, data: bytes) -> None:
        ns, tau = joint_values(data, FBG_JOINTS, field=4)
        if self.realtime:
            # sensor-to-command latency: the command's stamp is the FBG sample it answers
            self.latencies.append((self.get_clock().now().nanoseconds - ns) * 1e-6)
            self.torque.put(len(self.latencies), tau)
        else:
            self.torque.put(tick_of(ns, self.h_ns), tau)
        self.profile.since_tick('torque')
        self._on_input()

    def _on_wdot(self, data: bytes) -> None:
        ns, v = vector_values(data, 6)
        self.wdot.put(tick_of(ns, self.h_ns), v[0])
        self.profile.since_tick('wdot')
        self._on_input()

    def _on_injection(self, data: bytes) -> None:
        ns, v = vector_values(data, 6)
        self.injection.put(tick_of(ns, self.h_ns), v[0])
        self.profile.since_tick('injection')
        self._on_input()

    def _on_status(self, data: bytes) -> None:
        ns, broken = status_broken(data)
        self.status.put(tick_of(ns, self.h_ns), broken)
        self.last_status_wall = time.monotonic()
        self.verdicts += 1
        self.profile.since_tick('status')
        self._on_input()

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
            time.monotonic(), bond_lost=self.supervisor_bond.lost,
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

    def _on_break(self, data: bytes) -> None:
        if bool_value(data) and self.realtime:
            self.step.stop(self.plant.tick)

    # -- trust and process loss ----------------------------------------------------------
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
        recorder) is gone; stop the procedure, then leave (nobody else will stop us)."""
        watch = self.orchestrator_bond
        watch.poll()
        if not watch.lost:
            return
        ago = time.monotonic() - watch.lost_at
        if self.started and not self.finished:
            why = (f'orchestrator_lost: bringup.py (the orchestrator and the recorder) is gone '
                   f'(its bond socket closed; seen {ago * 1e3:.0f} ms later)')
            if self.realtime:
                with self._rt_lock:
                    self._stop_on_its_own(why, end=True)
            else:
                self._stop_on_its_own(why, end=True)
        stop = self.__dict__.get('stop_event')
        if ago > 0.5 and stop is not None and not stop.is_set():
            stop.set()                      # the final report had time to go out

    def _on_start(self, request, response):
        if not self.active:
            response.success, response.message = False, 'not active (lifecycle): activate first'
            return response
        if self.started:
            response.success, response.message = False, 'already started'
            return response
        self.started = True
        self.t_wall0 = time.monotonic()
        if not self.realtime:
            self._first_tick_pending = True     # sent by _watch once the readers match
            self._watch()
        else:
            self._rt_thread = threading.Thread(target=self._realtime_loop, daemon=True,
                                               name='plant_realtime_loop')
            self._rt_thread.start()
        response.success, response.message = True, 'started'
        return response

    def _on_stop(self, request, response):
        """End the procedure now (the orchestrator was interrupted): injection and base
        motion stop, the final report names the tick reached."""
        if not self.started or self.finished:
            response.success, response.message = False, 'not running'
            return response
        self.plant.stop()
        self._finish(outcome='interrupted')
        response.success, response.message = True, f'stopped at tick {self.plant.tick}'
        return response

    # -- lockstep ----------------------------------------------------------------------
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
        says so) and the missing ones have been awaited for two liveliness leases (a live
        node's command arrives within milliseconds)."""
        if got[3] is not True:
            return False
        missing = {i for i, g in enumerate(got[:3]) if g is None}
        if missing <= self.held:
            return True                 # held before: that node is gone, do not wait again
        if self._wait_tick != k:
            self._wait_tick, self._wait_wall = k, time.monotonic()
            return False
        if time.monotonic() - self._wait_wall > 2.0 * LIVELINESS_LEASE_S:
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

    def _publish_tick(self, published=None) -> None:
        """What the plant published (its current tick's samples, truth, markers and, in
        lockstep, /clock unless given): encoded and sent. The sensor samples and /clock of
        the newest control tick are kept for a re-send (stall recovery)."""
        for k_pub, topic, stamp, payload in (self.step.publish() if published is None
                                             else published):
            if topic == CLOCK and self.realtime:
                continue                        # realtime: wall clock, no /clock
            if k_pub % self.P == 0 and k_pub != self._sent_tick:
                self._sent_tick, self._last_sent = k_pub, []
                self.profile.new_tick()
            data = encode(topic, self._ns(stamp), payload, self.backend)
            if topic in (FBG, FLUORO, CLOCK):
                self._last_sent.append((topic, data))
            self.pub[topic].publish(data)

    def _ns(self, tick: int) -> int:
        ns = tick * self.h_ns
        return self.wall_ns0 + ns if self.realtime else ns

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

    def _finish(self, outcome: str | None = None) -> None:
        self.finished = True
        self.bond.close()                   # an orderly end: the plant is not 'lost'
        k = self.plant.tick
        ns = self._ns(k)
        outcome = outcome or ('break' if self.plant.stopped else 'completed')
        for line in self.profile.report():
            print(line, flush=True)
        self.get_logger().info(f'procedure finished at t = {k * self.sched.h:.3f} s: {outcome}')
        values = [('finished', 'true'), ('outcome', outcome), ('tick', str(k))]
        if self.deadman_reason:
            values.append(('reason', self.deadman_reason))
        if self.realtime and self.latencies[getattr(self, '_lat_from', 0):]:
            import numpy as np
            a = np.asarray(self.latencies[getattr(self, '_lat_from', 0):])
            values += [('latency_p50_ms', f'{np.percentile(a, 50):.4f}'),
                       ('latency_p99_ms', f'{np.percentile(a, 99):.4f}'),
                       ('latency_max_ms', f'{a.max():.4f}'), ('commands', str(a.size)),
                       ('late_tick_fraction', f'{self.late_steps / max(1, self.steps):.6f}')]
        if self.realtime and self._rt_loop is not None and self._rt_loop.passes:
            import numpy as np
            lag = 1e-6 * np.asarray(self._rt_loop.lateness_ns)
            if self.profile.on:                          # where the misses were
                for line in realtime_report(lag, self.latencies[getattr(self, '_lat_from', 0):]):
                    print(line, flush=True)
            values += [('deadline_misses', str(self._rt_loop.deadline_misses)),
                       ('wakeup_lateness_max_ms', f'{lag.max():.4f}'),
                       ('warmup_ms', f'{getattr(self, "warmup_ms", 0.0):.1f}'),
                       ('loop_passes', str(self._rt_loop.passes)),
                       ('wakeup_lateness_p99_ms', f'{np.percentile(lag, 99):.4f}'),
                       ('realtime_setup', getattr(self, 'rt_setup', 'normal scheduling'))]
        self.pub['/diagnostics'].publish(wire.diagnostics(ns, [wire.status_entry(
            NAME, 0, f'procedure finished: {outcome}', values)]))

    # -- realtime ----------------------------------------------------------------------
    @property
    def wall_ns0(self) -> int:
        if not hasattr(self, '_wall_ns0'):
            self._wall_ns0 = self.get_clock().now().nanoseconds
        return self._wall_ns0

    def _locked(self, callback):
        def guarded(*args):
            with self._rt_lock:
                return callback(*args)
        return guarded

    def _realtime_loop(self) -> None:
        """The loop thread: SCHED_FIFO at realtime.priority (if set and allowed), then
        physics on the absolute 1 ms grid from t_wall0 until the procedure ends."""
        from coil_deploy.ros.realtime import configure_thread, warning_once
        v = self.values
        cpu, priority = v['realtime.cpu'], v['realtime.priority']
        # one above every node's executor: this loop alone has a deadline every 1 ms, and
        # a FIFO thread is not preempted by others of its own priority
        setup = configure_thread(min(99, priority + 1) if priority else 0,
                                 () if cpu < 0 else (cpu,), lock=v['realtime.lock_memory'])
        # the executor thread's callbacks hand the GIL over within 0.2 ms, not 5 ms
        import sys
        sys.setswitchinterval(2e-4)
        self.rt_setup = setup.describe()
        warning = warning_once(setup)
        if warning:
            self.get_logger().warning(f'loop thread: {warning}')
        elif setup.priority and not setup.refused:
            self.get_logger().info(f'loop thread: {self.rt_setup}')
        # Warm-up on the initial state (the physics does not run yet): tick 0's samples go
        # out at the sensor rate, stamped with the wall time, until the graph answers each
        # within WARMUP_ANSWER_S (WARMUP_ANSWERS in a row), at most REALTIME_WARMUP_S; an
        # answer is a torque command and a supervisor verdict. The first samples through
        # each node cost tens of ms (first-call work, writer identity activation): on the
        # running grid that held commands back 30-60 ms and broke R4-A on bend_limit within
        # 0.1 s; counting the joint controller's answers alone, the supervisor was still
        # activating when the grid started and broke on sensor_stale (measured). The
        # plant's own writer identity activation (on the first verdict) once took 81 ms
        # of its executor thread after the grid had started (2026-12-19): the warm-up
        # also lasts until that activation is done
        period = self.sched.fbg.period * self.sched.h         # the FBG sample period
        identity = guard_of(self).ids
        t_warm = time.monotonic()
        answered = 0
        while time.monotonic() - t_warm < REALTIME_WARMUP_S and \
                (answered < WARMUP_ANSWERS or not identity.active) \
                and not self._rt_loop.stop.is_set():
            with self._rt_lock:
                self._wall_ns0 = self.get_clock().now().nanoseconds
                seen, verdicts = len(self.latencies), self.verdicts
                self._publish_tick()
            sent = time.monotonic()
            while (len(self.latencies) == seen or self.verdicts == verdicts) \
                    and time.monotonic() - sent < period:
                time.sleep(0.0002)
            answered = answered + 1 if time.monotonic() - sent < WARMUP_ANSWER_S else 0
            left = period - (time.monotonic() - sent)
            if left > 0:
                time.sleep(left)
        with self._rt_lock:             # the stamps' origin and the grid's, together
            self.warmup_ms = 1e3 * (time.monotonic() - t_warm)
            self._lat_from = len(self.latencies)    # the procedure's commands only
            self._wall_ns0 = self.get_clock().now().nanoseconds
            t0_ns = time.monotonic_ns()
        try:
            self._rt_loop.run(t0_ns=t0_ns)
        except Exception:               # the run must end, not hang without physics
            import traceback
            self.get_logger().error('realtime loop failed: ' + traceback.format_exc())
            with self._rt_lock:
                if not self.finished:
                    self.plant.stop()
                    self._finish(outcome='failed')

    def stop_loops(self) -> None:
        """Before the node is destroyed (run_node): end the loop thread."""
        if getattr(self, 'bond', None) is not None:
            self.bond.close()               # stopping in order (SIGINT): not a loss
        if self._rt_loop is not None:
            self._rt_loop.stop.set()
        if self._rt_thread is not None and self._rt_thread is not threading.current_thread():
            self._rt_thread.join(timeout=1.0)

    def _realtime_pass(self, due: int) -> bool:
        """One loop pass: integrate the ticks wall time has made due (``due``: whole
        periods since the start); commands held (ZOH). False once the procedure ended."""
        with self._rt_lock:
            if self.finished:
                return False
            self._realtime_step(due)
            return not self.finished

    def _realtime_step(self, due: int) -> None:
        """Integrate to tick ``due``; commands held (ZOH). Holds _rt_lock."""
        # the newest commands (None: none yet, the plant holds what it has)
        self.plant.command(tau=self.torque.latest(), wdot=self.wdot.latest(),
                           injection=self.injection.latest())
        self._check_supervisor()
        st = self.status.latest()
        how = self.deadman.silent(time.monotonic(), spoken=self.last_status_wall is not None,
                                  waiting_since=self.last_status_wall)
        if how and not self.plant.stopped:
            self._deadman(how)
        if st:
            self.step.stop(self.plant.tick)
        self.steps += 1
        if due - self.plant.tick > 1:
            self.late_steps += 1
        while self.plant.tick < due and not self.finished:
            self._publish_tick(self.step.advance(1))
            if self.step.finished():
                self._finish()

def main(args=None) -> int:
    return run_node(NAME, PlantSimulator, args)


if __name__ == '__main__':
    raise SystemExit(main())
