"""operator_console: the operator's injection schedule (Algorithm 1 inputs).

Publishes /coil/injection_rate_cmd: tau_in on [injection_start, injection_stop), zero
otherwise, and zero from the moment it learns of a break (the operator takes over).
A real console replaces this node by publishing the same topic.
"""

from __future__ import annotations

from geometry_msgs.msg import TwistStamped

from coil_deploy.contract import wire
from coil_deploy.core.growth.rate import InjectionSchedule
from coil_deploy.ros.common import run_node, topic_qos
from coil_deploy.ros.control_node import ControlNode


class OperatorConsoleNode(ControlNode):
    node_name = 'operator_console'

    def __init__(self, **node_kwargs) -> None:
        super().__init__(**node_kwargs)
        self.schedule = InjectionSchedule.from_values(self.values)
        self.pub = self.create_publisher(TwistStamped, '/coil/injection_rate_cmd',
                                         topic_qos('/coil/injection_rate_cmd'))
        self.ns0 = None

    def requirements(self, k: int) -> list:
        prev = self.sched.previous(k)
        return [] if prev is None else [('status', self.status, prev)]

    def compute(self, k: int, ns: int) -> list:
        rate = 0.0 if self.broken_before(k) else self.schedule.rate_at(k)
        return [(self.pub, wire.injection(ns, rate))]

    def compute_realtime(self, ns: int) -> list:
        # The procedure starts with the plant, seen as the supervisor's first verdict (it
        # answers the first sensor sample), not when this process started.
        if self.status.latest_tick is None:
            return [(self.pub, wire.injection(ns, 0.0))]
        self.ns0 = ns if self.ns0 is None else self.ns0
        k = int((ns - self.ns0) // self.h_ns)
        rate = 0.0 if self.broken_before(0) else self.schedule.rate_at(k)
        return [(self.pub, wire.injection(ns, rate))]


def main(args=None) -> int:
    return run_node('operator_console', OperatorConsoleNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
