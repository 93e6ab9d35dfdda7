"""base_controller: constraint preservation (Eq. 4-22, corrected; core.loop.steps.BaseStep).

In: fluoroscopic w, the joint controller's tip target x*, the supervisor.
Out: base velocity wdot, C_join at the measured w, the centre-line error Delta_w.
"""

from __future__ import annotations

from coil_deploy.core.control.base import base_controller_from_values
from coil_deploy.core.control.constraints import FeasibleRegion, beta_star
from coil_deploy.core.growth.source import max_growth_rate, profile_for_node
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import (DELTA_W, DIAGNOSTICS, FLUORO, REGION, TIP_TARGET, WDOT,
                                         BaseStep)
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.step_node import StepNode


class BaseControllerNode(StepNode):
    node_name = 'base_controller'
    inputs = (FLUORO, TIP_TARGET)
    outputs = (WDOT, DELTA_W, REGION, DIAGNOSTICS)
    trigger = FLUORO            # realtime: one command per fluoroscopy sample

    def make_step(self, values) -> BaseStep:
        model = model_from_values(values)
        region = FeasibleRegion(model, self.p.base.centre_line_cuts)
        max_rate = max_growth_rate(values, profile_for_node(values, self.node_name))
        core = base_controller_from_values(values, model, region, max_rate)
        self.get_logger().info(f'beta = {core.beta:.6g} m/s (beta* = '
                               f'{beta_star(model, max_rate):.6g} m/s, Eq. 4-34), '
                               f'eps = {core.epsilon:g} m, active from '
                               f'{core.start_time:g} s' if core.enabled else
                               'base fixed (base.enabled false)')
        return BaseStep(Schedule.from_values(values), region, core)


def main(args=None) -> int:
    return run_node('base_controller', BaseControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
