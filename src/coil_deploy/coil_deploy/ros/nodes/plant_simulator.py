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
ros/plant_stops.py; /plant/start, /plant/stop and the final report are
ros/plant_procedure.py. This file carries messages: decode inputs, step, encode outputs.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from coil_deploy.bag.encoders import encode
from coil_deploy.bag.markers import RclpyBackend
from coil_deploy.contract.topics import BOND_PLANT, FBG_JOINTS
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.growth.source import profile_for_node
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import CLOCK, FBG, FLUORO, PlantStep
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.views import params
from coil_deploy.core.plant.physics import plant_from_values
from coil_deploy.ros.bond import BondServer
from coil_deploy.ros.inputs import (TickInputs, bool_value, joint_values, status_broken,
                                    subscribe, tick_of, vector_values)
from coil_deploy.ros.managed import ManagedNode
from coil_deploy.ros.parameters import declare_mode, declare_scenario_parameters
from coil_deploy.ros.plant_lockstep import LockstepDriving
from coil_deploy.ros.plant_procedure import PlantProcedure
from coil_deploy.ros.plant_realtime import RealtimeDriving
from coil_deploy.ros.plant_stops import PlantStops
from coil_deploy.ros.profiling import TickProfile
from coil_deploy.ros.qos import node_qos
from coil_deploy.ros.runner import run_node

NAME = 'plant_simulator'


class PlantSimulator(PlantProcedure, PlantStops, LockstepDriving, RealtimeDriving,
                     ManagedNode):
    STATUS_NAME = NAME                  # the final report's status (ros/plant_procedure.py)

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NAME, **node_kwargs)
        v = self.values = declare_scenario_parameters(self, NAME)
        self.realtime = declare_mode(self)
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
        self.torque, self.wdot, self.injection, self.status = (TickInputs() for _ in range(4))
        self._sent_tick, self._last_sent = -1, []   # the newest control tick's samples
        self.started = self.finished = False
        self.last_status_wall = None
        self.profile = TickProfile()        # COIL_DEPLOY_PROFILE=1 (ros/profiling.py)
        self.init_stops()
        self.init_lockstep()
        self.init_realtime()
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
        subscribe(self, '/safety/break', self._on_break)
        # process bonds (ros/bond.py): the controllers and the supervisor learn at once
        # that this process is gone; it watches the orchestrator's (ros/plant_stops.py)
        self.bond = BondServer(BOND_PLANT)
        self.start_stops()
        self.create_service(Trigger, '/plant/start', self._on_start)
        self.create_service(Trigger, '/plant/stop', self._on_stop)
        if self.realtime:
            self.configure_realtime()
        else:
            self.configure_lockstep()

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


def main(args=None) -> int:
    return run_node(NAME, PlantSimulator, args)


if __name__ == '__main__':
    raise SystemExit(main())
