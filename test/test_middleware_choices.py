"""What the graph's processes choose of the middleware so that a realtime run is not held
back by it (issue 13; measured causes in each module's docstring):

* ros/nodes/recorder.py: realtime readers are best effort (a lagging recorder never
  blocks a writer), the latched safety state reliable; lockstep readers reliable;
* ros/qos.py reader_qos: so are the graph nodes' own realtime readers (a lost datagram
  holds no later sample back), against the same reliable writers; topics keep 20
  samples in realtime;
* ros/log_cache.py: rclpy's caller lookup warmed, so a first log line in a callback
  does not walk every module;
* analysis/graph_summary.py: the break the orchestrator saw live stands in for one the
  realtime bag missed.
"""

from __future__ import annotations

import importlib
import inspect
import sys

import pytest
from rclpy.qos import ReliabilityPolicy

from coil_deploy.contract.topics import LATCHED, TOPICS
from conftest_report_helpers import synthetic_signals, write_bag
from test_parameters_table import ros_context  # noqa: F401  (fixture)

pytestmark = pytest.mark.graph(alone=True)      # timing: after the other lane (test/lanes.py)


def test_realtime_topics_keep_a_short_history():
    # contract/topics.py REALTIME_DEPTH: a writer's history is what it re-sends to a late
    # transient-local reader and repairs to a lagging one, holding the mutex publish()
    # waits for; realtime keeps 20 samples, lockstep the recorder's 1000 of slack
    from types import SimpleNamespace
    from coil_deploy.contract.topics import DEPTH, REALTIME_DEPTH
    from coil_deploy.ros.qos import node_qos, topic_qos
    assert REALTIME_DEPTH == 20
    for t in TOPICS:
        lock, real = topic_qos(t.name), topic_qos(t.name, realtime=True)
        assert lock.depth == DEPTH[t.role], t.name
        assert real.depth == min(DEPTH[t.role], REALTIME_DEPTH), t.name
        # only the depth differs: reliability and durability are the role's in both modes
        assert (real.reliability, real.durability, real.history) == \
            (lock.reliability, lock.durability, lock.history), t.name
        node = SimpleNamespace(realtime=True, values={})       # what a node passes
        assert node_qos(node, t.name).depth == real.depth, t.name
    assert topic_qos('/fbg/joint_states', realtime=True).depth == 20
    assert topic_qos('/safety/break', realtime=True).depth == 1


def test_realtime_readers_are_best_effort_and_match_the_writers():
    # contract/topics.py REALTIME_READERS: a reliable reader hands no sample over while an
    # earlier one is missing; in realtime the newest sample is what counts
    from types import SimpleNamespace
    from rclpy.qos import DurabilityPolicy, QoSCompatibility, qos_check_compatible
    from coil_deploy.ros.qos import node_qos, reader_qos
    for realtime in (False, True):
        node = SimpleNamespace(realtime=realtime, values={})
        for t in TOPICS:
            reader, writer = reader_qos(node, t.name), node_qos(node, t.name)
            if realtime and t.role != LATCHED:
                assert reader.reliability == ReliabilityPolicy.BEST_EFFORT, t.name
                assert reader.durability == DurabilityPolicy.VOLATILE, t.name
                assert writer.reliability == ReliabilityPolicy.RELIABLE, t.name
            else:                      # lockstep loses nothing; /safety/break is latched
                assert reader == writer, t.name
            assert reader.depth == writer.depth, t.name
            assert qos_check_compatible(writer, reader)[0] != QoSCompatibility.ERROR, t.name
    # the latched safety state stays what design.md says, in both modes
    brk = reader_qos(SimpleNamespace(realtime=True, values={}), '/safety/break')
    assert (brk.reliability, brk.durability, brk.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1)


def test_the_graph_subscribes_with_reader_qos(ros_context):  # noqa: F811
    # ros/inputs.py subscribe: every wired input of a node goes through reader_qos
    from rclpy.qos import DurabilityPolicy
    import rclpy
    from coil_deploy.ros.inputs import subscribe
    node = rclpy.create_node('reader_qos_probe', context=ros_context)
    try:
        node.realtime, node.values = True, {}
        subscribe(node, '/fbg/joint_states', lambda data: None)
        subscribe(node, '/safety/break', lambda data: None)
        got = {s.topic_name: s.qos_profile for s in node.subscriptions}
    finally:
        node.destroy_node()
    assert got['/fbg/joint_states'].reliability == ReliabilityPolicy.BEST_EFFORT
    assert got['/fbg/joint_states'].durability == DurabilityPolicy.VOLATILE
    assert got['/fbg/joint_states'].depth == 20
    assert got['/safety/break'].reliability == ReliabilityPolicy.RELIABLE


@pytest.mark.parametrize('realtime', [False, True])
def test_recorder_qos_by_time_mode(tmp_path, ros_context, realtime):  # noqa: F811
    from coil_deploy.ros.nodes.recorder import Recorder
    rec = Recorder(str(tmp_path / 'bag'), context=ros_context, realtime=realtime)
    try:
        got = {s.topic_name: s.qos_profile.reliability for s in rec.subscriptions}
    finally:
        rec.close()
        rec.destroy_node()
    assert set(got) == {t.name for t in TOPICS}
    for t in TOPICS:
        want = (ReliabilityPolicy.BEST_EFFORT if realtime and t.role != LATCHED
                else ReliabilityPolicy.RELIABLE)
        assert got[t.name] == want, (t.name, got[t.name])


def test_warm_caller_lookup_maps_modules_imported_since(tmp_path, monkeypatch):
    from coil_deploy.ros.log_cache import warm_caller_lookup
    (tmp_path / 'freshly_imported_for_log_cache.py').write_text('X = 1\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module('freshly_imported_for_log_cache')
    try:
        path = inspect.getabsfile(module)
        assert path not in inspect.modulesbyfile      # nothing has walked it yet
        assert warm_caller_lookup() >= 0.0
        assert inspect.modulesbyfile[path] == 'freshly_imported_for_log_cache'
    finally:
        sys.modules.pop('freshly_imported_for_log_cache', None)


def _values():
    from coil_deploy.core.params.table import load_scenario
    from graph_helpers import CONFIG
    return load_scenario([CONFIG / 'r4a_deployment.yaml']).values


def test_summary_takes_the_live_break_when_the_bag_missed_it(tmp_path):
    from coil_deploy.analysis.graph_summary import summary_from_bag
    bag = tmp_path / 'bag'
    write_bag(bag, synthetic_signals(duration=3.0))            # no break in the bag
    v = _values()
    seen = {'time': 2.5, 'reason': 'sensor_stale: no /fbg/joint_states sample for 0.1 s'}
    without = summary_from_bag(bag, v, 'lockstep', 1.0, 'break', {})
    assert without['break'] is None
    got = summary_from_bag(bag, v, 'lockstep', 1.0, 'break', {}, seen_break=seen)
    assert got['break']['reason'] == seen['reason']
    assert got['break']['time'] == pytest.approx(2.5, abs=1e-12)


def test_consecutive_domain_claims_never_reuse_the_last_id():
    """A graph after a graph in one process gets another ROS_DOMAIN_ID, so a straggler of
    the previous graph is never discovered by the next one."""
    from coil_deploy.app.orchestration import claim_domain_id, release_domain_id
    seen = []
    for _ in range(5):
        domain = claim_domain_id()
        assert 1 <= domain <= 101
        seen.append(domain)
        release_domain_id(domain)
    assert all(a != b for a, b in zip(seen, seen[1:])), seen
    mine = claim_domain_id(42)                   # a user's id is kept as given
    release_domain_id(mine)
    assert mine == 42


def test_no_id_is_claimed_twice_in_a_row_when_the_ids_after_it_are_held():
    """The fresh-clone CI of 2026-12-23 got [70, 77, 100, 100, 100]: the worker process
    held 80..99 (test_package's processes), and a fixed step from the process id landed
    in that range at each claim, so the search ran to 100 each time."""
    from coil_deploy.app.orchestration import claim_domain_id, release_domain_id
    first = claim_domain_id()
    release_domain_id(first)
    held = [(first + 6 + i) % 101 + 1 for i in range(30)]      # the 30 ids after it
    held = [claim_domain_id(d) for d in held]
    try:
        seen = [first]
        for _ in range(6):
            domain = claim_domain_id()
            assert domain not in held
            seen.append(domain)
            release_domain_id(domain)
        assert all(a != b for a, b in zip(seen, seen[1:])), seen
    finally:
        for d in held:
            release_domain_id(d)


class _SlowRecorder:
    """A recorder whose reader hands over queued samples with pauses (a loaded machine)."""

    def __init__(self, topic: str, arrivals: list[float]) -> None:
        import threading
        import time
        self.counts, self.duplicates = {topic: 0, '/clock': 0}, 0

        def feed():
            for pause in arrivals:
                time.sleep(pause)
                self.counts[topic] += 1
        self.thread = threading.Thread(target=feed, daemon=True)
        self.thread.start()


def _flush(recorder, published: dict, realtime: bool, timeout: float = 5.0) -> float:
    import time
    from types import SimpleNamespace
    from coil_deploy.app.orchestration import GraphRun
    run = SimpleNamespace(recorder=recorder, realtime=realtime,
                          published_messages=lambda: {'total': published})
    t0 = time.monotonic()
    GraphRun._flush_recorder(run, timeout=timeout)
    return time.monotonic() - t0


def test_lockstep_recorder_is_flushed_to_what_the_nodes_published():
    # 3 samples still queued, the last after a 0.6 s pause: a 0.3 s lull is not the end
    rec = _SlowRecorder('/fbg/joint_states', [0.05, 0.05, 0.6])
    waited = _flush(rec, {'/fbg/joint_states': 3, '/parameter_events': 9}, realtime=False)
    assert rec.counts['/fbg/joint_states'] == 3, (rec.counts, waited)
    assert waited < 4.0                       # done once all arrived, not at the deadline


def test_flush_gives_up_after_a_long_lull_when_samples_never_come():
    rec = _SlowRecorder('/fbg/joint_states', [0.05])
    waited = _flush(rec, {'/fbg/joint_states': 5}, realtime=False, timeout=3.0)
    assert rec.counts['/fbg/joint_states'] == 1 and 0.3 <= waited < 3.0, waited


def test_realtime_recorder_is_flushed_until_a_short_lull():
    # best-effort readers: what was published need not arrive; a 0.3 s lull ends it
    rec = _SlowRecorder('/fbg/joint_states', [0.05, 0.6])
    waited = _flush(rec, {'/fbg/joint_states': 2}, realtime=True)
    assert rec.counts['/fbg/joint_states'] == 1 and waited < 0.6, (rec.counts, waited)


# -- Fast DDS profiles (ros/fastdds_profiles.xml, ros/qos.py use_dds_profiles) --------------
_MAKE_NODE = ('import rclpy; rclpy.init(domain_id=int(__import__("sys").argv[1])); '
              'n = rclpy.create_node("probe"); n.destroy_node(); rclpy.shutdown()')


def _run_with_profiles(profiles: str, code: str):
    """``code`` in a fresh process (one participant) with Fast DDS reading ``profiles``."""
    import os
    import subprocess
    from coil_deploy.app.orchestration import claim_domain_id
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=profiles,
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, '-c', code, str(claim_domain_id())],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc


def _fast_dds_errors(profiles: str) -> str:
    proc = _run_with_profiles(profiles, _MAKE_NODE)
    # (Fast DDS logs to stdout)
    return '\n'.join(line for line in (proc.stdout + proc.stderr).splitlines()
                     if 'XMLPARSER' in line)


def test_the_packaged_profiles_set_a_50ms_reliable_heartbeat(monkeypatch):
    import xml.etree.ElementTree as ET
    from coil_deploy.ros.qos import DDS_PROFILES_ENV, dds_profiles_file, use_dds_profiles
    monkeypatch.delenv(DDS_PROFILES_ENV, raising=False)
    path = use_dds_profiles()
    import os
    assert os.environ[DDS_PROFILES_ENV] == path
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    for path in (dds_profiles_file('LOCALHOST'), dds_profiles_file('SUBNET')):
        writer = ET.parse(path).getroot().find('p:data_writer', ns)
        assert writer.get('is_default_profile') == 'true'
        period = writer.find('p:times/p:heartbeatPeriod', ns)
        assert (int(period.find('p:sec', ns).text), int(period.find('p:nanosec', ns).text)) \
            == (0, 50_000_000), path


def test_the_profiles_file_follows_the_discovery_range(monkeypatch):
    """Loopback UDP only where DDS stays on this machine: LOCALHOST (or the deprecated
    ROS_LOCALHOST_ONLY=1 with no range set); a wider range gets the file without the
    127.0.0.1 locator (containers and hosts must reach each other). Once use_dds_profiles
    has handed rmw SYSTEM_DEFAULT, COIL_DEPLOY_DISCOVERY_RANGE says what was asked for."""
    from pathlib import Path as P
    from coil_deploy.ros.qos import REQUESTED_RANGE_ENV, dds_profiles_file
    monkeypatch.delenv(REQUESTED_RANGE_ENV, raising=False)
    name = lambda r=None: P(dds_profiles_file(r)).name    # noqa: E731
    assert name('LOCALHOST') == name('localhost') == 'fastdds_profiles_localhost.xml'
    assert name('SUBNET') == name('SYSTEM_DEFAULT') == name('OFF') == 'fastdds_profiles.xml'
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_LOCALHOST_ONLY', '1')
    assert name() == 'fastdds_profiles.xml'               # the range wins, as in rcl
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE')
    assert name() == 'fastdds_profiles_localhost.xml'
    monkeypatch.delenv('ROS_LOCALHOST_ONLY')
    assert name() == 'fastdds_profiles.xml'               # rcl's default range: SUBNET
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SYSTEM_DEFAULT')
    monkeypatch.setenv(REQUESTED_RANGE_ENV, 'LOCALHOST')
    assert name() == 'fastdds_profiles_localhost.xml'     # a child of a loopback process


def test_use_dds_profiles_hands_rmw_the_loopback_profile_as_it_is(monkeypatch, tmp_path):
    """LOCALHOST + the packaged loopback file: rmw_fastrtps gets SYSTEM_DEFAULT (its
    LOCALHOST mode would add a shared-memory transport), the range asked for is kept; a
    user's own file, or a wider range, is left alone."""
    import os
    from coil_deploy.ros.qos import (DDS_PROFILES_ENV, REQUESTED_RANGE_ENV,
                                     dds_profiles_file, use_dds_profiles)
    for var in (DDS_PROFILES_ENV, REQUESTED_RANGE_ENV):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_LOCALHOST_ONLY', '1')
    assert use_dds_profiles() == dds_profiles_file('LOCALHOST')
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    assert os.environ[REQUESTED_RANGE_ENV] == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in os.environ           # rcl would force LOCALHOST
    assert use_dds_profiles() == dds_profiles_file('LOCALHOST')      # again: the same
    # a child started with LOCALHOST again (orchestration does) is switched the same way
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    use_dds_profiles()
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    for var in (DDS_PROFILES_ENV, REQUESTED_RANGE_ENV):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    assert use_dds_profiles() == dds_profiles_file('SUBNET')
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    mine = tmp_path / 'mine.xml'
    monkeypatch.setenv(DDS_PROFILES_ENV, str(mine))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    assert use_dds_profiles() == str(mine)
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_the_two_profiles_files_differ_only_in_the_loopback_transport():
    """One set of settings, written in two files: they must not drift apart. The loopback
    file adds one UDPv4 transport bound to 127.0.0.1 (no built-in transports: no shared
    memory), and 127.0.0.1 as the user data and discovery locator and initial peer."""
    import xml.etree.ElementTree as ET
    from coil_deploy.ros.qos import dds_profiles_file
    ns = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'
    q = lambda path: '/'.join(f'{{{ns}}}{p}' for p in path.split('/'))   # noqa: E731
    local = ET.parse(dds_profiles_file('LOCALHOST')).getroot()
    wide = ET.parse(dds_profiles_file('SUBNET')).getroot()
    transports = local.find(q('transport_descriptors'))
    (only,) = list(transports)
    assert only.find(q('type')).text.strip() == 'UDPv4'
    assert [a.text.strip() for a in only.find(q('interfaceWhiteList'))] == ['127.0.0.1']
    rtps = local.find(q('participant/rtps'))
    assert [t.text.strip() for t in rtps.find(q('userTransports'))] == \
        [only.find(q('transport_id')).text.strip()]
    assert rtps.find(q('useBuiltinTransports')).text.strip() == 'false'
    builtin = rtps.find(q('builtin'))
    for parent, tag in ((rtps, 'defaultUnicastLocatorList'),
                        (builtin, 'metatrafficUnicastLocatorList'),
                        (builtin, 'initialPeersList')):
        found = parent.find(q(tag))
        addresses = [a.text.strip() for a in found.iter(f'{{{ns}}}address')]
        assert addresses == ['127.0.0.1'] and len(list(found)) == 1, tag
        parent.remove(found)
    local.remove(transports)
    rtps.remove(rtps.find(q('userTransports')))
    rtps.remove(rtps.find(q('useBuiltinTransports')))
    canon = lambda e: ET.canonicalize(ET.tostring(e), strip_text=True)   # noqa: E731
    assert canon(local) == canon(wide)


_PEER_ON_DEFAULTS = '''
import sys, time, rclpy
from std_msgs.msg import Bool
rclpy.init(domain_id=int(sys.argv[1]))
n = rclpy.create_node('peer')
got = []
n.create_subscription(Bool, '/probe', got.append, 10)
t = time.time()
while time.time() - t < float(sys.argv[2]):
    rclpy.spin_once(n, timeout_sec=0.05)
print(len(got))
'''
_GRAPH_WRITER = '''
import json, os, sys, time
if sys.argv[2] == 'packaged':
    from coil_deploy.ros.qos import use_dds_profiles
    use_dds_profiles()                       # as every process of the graph does
import rclpy
from std_msgs.msg import Bool
rclpy.init(domain_id=int(sys.argv[1]))
n = rclpy.create_node('graph_writer')
pub = n.create_publisher(Bool, '/probe', 10)
t = time.time()
while pub.get_subscription_count() == 0 and time.time() - t < 20:
    rclpy.spin_once(n, timeout_sec=0.05)
for _ in range(200):
    pub.publish(Bool(data=True))
    time.sleep(0.002)
time.sleep(0.5)
mine = set()
for fd in os.listdir('/proc/self/fd'):
    try:
        mine.add(os.readlink(f'/proc/self/fd/{fd}'))
    except OSError:
        pass
udp = [line.split() for line in open('/proc/net/udp').read().splitlines()[1:]]
local = [f[1] for f in udp if f'socket:[{f[9]}]' in mine]
print(json.dumps({'range': os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE'),
                  'matched': pub.get_subscription_count(), 'sockets': local,
                  'shm': sum('/dev/shm/fastrtps' in line for line in open('/proc/self/maps'))}))
'''


def _writer_beside_a_peer_on_fast_dds_defaults(tmp_path, mode: str) -> tuple[dict, int]:
    """A writer started as the graph's processes are ('packaged': use_dds_profiles first;
    'rmw_localhost': the loopback file under rmw's LOCALHOST mode, the set-up before)
    beside a reader on Fast DDS's defaults (rqt, ros2 topic echo of a full install: it
    announces shared-memory ports): (the writer's report, samples the peer received)."""
    import json
    import os
    import subprocess
    from coil_deploy.app.orchestration import claim_domain_id, release_domain_id
    from coil_deploy.ros.qos import DDS_PROFILES_ENV, REQUESTED_RANGE_ENV, dds_profiles_file
    empty = tmp_path / 'fast_dds_defaults.xml'
    empty.write_text('<?xml version="1.0" encoding="UTF-8" ?><profiles xmlns='
                     '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"></profiles>')
    base = {k: v for k, v in os.environ.items()
            if k not in (DDS_PROFILES_ENV, REQUESTED_RANGE_ENV, 'ROS_LOCALHOST_ONLY')}
    base['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = claim_domain_id()
    try:
        peer = subprocess.Popen([sys.executable, '-c', _PEER_ON_DEFAULTS, str(domain), '12'],
                                env=dict(base, **{DDS_PROFILES_ENV: str(empty)}),
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        env = dict(base) if mode == 'packaged' else dict(
            base, **{DDS_PROFILES_ENV: dds_profiles_file('LOCALHOST')})
        proc = subprocess.run([sys.executable, '-c', _GRAPH_WRITER, str(domain), mode],
                              env=env, capture_output=True, text=True, timeout=60)
        out, _ = peer.communicate(timeout=60)
    finally:
        release_domain_id(domain)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), int(out.strip().splitlines()[-1])


def test_the_graph_never_touches_shared_memory_nor_leaves_loopback(tmp_path):
    """A graph process beside a peer that offers shared memory (Fast DDS's defaults):
    its samples reach the peer, over UDP on 127.0.0.1 only; the process maps no
    shared-memory segment, neither its own nor the peer's port (a slow peer holding its
    port's mutex stopped the plant's publish for 333 ms: fastdds_profiles_localhost.xml).
    The control: under rmw's LOCALHOST mode the same file still pushed into the peer's
    port, so the test can tell."""
    ours, received = _writer_beside_a_peer_on_fast_dds_defaults(tmp_path, 'packaged')
    assert ours['range'] == 'SYSTEM_DEFAULT' and ours['matched'] == 1, ours
    assert ours['shm'] == 0, ours
    assert ours['sockets'] and all(s.startswith('0100007F:') for s in ours['sockets']), ours
    # the samples reached the peer (not a count: a volatile sample sent before the peer's
    # reader has matched the writer is not its, and discovery is not symmetric)
    assert received > 0
    before, received = _writer_beside_a_peer_on_fast_dds_defaults(tmp_path, 'rmw_localhost')
    assert before['range'] == 'LOCALHOST' and before['shm'] > 0, before
    assert received > 0


def test_a_users_profiles_file_is_kept(monkeypatch, tmp_path):
    from coil_deploy.ros.qos import DDS_PROFILES_ENV, use_dds_profiles
    mine = tmp_path / 'mine.xml'
    monkeypatch.setenv(DDS_PROFILES_ENV, str(mine))
    assert use_dds_profiles() == str(mine)


def test_fast_dds_reads_the_packaged_profiles_without_error(tmp_path, monkeypatch):
    """Fast DDS parses the file at a process's first participant and says so on a wrong
    tag (the control: a misspelt element is reported)."""
    from coil_deploy.ros.qos import DDS_PROFILES_ENV, dds_profiles_file
    monkeypatch.delenv(DDS_PROFILES_ENV, raising=False)
    for path in (dds_profiles_file('LOCALHOST'), dds_profiles_file('SUBNET')):
        assert _fast_dds_errors(path) == '', path
    typo = tmp_path / 'typo.xml'
    typo.write_text(open(path).read().replace('heartbeatPeriod>', 'heartbeatPeriodX>'))
    assert 'Error parsing' in _fast_dds_errors(str(typo))


_PORT_MAPS = ('import sys, rclpy; from std_msgs.msg import Bool; '
              'rclpy.init(domain_id=int(sys.argv[1])); n = rclpy.create_node("probe"); '
              'n.create_subscription(Bool, "/probe", lambda m: None, 10); '
              'n.create_publisher(Bool, "/probe", 10).publish(Bool(data=True)); '
              'rclpy.spin_once(n, timeout_sec=0.2); '
              'print(sum("fastrtps_port" in line for line in open("/proc/self/maps")))')


def _shared_memory_ports(profiles: str) -> int:
    """How many Fast DDS shared-memory port segments a participant maps."""
    return int(_run_with_profiles(profiles, _PORT_MAPS).stdout.strip().splitlines()[-1])


def test_the_packaged_profiles_keep_user_data_out_of_shared_memory(monkeypatch):
    """Loopback UDP as the one unicast locator: a participant opens no shared-memory port,
    so no killed process can leave one locked (README, "The post-kill stall"). The control:
    the file without the locator list maps ports (Fast DDS's default locators)."""
    from coil_deploy.ros.qos import DDS_PROFILES_ENV, dds_profiles_file, use_dds_profiles
    monkeypatch.delenv(DDS_PROFILES_ENV, raising=False)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    packaged = use_dds_profiles()
    assert packaged == dds_profiles_file('LOCALHOST')
    assert _shared_memory_ports(packaged) == 0
    assert _shared_memory_ports(dds_profiles_file('SUBNET')) > 0
