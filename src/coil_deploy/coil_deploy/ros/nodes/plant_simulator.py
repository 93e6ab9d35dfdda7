"""plant_simulator: the patient and the robot (core.plant), at 1 kHz RK4.

Publishes the sensors (FBG bends, fluoroscopic w) at their rates with their latency and
noise, the ground truth, markers, and in lockstep /clock. Subscribes the commands and
the supervisor. Lockstep (ros/plant_lockstep.py): after publishing control tick k it
waits until the torque, base velocity, injection and supervisor status stamped k have
arrived, applies them and integrates to the next control tick. Realtime
(ros/plant_realtime.py): a loop thread integrates the ticks due on a 1 ms wall grid,
commands held between arrivals. A break, or a supervisor gone (the dead-man switch,
core/safety/deadman.py), stops injection and base motion at once; the plant's own stops
(the dead-man switch, an intruder on /safety/*, the orchestrator gone) are
ros/plant_stops.py.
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
from coil_deploy.core.params.views import params
from coil_deploy.ros.managed import ManagedNode
from coil_deploy.ros.plant_lockstep import LockstepDriving
from coil_deploy.ros.plant_realtime import RealtimeDriving
from coil_deploy.ros.plant_stops import PlantStops

from coil_deploy.contract import wire
from coil_deploy.bag.encoders import encode
from coil_deploy.bag.markers import RclpyBackend
from coil_deploy.contract.topics import (BOND_PLANT, FBG_JOINTS,
                                         RECORDER_PROGRESS)
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.growth.source import profile_for_node
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import CLOCK, FBG, FLUORO, PlantStep
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.plant.physics import plant_from_values
from coil_deploy.core.safety.sensor_checks import resends_allowed
from coil_deploy.ros.bond import BondServer
from coil_deploy.ros.inputs import (TickInputs, bool_value, joint_values, status_broken,
                                    subscribe, tick_of, vector_values)
from coil_deploy.ros.parameters import declare_mode, declare_scenario_parameters
from coil_deploy.ros.profiling import TickProfile
from coil_deploy.ros.qos import node_qos, qos
from coil_deploy.ros.realtime import DeadlineLoop
from coil_deploy.ros.runner import run_node

NAME = 'plant_simulator'


class PlantSimulator(PlantStops, LockstepDriving, RealtimeDriving, ManagedNode):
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
        p = self.p = params(v)                # typed, frozen (core/params/views.py)
        self.model = model_from_values(v)
        self.plant = plant_from_values(v, self.model,
                                       growth_from_values(v, profile_for_node(v, NAME)))
        self.sched = Schedule.from_values(v)
        self.P = self.sched.period
        self.h_ns = self.sched.h_ns
        self.region = FeasibleRegion(self.model, p.base.centre_line_cuts)
        # the plant's logic under the lockstep contract (core/loop/steps.py)
        h = p.sim.time_step
        self.step = PlantStep(self.sched, self.plant, self.region,
                              int(round(p.scenario.duration / h)),
                              int(round(p.sim.post_break_duration / h)))
        self.backend = RclpyBackend()
        self._sent_tick = -1
        self._resends: dict[int, int] = {}     # tick -> re-sends of its samples
        self.torque, self.wdot, self.injection, self.status = (TickInputs() for _ in range(4))
        self.init_stops()
        self.held: set[int] = set()         # commands held after a break (lost nodes)
        self.recorder_lag = int(round(p.sim.recorder_lag / self.sched.h))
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
        self.stall_recovery = p.lockstep.stall_recovery
        self.max_resends = resends_allowed(v)   # re-sends of one stalled tick
        self._wait_tick, self._wait_wall = -1, 0.0
        self.get_logger().info(f'constructed ({"realtime" if self.realtime else "lockstep"}), '
                               f'T = {p.scenario.duration} s, control every {self.P} ticks')

    def configure_endpoints(self) -> None:
        outputs = [('/fbg/joint_states', JointState), ('/fluoro/base_displacement', JointState),
                   ('/plant/contact_force', WrenchStamped), ('/plant/tip_position', PointStamped),
                   ('/visualization/markers', MarkerArray), ('/diagnostics', DiagnosticArray)]
        if not self.realtime:
            outputs.append(('/clock', Clock))
        self.pub = {n: self.profile.timed(self.create_publisher(t, n, node_qos(self, n)), n)
                    for n, t in outputs}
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
        # that this process is gone; it watches the orchestrator's (ros/plant_stops.py)
        self.bond = BondServer(BOND_PLANT)
        self.start_stops()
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

    def _on_break(self, data: bytes) -> None:
        if bool_value(data) and self.realtime:
            self.step.stop(self.plant.tick)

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
            values += self.deadman_values
        if self.realtime:
            values += self._realtime_values()
        self.pub['/diagnostics'].publish(wire.diagnostics(ns, [wire.status_entry(
            NAME, 0, f'procedure finished: {outcome}', values)]))

    def stop_loops(self) -> None:
        """Before the node is destroyed (run_node): end the loop thread."""
        if getattr(self, 'bond', None) is not None:
            self.bond.close()               # stopping in order (SIGINT): not a loss
        if self._rt_loop is not None:
            self._rt_loop.stop.set()
        if self._rt_thread is not None and self._rt_thread is not threading.current_thread():
            self._rt_thread.join(timeout=1.0)

def main(args=None) -> int:
    return run_node(NAME, PlantSimulator, args)


if __name__ == '__main__':
    raise SystemExit(main())
