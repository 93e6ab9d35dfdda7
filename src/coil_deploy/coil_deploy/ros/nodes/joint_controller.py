"""joint_controller: augmented energy-shaping control (Eq. 3-18, corrected; core).

In: FBG bends, fluoroscopic w, coil growth t_c, the supervisor's verdict.
Out: tendon torques, tip target x*, joint targets, the model-based force estimate.
A non-finite torque is never published: the last finite one is held and ERROR reported.
"""

from __future__ import annotations

from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from coil_deploy.contract import wire
from coil_deploy.core.control.joint import JointController, stiffness_check
from coil_deploy.core.model.kinematics import inverse_kinematics
from coil_deploy.core.control.joint import target_tip
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.ros.common import (Plausible, TickInputs, finite, joint_values,
                                      plausible_bends, plausible_w, run_node, subscribe,
                                      topic_qos)
from coil_deploy.ros.control_node import ControlNode
from coil_deploy.bag.markers import RclpyBackend, target_markers
from coil_deploy.contract.topics import BASE_JOINT, FBG_JOINTS

MARKER_PERIOD_S = 0.1


class JointControllerNode(ControlNode):
    node_name = 'joint_controller'
    event_driven = True        # realtime: one command per sensor sample

    def __init__(self, **node_kwargs) -> None:
        super().__init__(**node_kwargs)
        v = self.values
        self.model = model_from_values(v)
        self.core = JointController(self.model, v['force.target'])
        self.t_c0 = v['growth.initial_helix_length']
        self.fbg, self.fluoro, self.growth = TickInputs(), TickInputs(), TickInputs()
        q = topic_qos
        subscribe(self, '/fbg/joint_states', self._on_fbg)
        subscribe(self, '/fluoro/base_displacement', self._on_fluoro)
        subscribe(self, '/coil/growth', self._on_growth)
        self.pub_tau = self.create_publisher(JointState, '/catheter/tendon_torque_cmd',
                                             q('/catheter/tendon_torque_cmd'))
        self.pub_target = self.create_publisher(PointStamped, '/controller/tip_target',
                                                q('/controller/tip_target'))
        self.pub_qstar = self.create_publisher(JointState, '/controller/joint_targets',
                                               q('/controller/joint_targets'))
        self.pub_force = self.create_publisher(WrenchStamped, '/contact/force_estimate',
                                               q('/contact/force_estimate'))
        self.pub_markers = self.create_publisher(MarkerArray, '/visualization/markers',
                                                 q('/visualization/markers'))
        self.marker_every = max(1, int(round(MARKER_PERIOD_S / (self.P * self.sched.h))))
        self.backend = RclpyBackend()
        self.last_tau = (0.0, 0.0)
        self.good_bends, self.good_w = Plausible(plausible_bends), Plausible(plausible_w)
        self.count = 0
        self.last_level = 0
        # Start-up check of errata 12: K + dg/dq positive definite at the first target
        x, y = target_tip(self.model, v['force.target'], self.t_c0,
                          v['initial.base_displacement'])
        ik = inverse_kinematics(self.model, x, y, v['initial.base_displacement'])
        lo, hi = stiffness_check(self.model, ik.q1, ik.q2)
        self.get_logger().info(f'K + dg/dq at q*(0): eigenvalues {lo:.4f}, {hi:.4f} '
                               + ('(positive definite)' if lo > 0 else '(NOT positive '
                                  'definite: Theorem 3.1 does not hold)'))

    def _on_fbg(self, data: bytes) -> None:
        ns, bends = joint_values(data, FBG_JOINTS)
        self.fbg.put(self.tick_ns(ns), bends)
        self.on_input()
        self.realtime_input()

    def _on_fluoro(self, data: bytes) -> None:
        ns, (w,) = joint_values(data, (BASE_JOINT,))
        self.fluoro.put(self.tick_ns(ns), w)
        self.on_input()

    def _on_growth(self, data: bytes) -> None:
        ns, (t_c,) = joint_values(data, ('coil_helix_length',))
        self.growth.put(self.tick_ns(ns), t_c)
        self.on_input()

    def requirements(self, k: int) -> list:
        s, prev = self.sched, self.sched.previous(k)
        need = []
        if s.sensors_at(k):
            need += [('fbg', self.fbg, s.fbg_tick(k)), ('fluoro', self.fluoro, s.fluoro_tick(k))]
        if prev is not None:
            need += [('growth', self.growth, prev), ('status', self.status, prev)]
        return need

    def compute(self, k: int, ns: int) -> list:
        fk, wk = self.sched.fbg_tick(k), self.sched.fluoro_tick(k)
        if fk is None or wk is None:
            return [(self.pub_tau, wire.torque(ns, *self.last_tau))]   # no sensors yet
        prev = self.sched.previous(k)
        t_c = self.t_c0 if prev is None else self.growth.get(prev)
        return self._control(ns, self.fbg.get(fk), self.fluoro.get(wk), t_c,
                             bool(self.broken_before(k)), k // self.P)

    def compute_realtime(self, ns: int) -> list:
        bends, w = self.fbg.latest(), self.fluoro.latest()
        if bends is None or w is None:
            return []
        t_c = self.growth.latest()
        stamp = self.fbg.latest_tick * self.h_ns     # the sample this command answers
        self.count += 1
        return self._control(stamp, bends, w, self.t_c0 if t_c is None else t_c,
                             bool(self.broken_before(0)), self.count)

    def _control(self, ns: int, bends, w: float, t_c: float, broken: bool,
                 n: int) -> list:
        """One control step; n counts control ticks (for the periodic outputs)."""
        m = self.model
        bends, w = self.good_bends(bends), self.good_w(w)
        if bends is None or w is None:          # nothing plausible yet: hold
            return [(self.pub_tau, wire.torque(ns, *self.last_tau))]
        q1 = m.q0 + bends[0]
        jc = self.core.update(q1, q1 + bends[1], w, t_c, broken)
        out = []
        if finite(*jc.tau):
            self.last_tau = jc.tau
            level, text = 0, 'ok'
        else:
            level, text = 2, f'non-finite torque {jc.tau} refused; holding {self.last_tau}'
        refused = self.good_bends.refused or self.good_w.refused
        if refused is not None:
            level, text = 2, (f'implausible sensor sample {refused} ignored: the last '
                              'plausible one held')
        if jc.ik is not None and not jc.ik.reachable:
            level, text = 2, (f'target unreachable by {jc.ik.distance * 1e3:.2f} mm: '
                              'nearest reachable configuration used')
        out.append((self.pub_tau, wire.torque(ns, *self.last_tau)))
        out.append((self.pub_target, wire.point(ns, *jc.target)))
        out.append((self.pub_qstar, wire.joint_targets(ns, jc.q_star[0] - m.q0,
                                                       jc.q_star[1] - jc.q_star[0])))
        ux, uy = jc.force_direction
        out.append((self.pub_force, wire.force(ns, jc.force_estimate, ux, uy)))
        if n % self.marker_every == 0:
            sec, nsec = divmod(ns, 1_000_000_000)
            out.append((self.pub_markers, target_markers(self.backend, sec, nsec, jc.target)))
        if n % self.diag_every == 0 or level != self.last_level:
            self.last_level = level
            out.append((self.pub_diag, self.diagnostics(ns, level, text, [
                ('force_estimate_N', f'{jc.force_estimate:.6f}'),
                ('targets_frozen', 'true' if broken else 'false')])))
        return out


def main(args=None) -> int:
    return run_node('joint_controller', JointControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
