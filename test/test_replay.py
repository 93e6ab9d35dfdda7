"""Recorded runs as regression memory: the golden bags of test/data/golden.

Offline: the core functions fed from a golden bag reproduce its recorded commands (no
ROS process). Online: each node runs alone as its own process, on sim time, driven by
launch_scripts/replay.py playing the golden bag's inputs; its outputs must equal the
recorded ones (wire bytes; the break at the same tick with the same reason).
`make golden` records the bags anew and prints what changed.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from coil_deploy.contract import cdr
from coil_deploy.contract import wire
from coil_deploy.bag.compare import _padded, read_messages
from coil_deploy.core.control.base import base_controller_from_values
from coil_deploy.core.control.constraints import FeasibleRegion
from coil_deploy.core.growth.rate import growth_from_values
from coil_deploy.core.control.joint import JointController
from coil_deploy.core.model.catheter import model_from_values
from coil_deploy.core.params.table import load_scenario, scenario_for_node
from coil_deploy.core.growth.source import max_growth_rate
from coil_deploy.core.safety.supervisor import SupervisorInputs, supervisor_from_values
from coil_deploy.contract.graph import WIRING, ros_arguments
from coil_deploy.core.loop.schedule import Schedule
from golden import GOLDENS, ROOT, bag_of

pytestmark = [pytest.mark.graph, pytest.mark.timeout(300)]


class Recording:
    """A golden bag decoded by tick: {topic: {tick: raw bytes}}."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.scenario = load_scenario(GOLDENS[name])
        self.values = self.scenario.values
        self.sched = Schedule.from_values(self.values)
        self.msgs = read_messages(bag_of(name))
        h = self.sched.h_ns
        self.by_tick = {t: {(s + h // 2) // h: raw for s, raw, _ in items}
                        for t, items in self.msgs.items()}

    def ticks(self, topic: str) -> list[int]:
        return sorted(self.by_tick[topic])

    def joint(self, topic: str, k: int, names, field: int = 2):
        _, got, *fields = cdr.read_joint_state(self.by_tick[topic][k])
        vals = fields[field - 2]
        return tuple(vals[got.index(n)] for n in names) if got else vals

    def vector(self, topic: str, k: int, n: int):
        return cdr.read_stamped_vector(self.by_tick[topic][k], n)[1]

    def broken(self, k: int) -> bool:
        _, statuses = cdr.read_diagnostic_array(self.by_tick['/safety/status'][k])
        return any(v.get('broken') == 'true' for *_, v in statuses)


@pytest.fixture(scope='module', params=list(GOLDENS))
def recording(request):
    return Recording(request.param)


def mismatches(rec: Recording, topic: str, produced: dict[int, bytes]) -> list[str]:
    """Per-tick differences between produced and recorded messages, readable."""
    out = []
    recorded = rec.by_tick[topic]
    for k in sorted(set(recorded) | set(produced)):
        a, b = recorded.get(k), produced.get(k)
        if a is None or b is None:
            out.append(f'{topic} tick {k}: {"missing" if b is None else "extra"}')
        elif _padded(a) != _padded(b):
            out.append(f'{topic} tick {k} (t = {k * rec.sched.h:.3f} s): recorded '
                       f'{a.hex()[24:90]}... produced {b.hex()[24:90]}...')
    return out


def replay_joint_controller(rec: Recording, model=None) -> dict[int, bytes]:
    """The torques the core joint controller gives for the recorded inputs."""
    v = scenario_for_node(rec.scenario, 'joint_controller')
    model = model or model_from_values(v)
    ctrl = JointController(model, v['force.target'])
    s, out = rec.sched, {}
    for k in rec.ticks('/catheter/tendon_torque_cmd'):
        prev = s.previous(k)
        t_c = v['growth.initial_helix_length'] if prev is None else \
            rec.joint('/coil/growth', prev, ('coil_helix_length',))[0]
        broken = False if prev is None else rec.broken(prev)
        bends = rec.joint('/fbg/joint_states', s.fbg_tick(k), ('tip_joint_1', 'tip_joint_2'))
        (w,) = rec.joint('/fluoro/base_displacement', s.fluoro_tick(k), ('base_insertion',))
        q1 = model.q0 + bends[0]
        jc = ctrl.update(q1, q1 + bends[1], w, t_c, broken)
        out[k] = wire.torque(k * s.h_ns, *jc.tau)
    return out


def test_offline_joint_controller_reproduces_torques(recording):
    bad = mismatches(recording, '/catheter/tendon_torque_cmd',
                     replay_joint_controller(recording))
    assert not bad, '\n'.join(bad[:5])


def test_offline_replay_detects_a_changed_gain():
    """A 1 % stiffer joint model in the controller is caught, topic and tick named."""
    rec = Recording('r3a_1s')
    v = scenario_for_node(rec.scenario, 'joint_controller')
    model = dataclasses.replace(model_from_values(v), k=model_from_values(v).k * 1.01)
    bad = mismatches(rec, '/catheter/tendon_torque_cmd', replay_joint_controller(rec, model))
    assert len(bad) > 100
    assert bad[0].startswith('/catheter/tendon_torque_cmd tick 0 (t = 0.000 s): recorded')


def test_offline_base_controller_and_growth_reproduce(recording):
    rec, s = recording, recording.sched
    v = scenario_for_node(rec.scenario, 'base_controller')
    model = model_from_values(v)
    region = FeasibleRegion(model, v['base.centre_line_cuts'])
    base = base_controller_from_values(v, model, region, max_growth_rate(v, None))
    wdot, growth = {}, {}
    gv = scenario_for_node(rec.scenario, 'growth_estimator')
    est = growth_from_values(gv)
    for k in rec.ticks('/catheter/base_velocity_cmd'):
        prev = s.previous(k)
        target = None if prev is None else rec.vector('/controller/tip_target', prev, 3)[:2]
        (w,) = rec.joint('/fluoro/base_displacement', s.fluoro_tick(k), ('base_insertion',))
        bc = base.update(k * s.h, w, target, False if prev is None else rec.broken(prev))
        wdot[k] = wire.base_velocity(k * s.h_ns, bc.wdot)
        if prev is not None:
            inj = rec.vector('/coil/injection_rate_cmd', prev, 6)[0]
            est.set_rate(0.0 if rec.broken(prev) else inj)
            est.advance(s.period * s.h)
        g = est.state
        growth[k] = wire.growth(k * s.h_ns, g.t_c, g.m_c, g.r_t, g.r_m)
    bad = mismatches(rec, '/catheter/base_velocity_cmd', wdot) + \
        mismatches(rec, '/coil/growth', growth)
    assert not bad, '\n'.join(bad[:5])


def test_offline_supervisor_reproduces_verdicts(recording):
    rec, s = recording, recording.sched
    v = scenario_for_node(rec.scenario, 'safety_supervisor')
    model = model_from_values(v)
    sup = supervisor_from_values(v, model, FeasibleRegion(model, v['base.centre_line_cuts']))
    out = {}
    for k in rec.ticks('/safety/status'):
        prev = s.previous(k)
        if prev is None:
            t_c, force, commands = v['growth.initial_helix_length'], 0.0, ()
        else:
            t_c = rec.joint('/coil/growth', prev, ('coil_helix_length',))[0]
            f = rec.vector('/contact/force_estimate', prev, 6)
            force = -(f[0] ** 2 + f[1] ** 2) ** 0.5
            commands = rec.joint('/catheter/tendon_torque_cmd', prev,
                                 ('tip_joint_1', 'tip_joint_2'), field=4) + (
                rec.vector('/catheter/base_velocity_cmd', prev, 6)[0],
                rec.vector('/coil/injection_rate_cmd', prev, 6)[0])
        bends = rec.joint('/fbg/joint_states', s.fbg_tick(k), ('tip_joint_1', 'tip_joint_2'))
        (w,) = rec.joint('/fluoro/base_displacement', s.fluoro_tick(k), ('base_insertion',))
        st = sup.update(SupervisorInputs(k * s.h, bends, w, t_c, force, commands))
        out[k] = wire.diagnostics(k * s.h_ns, [wire.supervisor_status(st.broken, st.reason)])
    bad = mismatches(rec, '/safety/status', out)
    assert not bad, '\n'.join(bad[:5])
    if rec.name == 'r3b_break':
        assert sup.state.time == 0.0 and sup.state.reason.startswith('target_unreachable')


# -- online: one node process against replay.py ----------------------------------------
OUTPUTS = {
    'joint_controller': ['/catheter/tendon_torque_cmd', '/controller/tip_target',
                         '/controller/joint_targets', '/contact/force_estimate'],
    'base_controller': ['/catheter/base_velocity_cmd', '/constraints/centre_line_error',
                        '/constraints/feasible_region'],
    'growth_estimator': ['/coil/growth'],
    'safety_supervisor': ['/safety/status'],
}


def inputs_of(node: str) -> list[str]:
    return sorted(t for t, (_, subs) in WIRING.items() if node in subs and t != '/clock')


class Collector:
    """Subscribes to a node's outputs (raw) in this process."""

    def __init__(self, topics: list[str], domain: int) -> None:
        import rclpy
        from coil_deploy.ros.qos import qos
        from coil_deploy.ros.nodes.recorder import message_class
        from coil_deploy.contract.topics import BY_NAME
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import HistoryPolicy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('replay_collector', context=self.context)
        self.got: dict[str, list[bytes]] = {t: [] for t in topics}
        for t in topics:
            profile = qos(BY_NAME[t].role)
            profile.history = HistoryPolicy.KEEP_ALL
            self.node.create_subscription(message_class(BY_NAME[t].type), t,
                                          lambda data, t=t: self.got[t].append(data),
                                          profile, raw=True)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.stop:
            self.executor.spin_once(timeout_sec=0.05)

    def lifecycle(self, node: str, what: str, timeout: float = 60.0, attempt_s: float = 5.0):
        """Call /node/get_state ('get') or /node/change_state (a transition label) through
        the standard lifecycle services, as `ros2 lifecycle` does; returns the state label
        (get) or whether the transition succeeded.

        A response can be lost when the call goes out before the server's response writer
        has matched this client's reader (wait_for_service sees only the request side; a CI
        run here waited 60 s for one): an unanswered call is asked again after attempt_s,
        a transition by asking the state it leads to (it may have been made)."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        goal = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
                'cleanup': 'unconfigured', 'shutdown': 'finalized'}
        if what == 'get':
            client = self.node.create_client(GetState, f'/{node}/get_state')
            request = GetState.Request()
        else:
            client = self.node.create_client(ChangeState, f'/{node}/change_state')
            request = ChangeState.Request()
            request.transition.id = getattr(Transition, f'TRANSITION_{what.upper()}')
        assert client.wait_for_service(timeout_sec=timeout), f'/{node}: no lifecycle service'
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            future = client.call_async(request)
            answered = time.monotonic() + attempt_s
            while not future.done() and time.monotonic() < min(answered, deadline):
                time.sleep(0.01)
            if future.done() and future.result() is not None:
                result = future.result()
                return result.current_state.label if what == 'get' else result.success
            client.remove_pending_request(future)
            if what != 'get' and self.lifecycle(node, 'get', deadline - time.monotonic(),
                                                attempt_s) == goal[what]:
                return True             # made; only its answer was lost
        raise AssertionError(f'/{node}: no answer to {what!r} within {timeout:g} s')

    def close(self):
        self.stop = True
        self.thread.join(2)
        self.executor.shutdown()
        self.node.destroy_node()
        import rclpy
        rclpy.try_shutdown(context=self.context)


@pytest.mark.parametrize('node', list(OUTPUTS))
def test_node_alone_against_replayed_bag(node, tmp_path):
    from coil_deploy.contract.graph import executable_command
    from coil_deploy.app.orchestration import claim_domain_id
    rec = Recording('r4a_base_motion' if node != 'safety_supervisor' else 'r3b_break')
    domain = claim_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    collector = Collector(OUTPUTS[node], domain)
    log = open(tmp_path / f'{node}.log', 'w')
    # the replayer publishes the node's inputs: trusted as their writer (writers.also_trust);
    # activation waits only for writers on the domain (no plant: lifecycle.await_writers)
    proc = subprocess.Popen(executable_command(node) + ros_arguments(GOLDENS[rec.name], False,
                                                                     node)
                            + ['-p', 'writers.also_trust:=bag_replay',
                               '-p', 'lifecycle.await_writers:=present'],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        # A managed node started alone waits unconfigured, with no endpoints; driven
        # through its standard lifecycle services it configures, then activates
        assert collector.lifecycle(node, 'get') == 'unconfigured'
        assert all(collector.node.count_publishers(t) == 0 for t in OUTPUTS[node])
        assert collector.lifecycle(node, 'configure') is True
        assert collector.lifecycle(node, 'get') == 'inactive'
        assert collector.lifecycle(node, 'activate') is True
        assert collector.lifecycle(node, 'get') == 'active'
        # volatile outputs reach only matched readers: wait for the node's publishers
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not all(
                collector.node.count_publishers(t) > 0 for t in OUTPUTS[node]):
            time.sleep(0.1)
        time.sleep(1.0)
        play = subprocess.run(
            [sys.executable, str(ROOT / 'launch_scripts' / 'replay.py'), str(bag_of(rec.name)),
             '--rate', '2', '--topics', *inputs_of(node), '/clock', '/safety/status'
             if node != 'safety_supervisor' else '/clock'],
            env=env, capture_output=True, text=True, timeout=120)
        assert play.returncode == 0, play.stderr
        expected = {t: len(rec.by_tick[t]) for t in OUTPUTS[node]}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(
                len({d[4:12] for d in collector.got[t]}) < n for t, n in expected.items()):
            time.sleep(0.1)                # distinct stamps: every tick has arrived
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        collector.close()
        log.close()
    assert proc.returncode == 0, (tmp_path / f'{node}.log').read_text()[-2000:]
    h = rec.sched.h_ns
    bad = []
    for t in OUTPUTS[node]:
        produced = {}
        for data in collector.got[t]:
            ns = int.from_bytes(data[4:8], 'little') * 1_000_000_000 + \
                int.from_bytes(data[8:12], 'little')
            produced[(ns + h // 2) // h] = data
        bad += mismatches(rec, t, produced)
    assert not bad, f'{node}: ' + '\n'.join(bad[:6])


@pytest.mark.parametrize('name', list(GOLDENS))
def test_golden_bags_are_small_and_complete(name):
    size = sum(p.stat().st_size for p in bag_of(name).rglob('*') if p.is_file())
    assert size < 1_000_000, f'{name}: {size} bytes'
    rec = Recording(name)
    from coil_deploy.contract.topics import TOPICS
    assert {t.name for t in TOPICS} <= set(rec.msgs), set(t.name for t in TOPICS) - set(rec.msgs)


def test_replay_refuses_a_truncated_bag(tmp_path):
    import shutil
    bag = tmp_path / 'bag'
    shutil.copytree(bag_of('r3a_1s'), bag)
    mcap = next(bag.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    proc = subprocess.run([sys.executable, str(ROOT / 'launch_scripts' / 'replay.py'), str(bag)],
                          capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert str(mcap.name) in lines[0] or str(bag) in lines[0]


def test_golden_bags_decode_with_the_mcap_reader():
    """A second, independent reader (mcap + mcap-ros2-support) decodes every message."""
    import warnings
    import yaml
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages
    for name in GOLDENS:
        bag = bag_of(name)
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
        n = sum(1 for _ in read_ros2_messages(str(next(bag.glob('*.mcap')))))
        assert n == meta['message_count'], name


def test_markers_show_wall_join_catheter_coil_target():
    rec = Recording('r4a_base_motion')
    namespaces = {}
    for _, raw, msg in rec.msgs['/visualization/markers']:
        for m in msg.markers:
            namespaces.setdefault(m.ns, m)
    assert set(namespaces) == {'wall', 'c_join', 'catheter', 'coil', 'target'}
    assert namespaces['wall'].type == 4 and len(namespaces['wall'].points) == 5   # closed ring
    assert namespaces['catheter'].type == 4 and len(namespaces['catheter'].points) == 4
    assert len(namespaces['c_join'].points) > 10
    assert namespaces['coil'].type == 2 and namespaces['coil'].scale.x > 0.04      # ~ t_c
    assert namespaces['target'].type == 2
    assert all(m.header.frame_id == 'world' for m in namespaces.values())
