"""The orchestrator's own node: progress, outcome, break, latency; starts the plant."""

from __future__ import annotations

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from coil_deploy.ros.qos import qos, topic_qos
from coil_deploy.ros.inputs import stamp_ns
from coil_deploy.contract.topics import BY_NAME


class Monitor(Node):
    def __init__(self, context, use_sim_time: bool) -> None:
        super().__init__('bringup_monitor', context=context, parameter_overrides=[
            Parameter('use_sim_time', value=False)])
        self.finished = threading.Event()
        self.outcome: str | None = None
        self.sim_time = 0.0
        self.t0_ns: int | None = None
        self.break_record: dict | None = None
        self.latencies: list[float] = []
        self.intruders: dict[str, set] = {}     # topic -> descriptions (writer findings)
        self.realtime = not use_sim_time
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                 topic_qos('/diagnostics'))
        if self.realtime:           # latency of every command: its stamp vs its arrival
            self.create_subscription(JointState, '/catheter/tendon_torque_cmd',
                                     self._on_torque,
                                     qos(BY_NAME['/catheter/tendon_torque_cmd'].role))
        else:                       # progress only: /clock at 10 Hz would do, keep cheap
            self.create_subscription(Clock, '/clock', self._on_clock, topic_qos('/clock'))
        self.start_client = self.create_client(Trigger, '/plant/start')
        self.stop_client = self.create_client(Trigger, '/plant/stop')
        self._lifecycle_clients: dict = {}

    def _on_clock(self, msg: Clock) -> None:
        self.sim_time = msg.clock.sec + 1e-9 * msg.clock.nanosec

    def _on_torque(self, msg: JointState) -> None:
        if self.realtime:
            stamp = stamp_ns(msg)
            now = self.get_clock().now().nanoseconds
            if self.t0_ns is None:
                self.t0_ns = stamp
            self.sim_time = (stamp - self.t0_ns) * 1e-9
            self.latencies.append((now - stamp) * 1e-6)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            kv = {v.key: v.value for v in st.values}
            if st.name == 'plant_simulator' and kv.get('finished') == 'true':
                self.outcome = kv.get('outcome', 'unknown')
                self.plant_report = kv
                self.finished.set()
            if st.name.endswith('/writers') and kv.get('intruder'):
                # a node's writer-identity finding (ros/writers.py): for summary.json
                self.intruders.setdefault(kv.get('topic', '?'), set()).add(kv['intruder'])
            if st.name == 'safety_supervisor' and kv.get('amends') == 'true' \
                    and self.break_record is not None:
                self.break_record['reason'] = kv.get('reason', st.message)   # now named
            if st.name == 'safety_supervisor' and kv.get('broken') == 'true' \
                    and self.break_record is None:
                self.break_record = {'time': stamp_ns(msg) * 1e-9, 'reason': kv.get(
                    'reason', st.message)}

    def break_info(self) -> dict | None:
        return self.break_record

    def stop_plant(self, timeout: float = 5.0) -> bool:
        """Ask the plant to end the procedure now (an interrupted run): it stops injection
        and base motion and reports its final tick, so the recorder can be drained."""
        return self._call(self.stop_client, timeout)

    def start_plant(self, timeout: float = 10.0) -> str | None:
        """/plant/start, retried when unanswered (as the lifecycle calls): a second request
        that finds the plant started means the first one was taken. None once started,
        else why not: refused (its answer), or no answer at all while the run shows no
        progress (answers lost while the plant runs, as a realtime soak run saw for 10 s,
        count as started)."""
        t0 = time.monotonic()
        requests = 0
        while time.monotonic() - t0 < timeout:
            requests += 1
            answer = self._wait(self.start_client.call_async(Trigger.Request()),
                                self.ATTEMPT_S)
            if answer is not None:
                if answer.success or answer.message == 'already started':
                    return None
                return f'the plant refused to start: {answer.message}'
            if self.progressing():
                self.get_logger().warning('/plant/start: no answer, but the plant runs '
                                          '(its answer was lost)')
                return None
        plural = 's' if requests != 1 else ''
        return (f'/plant/start unanswered: {requests} request{plural} in {timeout:.0f} s, '
                'and the plant shows no progress')

    def progressing(self) -> bool:
        """The plant runs: /clock (lockstep) or its commands' stamps (realtime) have moved,
        or it has already reported its end."""
        return self.sim_time > 0.0 or self.t0_ns is not None or self.finished.is_set()

    # the state a transition leads to (lifecycle_msgs/State labels)
    _GOAL = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
             'cleanup': 'unconfigured', 'shutdown': 'finalized'}
    ATTEMPT_S = 2.0     # a request or its response can be lost while discovery settles

    def lifecycle(self, node: str, transition: str, timeout: float = 10.0) -> str | None:
        """Drive ``node`` through a lifecycle transition ('configure', 'activate', ...) with
        its standard ~/change_state service; None on success, else why not. A call not
        answered within ATTEMPT_S is retried after asking ~/get_state where the node is
        (the first request, or its response, can be lost while the graph's discovery
        settles: seen here once in eight runs with a bystander joining)."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        change = self._client(ChangeState, f'/{node}/change_state')
        get = self._client(GetState, f'/{node}/get_state')
        t0 = time.monotonic()
        while not change.service_is_ready():
            if time.monotonic() - t0 > timeout:
                return f'{node}: no /{node}/change_state service after {timeout:.0f} s'
            time.sleep(0.01)
        goal = self._GOAL[transition]
        while time.monotonic() - t0 < timeout:
            request = ChangeState.Request()
            request.transition.id = getattr(Transition, f'TRANSITION_{transition.upper()}')
            answer = self._wait(change.call_async(request), self.ATTEMPT_S)
            if answer is not None and answer.success:
                return None
            state = self._state(get)
            if state == goal:                     # made: a retry, or only the answer lost
                return None
            if answer is not None and not (state or '').endswith('ing'):
                return f'{node}: {transition} refused in state {state} (see its log)'
            time.sleep(0.05)                      # still transitioning, or not answered
        return f'{node}: {transition} did not answer within {timeout:.0f} s'

    def lifecycle_missing(self, nodes, timeout: float) -> list[str]:
        """Wait up to ``timeout`` until every node serves ~/change_state; the ones that do
        not (not started, or not yet discovered)."""
        from lifecycle_msgs.srv import ChangeState, GetState
        clients = {n: self._client(ChangeState, f'/{n}/change_state') for n in nodes}
        for n in nodes:     # made here, in one thread: lifecycle() may run in several
            self._client(GetState, f'/{n}/get_state')
        t0 = time.monotonic()
        while True:
            missing = [n for n, c in clients.items() if not c.service_is_ready()]
            if not missing or time.monotonic() - t0 > timeout:
                return missing
            time.sleep(0.02)

    def _client(self, srv_type, name: str):
        client = self._lifecycle_clients.get(name)
        if client is None:
            client = self._lifecycle_clients[name] = self.create_client(srv_type, name)
        return client

    def _state(self, get_client) -> str | None:
        from lifecycle_msgs.srv import GetState
        answer = self._wait(get_client.call_async(GetState.Request()), self.ATTEMPT_S)
        return None if answer is None else answer.current_state.label

    @staticmethod
    def _wait(future, timeout: float):
        done = threading.Event()
        future.add_done_callback(lambda f: done.set())
        return future.result() if done.wait(timeout) else None

    def _call(self, client, timeout: float) -> bool:
        future = client.call_async(Trigger.Request())
        done = threading.Event()
        future.add_done_callback(lambda f: done.set())
        if not done.wait(timeout):
            return False
        return bool(future.result() and future.result().success)

    def latency_stats(self) -> dict | None:
        """Realtime: sensor-to-command latency as the plant measured it (receive time of
        the torque command minus the FBG sample's stamp) and its late ticks; and as seen
        here (the orchestrator's process, which also records: an upper bound)."""
        kv = getattr(self, 'plant_report', {}) or {}
        at_plant = {k: float(kv[k]) for k in ('latency_p50_ms', 'latency_p99_ms',
                                              'latency_max_ms', 'commands',
                                              'late_tick_fraction', 'deadline_misses',
                                              'loop_passes', 'wakeup_lateness_p99_ms')
                    if k in kv}
        if not self.latencies:
            return at_plant or None
        import numpy as np
        a = np.asarray(self.latencies)
        return {'at_plant': at_plant,
                'at_orchestrator': {'samples': int(a.size),
                                    'p50_ms': float(np.percentile(a, 50)),
                                    'p99_ms': float(np.percentile(a, 99)),
                                    'max_ms': float(a.max())}}
