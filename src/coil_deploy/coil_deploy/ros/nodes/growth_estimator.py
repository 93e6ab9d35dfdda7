"""growth_estimator: coil growth t_c, m_c from the injection rate (core.loop.steps.GrowthStep).

In: the operator's injection rate, the supervisor. Out: /coil/growth (t_c, m_c; r_t, r_m).
r_t comes from the constant ratio of Table 4-1 or the Algorithm 2 profile of the
aneurysm mesh (growth.source). After a break no coil is injected.
"""

from __future__ import annotations

from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.growth.source import profile_for_node
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import DIAGNOSTICS, GROWTH, INJECTION, GrowthStep
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.step_node import StepNode


class GrowthEstimatorNode(StepNode):
    node_name = 'growth_estimator'
    inputs = (INJECTION,)
    outputs = (GROWTH, DIAGNOSTICS)

    def make_step(self, values) -> GrowthStep:
        return GrowthStep(Schedule.from_values(values),
                          growth_from_values(values, profile_for_node(values, self.node_name)))


def main(args=None) -> int:
    return run_node('growth_estimator', GrowthEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
