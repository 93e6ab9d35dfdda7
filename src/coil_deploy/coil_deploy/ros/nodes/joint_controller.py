"""joint_controller: augmented energy-shaping control (Eq. 3-18, corrected;
core.loop.steps.JointStep).

In: FBG bends, fluoroscopic w, coil growth t_c, the supervisor's verdict.
Out: tendon torques, tip target x*, joint targets, the model-based force estimate.
A non-finite torque is never published: the last finite one is held and ERROR reported.
"""

from __future__ import annotations

from coil_deploy.core.control.joint import JointController, stiffness_check, target_tip
from coil_deploy.core.loop.schedule import Schedule
from coil_deploy.core.loop.steps import (DIAGNOSTICS, FBG, FLUORO, FORCE_ESTIMATE, GROWTH,
                                         JOINT_TARGETS, MARKERS, TIP_TARGET, TORQUE, JointStep)
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.model.kinematics import inverse_kinematics
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.step_node import StepNode


class JointControllerNode(StepNode):
    node_name = 'joint_controller'
    inputs = (FBG, FLUORO, GROWTH)
    outputs = (TORQUE, TIP_TARGET, JOINT_TARGETS, FORCE_ESTIMATE, MARKERS, DIAGNOSTICS)
    trigger = FBG               # realtime: one command per FBG sample

    def make_step(self, v) -> JointStep:
        p = self.p
        model = model_from_values(v)
        # Start-up check of errata 12: K + dg/dq positive definite at the first target
        x, y = target_tip(model, p.force.target, p.growth.initial_helix_length,
                          p.initial.base_displacement)
        ik = inverse_kinematics(model, x, y, p.initial.base_displacement)
        lo, hi = stiffness_check(model, ik.q1, ik.q2)
        self.get_logger().info(f'K + dg/dq at q*(0): eigenvalues {lo:.4f}, {hi:.4f} '
                               + ('(positive definite)' if lo > 0 else '(NOT positive '
                                  'definite: Theorem 3.1 does not hold)'))
        return JointStep(Schedule.from_values(v), model,
                         JointController(model, p.force.target),
                         p.growth.initial_helix_length)


def main(args=None) -> int:
    return run_node('joint_controller', JointControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
