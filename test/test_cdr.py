"""The fast CDR encoders (cdr.py) against rosbags, and a simulated bag read back by
rosbags' AnyReader and by the mcap / mcap_ros2 readers."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from coil_deploy.contract import cdr
from coil_deploy.bag.writer import BagWriter, SimulationSink
from coil_deploy.core.params.table import load_scenario
from coil_deploy.core.loop.simulation import run
from coil_deploy.contract.topics import TOPICS

with warnings.catch_warnings():      # mcap_ros2 0.6's reader warns about itself on import
    warnings.simplefilter('ignore', DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

ROOT = Path(__file__).resolve().parents[1]
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types

STAMPS = [(0, 0), (12, 345_678_901), (2**31 - 1, 999_999_999), (-3, 5)]
CONTACT_POINT = (0.127, 0.331)          # e of the common model


def _ref(msg, typename: str) -> bytes:
    return bytes(TS.serialize_cdr(msg, typename))


def _header(sec, nsec, frame):
    return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=sec,
                                                                           nanosec=nsec),
                                    frame_id=frame)


JOINT_STATES = [
    # frame,        names,                              n_pos, n_vel, n_eff
    ('',            ('base_insertion',),                1,     0,     0),
    ('',            ('tip_joint_1', 'tip_joint_2'),     2,     0,     0),
    ('',            ('tip_joint_1', 'tip_joint_2'),     0,     0,     2),
    ('',            ('coil_helix_length', 'coil_mass'), 2,     2,     0),
    ('world',       ('delta_w',),                       1,     1,     1),
    ('abc',         ('a', 'bc'),                        2,     2,     2),
    ('catheter_b',  ('x',),                             0,     1,     0),
    ('',            ('abcd', 'e'),                      0,     0,     0),
    ('w',           ('tip_joint_1',),                   1,     0,     1),
]


@pytest.mark.parametrize('stamp', STAMPS)
@pytest.mark.parametrize('frame, names, n_pos, n_vel, n_eff', JOINT_STATES)
def test_joint_state(stamp, frame, names, n_pos, n_vel, n_eff):
    rng = np.random.default_rng(len(names) + 3 * n_pos + 5 * n_vel + 7 * n_eff)
    pos, vel, eff = (rng.normal(size=n) for n in (n_pos, n_vel, n_eff))
    encode = cdr.joint_state(frame, names, n_pos, n_vel, n_eff)
    msg = T['sensor_msgs/msg/JointState'](header=_header(*stamp, frame), name=list(names),
                                          position=pos, velocity=vel, effort=eff)
    assert encode(*stamp, *pos, *vel, *eff) == _ref(msg, 'sensor_msgs/msg/JointState')


@pytest.mark.parametrize('stamp', STAMPS)
@pytest.mark.parametrize('frame', ['world', '', 'ab'])
def test_point_stamped(stamp, frame):
    xyz = (0.1405391, -0.2628881, 1e-300)
    msg = T['geometry_msgs/msg/PointStamped'](header=_header(*stamp, frame),
                                              point=T['geometry_msgs/msg/Point'](*xyz))
    assert cdr.point_stamped(frame)(*stamp, *xyz) == _ref(msg, 'geometry_msgs/msg/PointStamped')


def _vec(x, y, z):
    return T['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


@pytest.mark.parametrize('stamp', STAMPS)
@pytest.mark.parametrize('frame', ['catheter_base', 'world', ''])
def test_twist_stamped(stamp, frame):
    v = (-0.0057794826, 0.0, 0.0, 0.25, -1.5, math.pi)
    msg = T['geometry_msgs/msg/TwistStamped'](
        header=_header(*stamp, frame),
        twist=T['geometry_msgs/msg/Twist'](linear=_vec(*v[:3]), angular=_vec(*v[3:])))
    assert cdr.twist_stamped(frame)(*stamp, *v) == _ref(msg, 'geometry_msgs/msg/TwistStamped')


@pytest.mark.parametrize('stamp', STAMPS)
@pytest.mark.parametrize('frame', ['world', 'xyz'])
def test_wrench_stamped(stamp, frame):
    v = (0.06, -0.078, 0.0, 1e-3, -2e-3, 3e-3)
    msg = T['geometry_msgs/msg/WrenchStamped'](
        header=_header(*stamp, frame),
        wrench=T['geometry_msgs/msg/Wrench'](force=_vec(*v[:3]), torque=_vec(*v[3:])))
    assert cdr.wrench_stamped(frame)(*stamp, *v) == _ref(msg,
                                                        'geometry_msgs/msg/WrenchStamped')


@pytest.mark.parametrize('stamp', STAMPS)
def test_clock(stamp):
    msg = T['rosgraph_msgs/msg/Clock'](clock=T['builtin_interfaces/msg/Time'](*stamp))
    assert cdr.clock()(*stamp) == _ref(msg, 'rosgraph_msgs/msg/Clock')


@pytest.mark.parametrize('value', [True, False])
def test_bool(value):
    assert cdr.bool_msg(value) == _ref(T['std_msgs/msg/Bool'](data=value), 'std_msgs/msg/Bool')


DIAGNOSTICS = [
    # id,           statuses (level, name, message, hardware_id, [(key, value), ...])
    ('none',        []),
    ('ok',          [(0, 'safety_supervisor', 'ok', 'coil_deploy', [('broken', 'false')])]),
    ('break',       [(2, 'safety_supervisor', 'target_outside_c_join: x* = (0.14457, '
                      '0.24259) m left C_join', 'coil_deploy', [('broken', 'true')])]),
    ('several',     [(0, 'a', '', '', []),
                     (1, 'joint_controller', 'warn', 'hw1', [('k', 'v'), ('kk', ''),
                                                             ('', 'vvv')]),
                     (3, 'plant_simulator', 'stale', 'x', [('rate_hz', '500.0')]),
                     (2, 'bc', 'err', 'odd_len', [('a' * 7, 'b' * 9)])]),
    ('unicode',     [(1, 'n\u00e9', 'm\u00fc', 'h', [('\u00b5', '\u03b2*')])]),
]


@pytest.mark.parametrize('stamp', STAMPS[:3])
@pytest.mark.parametrize('name, statuses', DIAGNOSTICS, ids=[d[0] for d in DIAGNOSTICS])
def test_diagnostic_array(stamp, name, statuses):
    status = [T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=int(level), name=n, message=m, hardware_id=hw,
        values=[T['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in kv])
        for level, n, m, hw, kv in statuses]
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](header=_header(*stamp, ''), status=status)
    assert cdr.diagnostic_array(*stamp, statuses) == _ref(msg,
                                                         'diagnostic_msgs/msg/DiagnosticArray')


def test_encoder_round_trips_through_rosbags():
    data = cdr.joint_state('', ('tip_joint_1', 'tip_joint_2'), 2, 0, 2)(7, 8, 0.1, 0.2,
                                                                          -0.3, 0.4)
    msg = TS.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 8)
    assert list(msg.name) == ['tip_joint_1', 'tip_joint_2']
    np.testing.assert_array_equal(msg.position, [0.1, 0.2])
    np.testing.assert_array_equal(msg.effort, [-0.3, 0.4])
    assert len(msg.velocity) == 0


# --- A bag of a 0.5 s R3-A run --------------------------------------------------------------

@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('bag')
    short = tmp / 'short.yaml'
    short.write_text('/**:\n  ros__parameters:\n    scenario:\n      duration: 0.5\n')
    scenario = load_scenario([ROOT / 'config' / 'r3a_force_regulation.yaml', short])
    v = scenario.values
    writer = BagWriter(tmp / 'bag')
    try:
        outcome = run(scenario, SimulationSink(writer, v['sim.time_step'],
                                               v['model.base_angle']))
    finally:
        writer.close()
    meta = yaml.safe_load((tmp / 'bag' / 'metadata.yaml').read_text())
    return tmp / 'bag', meta['rosbag2_bagfile_information'], writer.count, outcome


def test_bag_metadata(bag):
    path, info, count, outcome = bag
    assert outcome.completed
    assert info['message_count'] == count > 1000
    assert info['storage_identifier'] == 'mcap'
    per_topic = {t['topic_metadata']['name']: t['message_count']
                 for t in info['topics_with_message_count']}
    assert set(per_topic) == {t.name for t in TOPICS}
    assert sum(per_topic.values()) == count
    assert per_topic['/plant/contact_force'] == 251          # 500 Hz over [0, 0.5] s


def test_bag_decodes_with_rosbags_anyreader(bag):
    path, info, count, outcome = bag
    per_topic = {}
    n = 0
    with AnyReader([path], default_typestore=TS) as reader:
        for conn, ts, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            per_topic.setdefault(conn.topic, []).append((ts, msg))
            n += 1
    assert n == info['message_count']
    # content check: the ground-truth force is the trace's F_e, log time = stamp
    forces = per_topic['/plant/contact_force']
    trace = outcome.trace
    assert len(forces) == len(trace.f_e)
    assert min(trace.f_e) < -0.05                   # the run reached contact
    for (ts, msg), t, fe, (tx, ty) in zip(forces, trace.t, trace.f_e, trace.tip):
        assert ts == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert ts == round(t * 1e9)
        # |F_e| along u = (e - tip) / |e - tip| (design.md topics table)
        rx, ry = CONTACT_POINT[0] - tx, CONTACT_POINT[1] - ty
        rho = math.hypot(rx, ry)
        np.testing.assert_allclose([msg.wrench.force.x, msg.wrench.force.y],
                                   [-fe * rx / rho, -fe * ry / rho], rtol=0, atol=1e-15)
    breaks = [m.data for _, m in per_topic['/safety/break']]
    assert breaks == [False]
    tips = per_topic['/plant/tip_position']
    np.testing.assert_array_equal([(m.point.x, m.point.y) for _, m in tips], trace.tip)


def test_bag_decodes_with_mcap_ros2(bag):
    path, info, count, outcome = bag
    (mcap_file,) = path.glob('*.mcap')
    n = 0
    topics = set()
    for decoded in read_ros2_messages(str(mcap_file)):
        assert decoded.ros_msg is not None
        topics.add(decoded.channel.topic)
        n += 1
    assert n == info['message_count']
    assert topics == {t.name for t in TOPICS}
    with open(mcap_file, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == info['message_count']
