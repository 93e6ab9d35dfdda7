"""growth_estimator: coil growth t_c, m_c from the injection rate (Eqs. 2-34, 2-35, A-5).

In: the operator's injection rate, the supervisor. Out: /coil/growth (t_c, m_c; r_t, r_m).
r_t comes from the constant ratio of Table 4-1 or the Algorithm 2 profile of the
aneurysm mesh (growth.source). After a break no coil is injected.
"""

from __future__ import annotations

from sensor_msgs.msg import JointState

from coil_deploy.contract import wire
from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.growth.source import profile_for_node
from coil_deploy.ros.common import TickInputs, run_node, subscribe, topic_qos, vector_values
from coil_deploy.ros.control_node import ControlNode


class GrowthEstimatorNode(ControlNode):
    node_name = 'growth_estimator'

    def __init__(self, **node_kwargs) -> None:
        super().__init__(**node_kwargs)
        self.core = growth_from_values(self.values,
                                       profile_for_node(self.values, self.node_name))
        self.injection = TickInputs()
        subscribe(self, '/coil/injection_rate_cmd', self._on_injection)
        self.pub = self.create_publisher(JointState, '/coil/growth', topic_qos('/coil/growth'))
        self.last_ns = None

    def _on_injection(self, data: bytes) -> None:
        ns, v = vector_values(data, 6)
        self.injection.put(self.tick_ns(ns), v[0])
        self.on_input()

    def requirements(self, k: int) -> list:
        prev = self.sched.previous(k)
        return [] if prev is None else [('injection', self.injection, prev),
                                        ('status', self.status, prev)]

    def compute(self, k: int, ns: int) -> list:
        prev = self.sched.previous(k)
        if prev is not None:       # integrate the interval [k - P, k) (Eq. 2-34)
            self.core.set_rate(0.0 if self.broken_before(k) else self.injection.get(prev))
            self.core.advance(self.P * self.sched.h)
        return self._out(ns, k // self.P)

    def compute_realtime(self, ns: int) -> list:
        if self.last_ns is not None:
            tau = self.injection.latest() or 0.0
            self.core.set_rate(0.0 if self.broken_before(0) else tau)
            self.core.advance((ns - self.last_ns) * 1e-9)
        self.last_ns = ns
        self.count = getattr(self, 'count', 0) + 1
        return self._out(ns, self.count)

    def _out(self, ns: int, n: int) -> list:
        s = self.core.state
        out = [(self.pub, wire.growth(ns, s.t_c, s.m_c, s.r_t, s.r_m))]
        if n % self.diag_every == 0:
            out.append((self.pub_diag, self.diagnostics(ns, 0, 'ok', [
                ('t_c_m', f'{s.t_c:.6f}'), ('injected_m', f'{s.injected:.6f}')])))
        return out


def main(args=None) -> int:
    return run_node('growth_estimator', GrowthEstimatorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
