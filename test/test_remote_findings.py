"""The supervisor's handling of other nodes' writer findings and of /safety/reset while a
foreign writer is present (core/safety/writers.py RemoteFindings, reset_refusal), and the
wording of a lost node's break (core/safety/lost_nodes.py lost_text): pure, no DDS."""

from __future__ import annotations

from coil_deploy.core.safety.lost_nodes import lost_text
from coil_deploy.core.safety.writers import (FOREIGN_PUBLISHER, FOREIGN_SAMPLE, RemoteFindings,
                                             Writer, reset_refusal)

FINDING = ('foreign_publisher: /fbg/joint_states (published by plant_simulator only): '
           'an unknown writer (GID 0a0b) sent a sample: it is dropped')


def test_a_finding_of_another_node_is_a_break_naming_who_saw_it():
    remote = RemoteFindings('safety_supervisor')
    action = remote.status('joint_controller/writers', FINDING,
                           {'code': FOREIGN_PUBLISHER}, broken=False, reason='')
    assert action == ('break', FINDING.split(': it is ')[0] + ' (seen by joint_controller)')
    assert remote.seen_by() == ['joint_controller']


def test_own_statuses_other_statuses_and_reports_are_not_breaks():
    remote = RemoteFindings('safety_supervisor')
    assert remote.status('safety_supervisor/writers', FINDING, {'code': FOREIGN_PUBLISHER},
                         False, '') is None
    assert remote.status('joint_controller', FINDING, {'code': FOREIGN_PUBLISHER},
                         False, '') is None
    assert remote.status('base_controller/writers', 'a dropped sample',
                         {'code': FOREIGN_SAMPLE, 'writers_foreign_present': '1'},
                         False, '') is None
    # a report-only finding still means that node sees a foreign writer now
    assert remote.seen_by() == ['base_controller']


def test_a_writer_gone_is_no_longer_seen():
    remote = RemoteFindings('safety_supervisor')
    remote.status('joint_controller/writers', FINDING, {'code': FOREIGN_PUBLISHER}, False, '')
    remote.status('joint_controller/writers', 'all writers expected',
                  {'writers_foreign_present': '0'}, True, 'x')
    assert remote.seen_by() == []


def test_once_broken_a_later_finding_names_the_intruder_its_gid_stood_for():
    remote = RemoteFindings('safety_supervisor')
    reason = 'foreign_publisher: /fbg/joint_states: an unknown writer (GID 0a0b) sent a sample'
    action = remote.status('joint_controller/writers', FINDING,
                           {'code': FOREIGN_PUBLISHER, 'intruder': "node '/intruder' (GID 0a0b)"},
                           broken=True, reason=reason)
    assert action == ('amend', "foreign_publisher: /fbg/joint_states: node '/intruder' "
                      "(GID 0a0b) (named by joint_controller) sent a sample")
    # another intruder, or one still unknown, changes nothing
    assert remote.status('joint_controller/writers', FINDING,
                         {'code': FOREIGN_PUBLISHER, 'intruder': "node '/other' (GID ffff)"},
                         True, reason) is None
    assert remote.status('joint_controller/writers', FINDING,
                         {'code': FOREIGN_PUBLISHER, 'intruder': 'an unknown writer (GID 0a0b)'},
                         True, reason) is None


def test_a_reset_is_refused_while_a_foreign_writer_is_present_here_or_elsewhere():
    intruder = Writer('/fbg/joint_states', b'\x0a' * 24, 'intruder', '/')
    here = reset_refusal([intruder], ['joint_controller'], 'the reason')
    assert here.startswith('break kept: foreign_publisher: a writer the wiring does not '
                           'allow is present: /fbg/joint_states: ')
    assert intruder.describe() in here
    elsewhere = reset_refusal([], ['base_controller', 'joint_controller'], 'the reason')
    assert elsewhere == ('break kept: foreign_publisher: a writer the wiring does not allow '
                         'is still present (seen by base_controller, joint_controller): '
                         'the reason')
    assert reset_refusal([], [], 'the reason') is None


def test_the_lost_node_reason_says_what_found_it():
    assert lost_text(['wdot'], 0.002, waited=1.005) == (
        'heartbeat_lost: no wdot for t = 0.002 s: within 1005 ms (a node stopped publishing)')
    assert lost_text(['growth', 'injection'], since=0.061, lease=0.03) == (
        'heartbeat_lost: no growth, injection: its writer lost liveliness (lease 30 ms), '
        '61 ms after its last message (a node stopped publishing)')
    assert lost_text(['torque'], 1.0, how='its process is gone (bond closed)', since=0.0) == (
        'heartbeat_lost: no torque for t = 1.000 s: its process is gone (bond closed), 0 ms '
        'after its last message (a node stopped publishing)')
