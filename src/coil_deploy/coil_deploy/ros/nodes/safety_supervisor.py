"""safety_supervisor: decides and issues the break (Eq. 4-24 and the rules of core.supervisor).

Every control tick it evaluates every rule on the sensors of the tick and the other
nodes' outputs of the tick before, and publishes its verdict on /safety/status (the
plant applies it at once). Its watch in wall time over the other nodes and the sensors
(lost nodes, hung nodes, silent streams) is ros/supervisor_watch.py; its answer to
writers that do not belong (its own findings and the other nodes') is
ros/supervisor_findings.py. The break is latched on /safety/break (reliable, transient
local) with its reason on /diagnostics. /safety/reset (std_srvs/Trigger) clears it only
when no rule fails and no intruder is present, and says why not otherwise.
"""

from __future__ import annotations

import time

from std_srvs.srv import Trigger

from coil_deploy.contract import wire
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.loop.steps import (BREAK, DIAGNOSTICS, FBG, FLUORO, FORCE_ESTIMATE, GROWTH,
                                         INJECTION, STATUS, TORQUE, WDOT, SupervisorStep)
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.safety.supervisor import supervisor_from_values
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.step_node import StepNode
from coil_deploy.ros.supervisor_findings import SupervisorFindings
from coil_deploy.ros.supervisor_watch import WATCHED, SupervisorWatch


class SafetySupervisorNode(SupervisorFindings, SupervisorWatch, StepNode):
    node_name = 'safety_supervisor'
    inputs = (FBG, FLUORO, GROWTH, TORQUE, WDOT, INJECTION, FORCE_ESTIMATE)
    outputs = (STATUS, BREAK, DIAGNOSTICS)
    trigger = FBG               # realtime: one verdict per FBG sample
    stamp_with_sample = False   # realtime: a verdict carries the time it was given

    def make_step(self, v) -> SupervisorStep:
        p = self.p
        self.model = model_from_values(v)
        region = FeasibleRegion(self.model, p.base.centre_line_cuts)
        self.core = supervisor_from_values(v, self.model, region, self.realtime)
        return SupervisorStep(self.sched, self.core, p.growth.initial_helix_length)

    def __init__(self, **node_kwargs) -> None:
        super().__init__(**node_kwargs)
        self.init_watch()
        self.init_findings()

    def configure_endpoints(self) -> None:
        super().configure_endpoints()
        self.configure_findings()
        self.create_service(Trigger, '/safety/reset', self._on_reset)
        self.start_watch()

    def liveliness_callback(self, topic: str):
        return self._on_liveliness if topic in WATCHED else None

    def activated(self) -> None:
        self.pubs[BREAK].publish(wire.safety_break(False))     # latched: no break at start
        super().activated()

    def on_sample(self, topic: str, ns: int, payload) -> None:
        """Every sensor sample, whoever sent it, is checked on arrival
        (core/safety/sensor_checks.py); malformed ones decode as NaN and break."""
        if topic not in (FBG, FLUORO):
            return
        broke = self.step.sample(topic, ns * 1e-9, payload if topic == FBG else (payload,),
                                 self._now_t(), time.monotonic() if self.realtime else None)
        if self.realtime and broke:
            self._publish_now()

    def _verdict(self, ns: int, state, k: int) -> list:
        return self._encoded(ns, self.step.verdict(k, state))

    def _encoded(self, ns: int, outputs: dict) -> list:
        self._verdict_wall = time.monotonic()
        if BREAK in outputs:
            state = self.core.state
            self.get_logger().error(f'BREAK at t = {state.time:.3f} s: {state.reason}')
        return super()._encoded(ns, outputs)

    # -- the plant's loss and the reset -------------------------------------------------
    def on_plant_lost(self, ago: float) -> None:
        """The plant's process is gone (its bond socket closed, ros/bond.py): a death, not
        a stall (a live plant that does not advance keeps its bond)."""
        super().on_plant_lost(ago)
        if self.next_tick > self.end_tick:
            return                          # the run was over
        self._break_now(f'plant_lost: the plant_simulator process is gone after t = '
                        f'{max(0, self.next_tick - self.P) * self.sched.h:.3f} s (its bond '
                        f'socket closed; seen {ago * 1e3:.0f} ms later): commands stopped')

    def _on_reset(self, request, response):
        """/safety/reset: refused while a foreign writer is present (here or seen by
        another node); otherwise the break clears only when no rule fails."""
        refusal = self.reset_refused()
        if refusal is not None:
            response.success, response.message = False, refusal
            return response
        was = self.core.state.broken
        ok, text = self.step.reset(time.monotonic() if self.realtime
                                   else getattr(self.step.last_inputs, 't', 0.0))
        response.success, response.message = ok, text
        if ok and was:
            self.pubs[BREAK].publish(wire.safety_break(False))
        return response


def main(args=None) -> int:
    return run_node('safety_supervisor', SafetySupervisorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
