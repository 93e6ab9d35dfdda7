"""operator_console: the operator's injection schedule (core.loop.steps.OperatorStep).

Publishes /coil/injection_rate_cmd: tau_in on [injection_start, injection_stop), zero
otherwise, and zero from the moment it learns of a break (the operator takes over).
A real console replaces this node by publishing the same topic.
"""

from __future__ import annotations

from coil_deploy.core.growth.rate import InjectionSchedule
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import INJECTION, OperatorStep
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.step_node import StepNode


class OperatorConsoleNode(StepNode):
    node_name = 'operator_console'
    outputs = (INJECTION,)

    def make_step(self, values) -> OperatorStep:
        return OperatorStep(Schedule.from_values(values), InjectionSchedule.from_values(values))


def main(args=None) -> int:
    return run_node('operator_console', OperatorConsoleNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
