"""base_controller: constraint preservation (Eq. 4-22, corrected; core.base_controller).

In: fluoroscopic w, the joint controller's tip target x*, coil growth, the supervisor.
Out: base velocity wdot, C_join at the measured w, the centre-line error Delta_w.
"""

from __future__ import annotations

from geometry_msgs.msg import PolygonStamped, TwistStamped
from sensor_msgs.msg import JointState

from coil_deploy.contract import wire
from coil_deploy.core.control.base import base_controller_from_values
from coil_deploy.core.control.constraints import FeasibleRegion, beta_star
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.loop.simulation import REGION_PERIOD_S, max_growth_rate
from coil_deploy.core.growth.source import profile_for_node
from coil_deploy.ros.common import (Plausible, TickInputs, finite, joint_values,
                                      plausible_w, run_node, subscribe,
                                      topic_qos, vector_values)
from coil_deploy.contract.topics import BASE_JOINT
from coil_deploy.ros.control_node import ControlNode
from coil_deploy.bag.markers import RclpyBackend, polygon_points, polygon_stamped


class BaseControllerNode(ControlNode):
    node_name = 'base_controller'
    event_driven = True        # realtime: one command per sensor sample

    def __init__(self, **node_kwargs) -> None:
        super().__init__(**node_kwargs)
        v = self.values
        self.model = model_from_values(v)
        self.region = FeasibleRegion(self.model, v['base.centre_line_cuts'])
        max_rate = max_growth_rate(v, profile_for_node(v, self.node_name))
        self.core = base_controller_from_values(v, self.model, self.region, max_rate)
        self.get_logger().info(f'beta = {self.core.beta:.6g} m/s (beta* = '
                               f'{beta_star(self.model, max_rate):.6g} m/s, Eq. 4-34), '
                               f'eps = {self.core.epsilon:g} m, active from '
                               f'{self.core.start_time:g} s' if self.core.enabled else
                               'base fixed (base.enabled false)')
        self.fluoro, self.target, self.growth = TickInputs(), TickInputs(), TickInputs()
        q = topic_qos
        subscribe(self, '/fluoro/base_displacement', self._on_fluoro)
        subscribe(self, '/controller/tip_target', self._on_target)
        subscribe(self, '/coil/growth', self._on_growth)
        self.pub_wdot = self.create_publisher(TwistStamped, '/catheter/base_velocity_cmd',
                                              q('/catheter/base_velocity_cmd'))
        self.pub_region = self.create_publisher(PolygonStamped, '/constraints/feasible_region',
                                                q('/constraints/feasible_region'))
        self.pub_error = self.create_publisher(JointState, '/constraints/centre_line_error',
                                               q('/constraints/centre_line_error'))
        self.region_every = max(1, int(round(REGION_PERIOD_S / (self.P * self.sched.h))))
        self.backend = RclpyBackend()
        self.last_wdot = 0.0
        self.good_w = Plausible(plausible_w)
        self.count = 0

    def _on_fluoro(self, data: bytes) -> None:
        ns, (w,) = joint_values(data, (BASE_JOINT,))
        self.fluoro.put(self.tick_ns(ns), w)
        self.on_input()
        self.realtime_input()

    def _on_target(self, data: bytes) -> None:
        ns, (x, y, _z) = vector_values(data, 3)
        self.target.put(self.tick_ns(ns), (x, y))
        self.on_input()

    def _on_growth(self, data: bytes) -> None:
        ns, (r_t,) = joint_values(data, ('coil_helix_length',), field=3)
        self.growth.put(self.tick_ns(ns), r_t)

    def requirements(self, k: int) -> list:
        s, prev = self.sched, self.sched.previous(k)
        need = [('fluoro', self.fluoro, s.fluoro_tick(k))] if s.sensors_at(k) else []
        if prev is not None:
            need.append(('status', self.status, prev))
            if s.sensors_at(prev):
                need.append(('tip_target', self.target, prev))
        return need

    def compute(self, k: int, ns: int) -> list:
        if not self.sched.sensors_at(k):
            return [(self.pub_wdot, wire.base_velocity(ns, 0.0))]
        prev = self.sched.previous(k)
        target = self.target.get(prev) if prev is not None and self.sched.sensors_at(prev) \
            else None
        return self._control(ns, k * self.sched.h, self.fluoro.get(self.sched.fluoro_tick(k)),
                             target, bool(self.broken_before(k)), k // self.P)

    def compute_realtime(self, ns: int) -> list:
        w = self.fluoro.latest()
        if w is None:
            return []
        self.count += 1
        t = (ns - getattr(self, '_ns0', ns)) * 1e-9
        self._ns0 = getattr(self, '_ns0', ns)
        return self._control(self.fluoro.latest_tick * self.h_ns, t, w, self.target.latest(),
                             bool(self.broken_before(0)), self.count)

    def _control(self, ns: int, t: float, w: float, target, broken: bool, n: int) -> list:
        w = self.good_w(w)
        if target is not None and not finite(*target):
            target = None                       # a non-finite target is no target
        if w is None:                           # nothing plausible yet: stand still
            return [(self.pub_wdot, wire.base_velocity(ns, 0.0))]
        bc = self.core.update(t, w, target, broken)
        wdot = bc.wdot if finite(bc.wdot) else self.last_wdot
        if not broken and finite(bc.wdot):
            self.last_wdot = wdot
        out = [(self.pub_wdot, wire.base_velocity(ns, 0.0 if broken else wdot))]
        if finite(bc.delta_w):
            out.append((self.pub_error, wire.centre_line_error(ns, bc.delta_w)))
        if n % self.region_every == 0:
            sec, nsec = divmod(ns, 1_000_000_000)
            out.append((self.pub_region, polygon_stamped(
                self.backend, polygon_points(self.region.at(w)), sec, nsec)))
        if n % self.diag_every == 0:
            out.append((self.pub_diag, self.diagnostics(ns, 0 if finite(bc.wdot) else 2,
                                                        'ok' if finite(bc.wdot) else
                                                        'non-finite wdot refused', [
                ('delta_w_m', f'{bc.delta_w:.6g}'), ('wdot_m_s', f'{wdot:.6g}')])))
        return out


def main(args=None) -> int:
    return run_node('base_controller', BaseControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
