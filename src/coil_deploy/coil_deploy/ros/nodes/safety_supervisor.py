"""safety_supervisor: decides and issues the break (Eq. 4-24 and the rules of core.supervisor).

Every control tick it evaluates every rule on the sensors of the tick and the other
nodes' outputs of the tick before, and publishes its verdict on /safety/status (the
plant applies it at once). The break is latched on /safety/break (reliable, transient
local) with its reason on /diagnostics. /safety/reset (std_srvs/Trigger) clears it only
when no rule fails, and says which one does otherwise.
"""

from __future__ import annotations

import math
import re
import time

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from rclpy.clock import Clock as RosClock, ClockType

from coil_deploy.contract import wire
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.ros.bond import BondWatch
from coil_deploy.core.safety.liveness import LivenessPolicy, LockstepWatchdog
from coil_deploy.core.safety.lost_nodes import LostNodeJudge
from coil_deploy.core.safety.sensor_checks import WatchStall
from coil_deploy.core.safety.supervisor import supervisor_from_values
from coil_deploy.core.safety.writers import FOREIGN_PUBLISHER
from coil_deploy.core.loop.steps import (BREAK, DIAGNOSTICS, FBG, FLUORO, FORCE_ESTIMATE, GROWTH,
                                         INJECTION, STATUS, TORQUE, WDOT, SupervisorStep)
from coil_deploy.bag.encoders import encode
from coil_deploy.ros.inputs import TickInputs, joint_values, subscribe, vector_values
from coil_deploy.ros.runner import run_node
from coil_deploy.ros.qos import node_lease, node_qos
from coil_deploy.ros.control_node import ControlNode
from coil_deploy.contract.topics import ARM_TICKS, BASE_JOINT, FBG_JOINTS, LIVELINESS_GRACE_S

# The node outputs the supervisor watches (liveliness) and its names for them
# (topics.LIVELY_TOPICS: one per node; the joint controller's force estimate comes from
# the torque's process)
WATCHED = {'/coil/growth': ('growth',), '/catheter/tendon_torque_cmd': ('torque',
                                                                        'force_estimate'),
           '/catheter/base_velocity_cmd': ('wdot',), '/coil/injection_rate_cmd': ('injection',)}


# The node that publishes each watched output (its process bond is named after it)
WATCHED_NODES = {'/coil/growth': 'growth_estimator', '/catheter/tendon_torque_cmd':
                 'joint_controller', '/catheter/base_velocity_cmd': 'base_controller',
                 '/coil/injection_rate_cmd': 'operator_console'}


class SafetySupervisorNode(ControlNode):
    node_name = 'safety_supervisor'
    event_driven = True        # realtime: one command per sensor sample

    def __init__(self, **node_kwargs) -> None:
        super().__init__(**node_kwargs)
        v = self.values
        self.model = model_from_values(v)
        region = FeasibleRegion(self.model, v['base.centre_line_cuts'])
        self.core = supervisor_from_values(v, self.model, region, self.realtime)
        # the logic of the verdict (core/loop/steps.py); this node adds the watchdogs
        self.step = SupervisorStep(self.sched, self.core, v['growth.initial_helix_length'])
        self.fbg, self.fluoro, self.growth = TickInputs(), TickInputs(), TickInputs()
        self.torque, self.wdot, self.injection, self.force = (TickInputs() for _ in range(4))
        # input topic -> (name in the watchdog's messages, store)
        self.inputs = {FBG: ('fbg', self.fbg), FLUORO: ('fluoro', self.fluoro),
                       GROWTH: ('growth', self.growth), TORQUE: ('torque', self.torque),
                       WDOT: ('wdot', self.wdot), INJECTION: ('injection', self.injection),
                       FORCE_ESTIMATE: ('force_estimate', self.force)}
        self.heartbeat_timeout = v['supervisor.heartbeat_timeout']
        # the lockstep hung-node rule (core/safety/liveness.py); this node feeds it
        self.watchdog = LockstepWatchdog(self.heartbeat_timeout,
                                         v['supervisor.first_output_timeout'])
        self._verdict_wall = time.monotonic()
        # which watched node is lost: the rules (core/safety/lost_nodes.py)
        self.lost_nodes = LostNodeJudge(
            LivenessPolicy(LIVELINESS_GRACE_S, v['supervisor.node_silence']), WATCHED,
            self.heartbeat_timeout, ARM_TICKS * self.P, self.P, self.realtime)
        # the watched nodes' process bonds (ros/bond.py), by watched topic
        self.node_bonds = {topic: BondWatch(node) for topic, node in WATCHED_NODES.items()}
        self._first_stamp = None            # realtime: the first FBG stamp (plant start)
        # realtime: a staleness verdict of a watch pass that ran more than half a sensor
        # timeout late is put off once (core/safety/sensor_checks.py WatchStall)
        self.watch_stall = WatchStall(0.5 * v['supervisor.sensor_timeout'])
        self.remote_foreign: dict[str, bool] = {}   # node -> it sees a foreign writer now

    def configure_endpoints(self) -> None:
        super().configure_endpoints()
        for topic, cb in (('/fbg/joint_states', self._on_fbg),
                          ('/fluoro/base_displacement', self._on_fluoro),
                          ('/coil/growth', self._on_growth),
                          ('/catheter/tendon_torque_cmd', self._on_torque),
                          ('/catheter/base_velocity_cmd', self._on_wdot),
                          ('/coil/injection_rate_cmd', self._on_injection),
                          ('/contact/force_estimate', self._on_force)):
            subscribe(self, topic, cb, self._on_liveliness if topic in WATCHED else None)
        # the other nodes' writer findings: a node whose participant discovered an
        # intruder first (measured: the supervisor's saw it > 1 s later, or never, while
        # the joint controller's dropped its samples and starved the lockstep)
        subscribe(self, '/diagnostics', self._on_diagnostics)
        self.pub_status = self.create_publisher(DiagnosticArray, '/safety/status',
                                                node_qos(self, '/safety/status'))
        self.pub_break = self.create_publisher(Bool, '/safety/break',
                                               node_qos(self, '/safety/break'))
        self.create_service(Trigger, '/safety/reset', self._on_reset)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.005, self._realtime_watch if self.realtime else self._watchdog,
                          clock=steady)

    def activated(self) -> None:
        self.pub_break.publish(wire.safety_break(False))     # latched: no break at start
        super().activated()

    def _put(self, store: TickInputs, ns: int, value) -> None:
        store.put(self.tick_ns(ns), value)
        self.on_input()

    def _now_t(self) -> float:
        """The time a break decided now is stamped with: the control tick whose verdict
        comes next (lockstep), the ROS time (realtime)."""
        if self.realtime:
            return self.get_clock().now().nanoseconds * 1e-9
        return self.next_tick * self.sched.h

    def _check_sample(self, topic: str, ns: int, values) -> None:
        """Every sample, whoever sent it, is checked on arrival (core.sensor_checks)."""
        broke = self.step.sample(topic, ns * 1e-9, values, self._now_t(),
                                 time.monotonic() if self.realtime else None)
        if self.realtime and broke:
            self._publish_now()

    def _on_fbg(self, data: bytes) -> None:
        ns, bends = joint_values(data, FBG_JOINTS)               # malformed: NaN, breaks
        self._check_sample('/fbg/joint_states', ns, bends)
        self._put(self.fbg, ns, bends)
        self.realtime_input()

    def _on_fluoro(self, data: bytes) -> None:
        ns, (w,) = joint_values(data, (BASE_JOINT,))
        self._check_sample('/fluoro/base_displacement', ns, (w,))
        self._put(self.fluoro, ns, w)

    def _publish_now(self) -> None:
        """Realtime: a break decided outside a sensor callback goes out at once."""
        self.count = getattr(self, 'count', 0) + 1
        self._publish(self._verdict(self.get_clock().now().nanoseconds, self.core.state,
                                    self.count * self.P))

    def _realtime_watch(self) -> None:
        """Realtime: a sensor stream silent for longer than supervisor.sensor_timeout
        (wall time since its last sample arrived) breaks; so does a lost node."""
        may_judge = self.watch_stall.may_judge(time.monotonic())
        fbg = self.core.streams.get('/fbg/joint_states')
        if fbg is None or fbg.stamp is None:
            return                          # not started
        if self._first_stamp is None:
            self._first_stamp = fbg.stamp
        if (fbg.stamp - self._first_stamp) / self.sched.h >= self.end_tick - self.P:
            return                          # the procedure is over: the plant has stopped
        self._check_lost()
        if time.monotonic() - self._verdict_wall > 0.02:
            self._publish_now()             # no sample to answer: the verdict still goes out
        if not may_judge:
            # this 5 ms watch ran late: the supervisor's own process had not run, and the
            # silence it would measure is its own (the samples are still queued here);
            # the next pass judges
            if self.watch_stall.deferred == 1:
                self.get_logger().warning(
                    'staleness verdict put off one pass: this process had not run for '
                    f'{1e3 * self.watch_stall.late_by:.0f} ms (counted, not logged again)')
            return
        was = self.core.state.broken
        self.core.stale(time.monotonic(), self._now_t(), 'wall time')
        if self.core.state.broken and not was:
            self._publish_now()

    def _on_liveliness(self, topic: str, event) -> None:
        """A watched writer's liveliness changed. No writer alive means its process is
        gone (kill -9, a crash) - or, on an overloaded machine, that DDS missed the lease
        (measured here: at start-up, and rarely mid-run). So a loss breaks only when that
        output is also due and missing (``_check_lost``); a writer alive again is cleared."""
        now = time.monotonic()
        if event.alive_count > 0:
            if self.lost_nodes.liveliness(topic, True, now):
                self.get_logger().warning(
                    f'{topic}: writer alive again after a liveliness loss (a lease '
                    'missed under load, not the node; counted, not logged again)')
        elif event.not_alive_count_change > 0:
            self.lost_nodes.liveliness(topic, False, now)

    def _check_lost(self) -> None:
        """Is a watched node lost (core/safety/lost_nodes.py)? Then break naming it."""
        if self.step.last_inputs is None:
            return          # (before the start, start-up load can starve DDS of a lease)
        for bond in self.node_bonds.values():
            bond.poll()
        k = self.next_tick
        loss = self.lost_nodes.judge(
            time.monotonic(), k, self.end_tick,
            bonds_lost={t for t, b in self.node_bonds.items() if b.lost},
            bonds_connected={t for t, b in self.node_bonds.items() if b.connected},
            silent=set(self.step.silent), last_arrival=self.last_arrival,
            due=lambda: self._lost_candidates(k))
        if loss is None:
            return
        if not self.realtime:
            self._lost(k, list(loss.outputs), None, loss.since, loss.how)
        elif not self.core.state.broken:
            text = (self._lost_text(list(loss.outputs), waited=loss.since) if loss.silence
                    else self._lost_text(list(loss.outputs), since=loss.since, how=loss.how))
            self.core.force_break(self._now_t(), text)
            self._publish_now()

    def _on_growth(self, data: bytes) -> None:
        ns, (t_c,) = joint_values(data, ('coil_helix_length',))
        self._put(self.growth, ns, t_c)

    def _on_torque(self, data: bytes) -> None:
        self._put(self.torque, *joint_values(data, FBG_JOINTS, field=4))

    def _on_wdot(self, data: bytes) -> None:
        ns, v = vector_values(data, 6)
        self._put(self.wdot, ns, v[0])

    def _on_injection(self, data: bytes) -> None:
        ns, v = vector_values(data, 6)
        self._put(self.injection, ns, v[0])

    def _on_force(self, data: bytes) -> None:
        ns, f = vector_values(data, 6)
        self._put(self.force, ns, -math.hypot(f[0], f[1]))

    def requirements(self, k: int) -> list:
        return [(self.inputs[topic][0], self.inputs[topic][1], tick)
                for topic, tick in self.step.requirements(k)]

    def _watchdog(self) -> None:
        """Lockstep heartbeat check (steady clock): the plant's sensors of the tick have
        arrived but a node's output of the tick before has not, for longer than the
        timeout: that node is lost. Break, naming it; then work from the sensors alone."""
        self._check_lost()
        k = self.next_tick
        if self.realtime or self.step.silent or k > self.end_tick or k == 0:
            return
        found = self.watchdog.check(k, self._sensors_in(k), self._missing(k),
                                    time.monotonic(), self._verdict_wall)
        if found:
            self._lost(k, *found)

    def _lost(self, k: int, missing: list[str], waited: float | None,
              since: float | None = None, how: str | None = None) -> None:
        """Break for a lost node (watchdog: ``waited`` s without its output; bond or
        liveliness: None) and go on from the sensors alone."""
        s = self.sched
        names = sorted(set(self.step.silent) | {m.split('@')[0] for m in missing})
        self.step.lost(names, self._lost_text(names, k - self.P, waited, since, how))
        if self._sensors_in(k):
            self.on_input()             # tick k computes without the lost outputs
            return
        # The plant is stuck on the tick before: the verdict already given for that tick
        # is re-issued as a break, so the plant can hold the lost command and stop
        # injection and base motion.
        prev = k - self.P
        state = self.core.force_break(prev * s.h, self.step.lost_reason)
        outputs = self._verdict(prev * s.h_ns, state, prev)
        given = [d for p, d in self.done.get(prev, []) if p is self.pub_status]
        if given != [d for p, d in outputs if p is self.pub_status]:
            self._publish(outputs)          # (not when that verdict was a break already)
            self.done[prev] = outputs

    def _lost_text(self, names: list[str], tick: int | None = None,
                   waited: float | None = None, since: float | None = None,
                   how: str | None = None) -> str:
        when = '' if tick is None else f' for t = {tick * self.sched.h:.3f} s'
        how = how or (f'its writer lost liveliness (lease {node_lease(self) * 1e3:.0f} ms)'
                      if waited is None else f'within {waited * 1e3:.0f} ms')
        if since is not None:
            how += f', {since * 1e3:.0f} ms after its last message'
        return f'heartbeat_lost: no {", ".join(names)}{when}: {how} (a node stopped publishing)'

    def _sensors_in(self, k: int) -> bool:
        """Whether the plant's sensor samples of tick k (if it has any) have arrived."""
        s = self.sched
        return not s.sensors_at(k) or (self.fbg.get(s.fbg_tick(k)) is not None and
                                       self.fluoro.get(s.fluoro_tick(k)) is not None)

    def _missing(self, k: int) -> list[tuple[str, bool]]:
        """The inputs tick k lacks: ('name@tick', whether that stream has delivered)."""
        return [(f'{name}@{tick}', store.latest_tick is not None)
                for name, store, tick in self.requirements(k)
                if tick is not None and store.get(tick) is None]

    def _lost_candidates(self, k: int) -> list[str]:
        """Missing inputs of tick k from streams that have delivered before: a node that
        has not yet spoken is not 'lost' by its lease (the watchdog's first-output rule
        covers it)."""
        return [m for m, delivered in self._missing(k) if delivered]

    def compute(self, k: int, ns: int) -> list:
        s, prev = self.sched, self.sched.previous(k)
        inputs = {}
        if s.sensors_at(k):
            inputs = {FBG: self.fbg.get(s.fbg_tick(k)), FLUORO: self.fluoro.get(s.fluoro_tick(k))}
        if prev is not None:
            # the outputs of tick k - P, or a lost node's newest ones
            for topic in (GROWTH, TORQUE, WDOT, INJECTION, FORCE_ESTIMATE):
                store = self.inputs[topic][1]
                value = store.get(prev)
                inputs[topic] = value if value is not None else store.latest()
        return self._encoded(ns, self.step.step(k, inputs))

    def compute_realtime(self, ns: int) -> list:
        bends, w = self.fbg.latest(), self.fluoro.latest()
        if bends is None or w is None:
            return []
        # t: when the bends were measured (the sample's stamp), not when this runs: the
        # storage watch differentiates the bends over it, and arrivals are irregular
        inp = self.step.inputs_at(self.fbg.latest_tick * self.sched.h, {
            topic: store.latest() for topic, (_, store) in self.inputs.items()})
        self.step.last_inputs = inp
        self.count = getattr(self, 'count', 0) + 1
        return self._verdict(ns, self.core.update(inp), self.count * self.P)

    def _verdict(self, ns: int, state, k: int) -> list:
        return self._encoded(ns, self.step.verdict(k, state))

    def _encoded(self, ns: int, outputs: dict) -> list:
        self._verdict_wall = time.monotonic()
        if BREAK in outputs:
            state = self.core.state
            self.get_logger().error(f'BREAK at t = {state.time:.3f} s: {state.reason}')
        pubs = {STATUS: self.pub_status, BREAK: self.pub_break, DIAGNOSTICS: self.pub_diag}
        return [(pubs[topic], encode(topic, ns, payload)) for topic, payload in outputs.items()]

    # -- writer identity and the plant's loss -------------------------------------------
    def on_foreign_writer(self, finding) -> None:
        """A foreign writer on a safety-relevant input (ros/writers.py): break now, naming
        the topic and the intruder."""
        if finding.code != FOREIGN_PUBLISHER:
            return                          # elsewhere: dropped and reported only
        self._break_now(finding.text)

    def _on_diagnostics(self, data: bytes) -> None:
        """A '<node>/writers' status with code foreign_publisher (ros/writers.py report)
        from another node: break now with its text, saying who saw it."""
        if b'/writers' not in data:
            return                          # (cheap: most diagnostics are not findings)
        from coil_deploy.contract import cdr
        try:
            _, statuses = cdr.read_diagnostic_array(data)
        except (ValueError, IndexError, UnicodeDecodeError, __import__('struct').error):
            return
        for _, name, message, _, kv in statuses:
            node = name[:-len('/writers')]
            if not name.endswith('/writers') or node == self.node_name:
                continue
            # what that node sees now (for /safety/reset: refused while any node sees one)
            self.remote_foreign[node] = kv.get('writers_foreign_present', '0') != '0' \
                or kv.get('code') == FOREIGN_PUBLISHER
            if kv.get('code') != FOREIGN_PUBLISHER:
                continue
            state = self.core.state
            if state.broken:
                # the same intruder named later (its GID in the reason): name it here too
                m = re.search(r'an unknown writer \(GID ([0-9a-f]+)\)', state.reason)
                intruder = kv.get('intruder', '')
                if m and m.group(1) in intruder and not intruder.startswith('an unknown'):
                    state.reason = state.reason.replace(
                        m.group(0), f'{intruder} (named by {node})', 1)
                    self._announce_amended()
                continue
            self._break_now(f"{message.split(': it is ')[0]} (seen by {node})")

    def _announce_amended(self) -> None:
        reason = self.core.state.reason
        self.get_logger().error(f'break reason amended: {reason}')
        ns = self.get_clock().now().nanoseconds
        self.pub_diag.publish(wire.diagnostics(ns, [wire.status_entry(
            'safety_supervisor', 2, reason,
            [('broken', 'true'), ('reason', reason), ('amends', 'true')])]))

    def on_foreign_writer_named(self, finding, named, late_ms: float) -> None:
        """The intruder of a break reported by GID (its node name came later, under load
        up to ~100 ms measured here): the reason names its node from now on, and the
        amended reason goes out on /diagnostics at once ('amends': summary.json takes it)."""
        state, old = self.core.state, finding.writer.describe()
        if not state.broken or old not in state.reason:
            return
        state.reason = state.reason.replace(
            old, f'{named.describe()} (named {late_ms:.0f} ms after the break)', 1)
        self._announce_amended()

    def accept_foreign_samples(self, topic: str) -> bool:
        """Once broken, the verdict is a break whatever is computed: the samples of a topic
        with a foreign writer keep the lockstep schedule going (never /safety/*: they set
        when the run ends)."""
        return self.core.state.broken and not topic.startswith('/safety/')

    def on_plant_lost(self, ago: float) -> None:
        """The plant's process is gone (its bond socket closed, ros/bond.py): a death, not
        a stall (a live plant that does not advance keeps its bond)."""
        super().on_plant_lost(ago)
        if self.next_tick > self.end_tick:
            return                          # the run was over
        self._break_now(f'plant_lost: the plant_simulator process is gone after t = '
                        f'{max(0, self.next_tick - self.P) * self.sched.h:.3f} s (its bond '
                        f'socket closed; seen {ago * 1e3:.0f} ms later): commands stopped')

    def _break_now(self, reason: str) -> None:
        """Break outside the tick schedule and say so at once (lockstep: the verdict of
        the last computed tick is re-issued as a break, as for a lost node)."""
        if self.core.state.broken:
            return
        if self.realtime:
            self.core.force_break(self._now_t(), reason)
            self._publish_now()
            return
        prev = self.next_tick - self.P
        state = self.core.force_break(max(prev, 0) * self.sched.h, reason)
        if prev >= 0:
            outputs = self._verdict(prev * self.sched.h_ns, state, prev)
            self._publish(outputs)
            self.done[prev] = outputs

    def _on_reset(self, request, response):
        foreign = self.writer_guard.foreign_present(safety_only=False)
        seen_by = sorted(n for n, present in self.remote_foreign.items() if present)
        if seen_by and not foreign:
            response.success = False
            response.message = ('break kept: foreign_publisher: a writer the wiring does not '
                                f'allow is still present (seen by {", ".join(seen_by)}): '
                                f'{self.core.state.reason}')
            return response
        if foreign:
            response.success = False
            response.message = ('break kept: foreign_publisher: a writer the wiring does not '
                                'allow is present: ' + '; '.join(
                                    f'{w.topic}: {w.describe()}' for w in foreign))
            return response
        was = self.core.state.broken
        ok, text = self.step.reset(time.monotonic() if self.realtime
                                   else getattr(self.step.last_inputs, 't', 0.0))
        response.success, response.message = ok, text
        if ok and was:
            self.pub_break.publish(wire.safety_break(False))
        return response


def main(args=None) -> int:
    return run_node('safety_supervisor', SafetySupervisorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
