"""Writer identity (core.safety.writers): synthetic graph and sample events, one rule each.

The supervisor's view: /fbg/joint_states (safety-relevant, the plant publishes it) and
/controller/tip_target standing in for a non-safety input (the joint controller). GIDs
are 16 bytes as rclpy 7.1's TopicEndpointInfo.endpoint_gid gives them (a list of ints).
"""

from __future__ import annotations

import pytest

from coil_deploy.contract.sros2_policy import node_profile, publishers_of
from coil_deploy.core.safety.writers import (FOREIGN_PUBLISHER, FOREIGN_SAMPLE, GID_SIZE,
                                             WriterIdentity, gid_key)

FBG, TARGET = '/fbg/joint_states', '/controller/tip_target'


def gid(n: int) -> list[int]:
    return [n] + [0] * 14 + [n]


PLANT, PLANT_RESTARTED, INTRUDER, JOINT = gid(1), gid(2), gid(9), gid(3)


def identity() -> WriterIdentity:
    ids = WriterIdentity('safety_supervisor', {FBG: ['plant_simulator'],
                                               TARGET: ['joint_controller']},
                         safety_topics={FBG})
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT)], 0.0)
    ids.publishers_seen(TARGET, [('joint_controller', '/', JOINT)], 0.0)
    assert ids.activate(0.1) == []
    return ids


def test_samples_of_the_pinned_writer_are_accepted():
    ids = identity()
    verdicts = [ids.sample(FBG, PLANT, 0.2 + i * 0.002) for i in range(5)]
    assert all(v.accepted and v.reason == 'pinned' and v.finding is None for v in verdicts)
    assert ids.sample(TARGET, bytes(JOINT), 0.3).accepted     # bytes or ints: one writer
    s = ids.summary()
    assert (s['accepted'], s['dropped'], s['findings'], s['foreign_present']) == (6, 0, 0, 0)
    assert ids.foreign_present() == []


def test_foreign_sample_on_a_safety_topic_is_dropped_and_names_the_intruder():
    ids = identity()
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT), ('spoofer', '/lab', INTRUDER)],
                        0.5)                    # (its appearance is a finding of its own)
    first = ids.sample(FBG, INTRUDER, 0.6)
    assert not first.accepted and first.reason == 'foreign'
    assert first.writer.node == 'spoofer' and first.writer.namespace == '/lab'
    again = ids.sample(FBG, INTRUDER, 0.7)
    assert not again.accepted and again.finding is None      # reported once, counted always
    assert ids.sample(FBG, PLANT, 0.7).accepted               # the genuine stream goes on
    assert ids.summary()['topics'][FBG]['dropped'] == 2
    (finding,) = ids.findings
    assert finding.code == FOREIGN_PUBLISHER and finding.topic == FBG
    assert finding.text.startswith(f'foreign_publisher: {FBG}')
    assert '/lab/spoofer' in finding.text and 'plant_simulator' in finding.text


def test_a_sample_from_a_writer_the_graph_has_not_shown_names_its_gid():
    ids = identity()
    v = ids.sample(FBG, INTRUDER, 0.4)          # arrived before the graph event
    assert not v.accepted and v.finding is not None and v.finding.code == FOREIGN_PUBLISHER
    assert bytes(INTRUDER).hex() in v.finding.text and 'unknown writer' in v.finding.text


def test_foreign_sample_on_a_non_safety_topic_is_dropped_and_reported_without_a_break():
    ids = identity()
    ids.publishers_seen(TARGET, [('joint_controller', '/', JOINT), ('rogue', '/', INTRUDER)],
                        0.5)
    assert ids.findings == []                   # appearing on a non-safety topic: no finding
    v = ids.sample(TARGET, INTRUDER, 0.6)
    assert not v.accepted and v.finding is not None and v.finding.code == FOREIGN_SAMPLE
    assert 'rogue' in v.finding.text and v.finding.text.endswith('dropped')
    assert not v.writer.safety
    assert [w.node for w in ids.foreign_present()] == ['rogue']
    assert ids.foreign_present(safety_only=True) == []
    assert dict(ids.diagnostic_values())['writers_dropped'] == '1'


def test_a_second_publisher_on_a_safety_topic_is_a_finding_before_it_sends_anything():
    ids = identity()
    new = ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT), ('spoofer', '/', INTRUDER)],
                              0.5)
    assert len(new) == 1 and new[0].code == FOREIGN_PUBLISHER
    assert 'appeared (nothing sent yet)' in new[0].text and new[0].t == 0.5
    # the same graph reported again (another endpoint changed) is no new finding
    assert ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT),
                                     ('spoofer', '/', INTRUDER)], 0.6) == []
    assert [(w.topic, w.node) for w in ids.foreign_present()] == [(FBG, 'spoofer')]
    assert ids.sample(FBG, INTRUDER, 0.7).finding is None      # already reported


def test_a_publisher_that_leaves_is_no_longer_present():
    ids = identity()
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT), ('spoofer', '/', INTRUDER)], 0.5)
    assert len(ids.foreign_present(safety_only=True)) == 1
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT)], 0.8)
    assert ids.foreign_present() == []
    assert ids.summary()['foreign_present'] == 0
    late = ids.sample(FBG, INTRUDER, 0.9)       # a sample still in flight: still foreign
    assert not late.accepted and late.writer.node == 'spoofer'


def test_a_restarted_publisher_is_foreign_until_the_node_is_activated_again():
    ids = identity()
    ids.publishers_seen(FBG, [], 1.0)                            # the plant died
    new = ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT_RESTARTED)], 1.5)
    assert len(new) == 1 and 'not pinned at activation' in new[0].text
    assert not ids.sample(FBG, PLANT_RESTARTED, 1.6).accepted
    assert ids.sample(FBG, PLANT, 1.6).accepted      # the old writer (a late sample) stays pinned
    assert ids.activate(2.0) == []                              # re-activation pins it
    assert ids.sample(FBG, PLANT_RESTARTED, 2.1).accepted
    assert ids.foreign_present() == []


def test_subscribers_never_matter():
    """A bystander that only subscribes changes the graph but not the publisher lists:
    re-reporting them yields nothing, and the bystander's node name never appears."""
    ids = identity()
    for t in (0.5, 0.6):                         # graph events caused by a new subscriber
        assert ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT)], t) == []
        assert ids.publishers_seen(TARGET, [('joint_controller', '/', JOINT)], t) == []
    assert ids.findings == [] and ids.foreign_present() == []
    assert ids.sample(FBG, PLANT, 0.7).accepted


def test_before_activation_only_expected_writers_pass_and_activation_reports_the_rest():
    ids = WriterIdentity('safety_supervisor', {FBG: ['plant_simulator']}, {FBG})
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT), ('spoofer', '/', INTRUDER)], 0)
    assert ids.sample(FBG, PLANT, 0.0).reason == 'before_activation'
    assert not ids.sample(FBG, INTRUDER, 0.0).accepted
    assert ids.findings == []                   # judged at activation
    (finding,) = ids.activate(0.1)
    assert finding.writer.node == 'spoofer' and finding.code == FOREIGN_PUBLISHER


def test_an_expected_publisher_absent_at_activation_is_named_and_not_trusted_later():
    ids = WriterIdentity('safety_supervisor', {FBG: ['plant_simulator']}, {FBG})
    ids.activate(0.0)
    assert ids.summary()['topics'][FBG]['missing_at_activation'] == ['plant_simulator']
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT)], 0.5)
    assert not ids.sample(FBG, PLANT, 0.6).accepted


def test_a_namespace_other_than_the_expected_one_is_foreign():
    ids = WriterIdentity('safety_supervisor', {FBG: ['plant_simulator']}, {FBG})
    ids.publishers_seen(FBG, [('plant_simulator', '/other', PLANT)], 0.0)
    assert len(ids.activate(0.0)) == 1
    assert not ids.sample(FBG, PLANT, 0.1).accepted


def test_without_a_gid_a_sample_passes_only_while_every_writer_present_is_pinned():
    ids = identity()
    assert ids.sample(FBG, None, 0.2).accepted
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT), ('spoofer', '/', INTRUDER)], 0.3)
    v = ids.sample(FBG, None, 0.4)
    assert not v.accepted and v.reason == 'unattributed'


@pytest.mark.parametrize('call, error', [
    (lambda ids: ids.sample('/not/an/input', gid(1), 0.0), ValueError),
    (lambda ids: ids.publishers_seen('/not/an/input', [], 0.0), ValueError),
    (lambda ids: ids.publishers_seen(FBG, [('only_a_name',)], 0.0), ValueError),
    (lambda ids: ids.sample(FBG, 'a string', 0.0), TypeError),
    (lambda ids: ids.sample(FBG, [256], 0.0), ValueError),
    (lambda ids: ids.sample(FBG, b'', 0.0), ValueError),
    (lambda ids: ids.sample(FBG, bytes(GID_SIZE + 1), 0.0), ValueError),
])
def test_bad_input_is_refused_with_a_clear_error(call, error):
    with pytest.raises(error):
        call(identity())


def test_bad_construction_is_refused():
    with pytest.raises(ValueError, match='not an input'):
        WriterIdentity('n', {FBG: ['plant_simulator']}, {'/safety/break'})
    with pytest.raises(TypeError, match='sequence of node names'):
        WriterIdentity('n', {FBG: 'plant_simulator'})
    with pytest.raises(TypeError):
        WriterIdentity('n', {FBG: ['plant_simulator']}, FBG)


def test_gid_keys_are_one_per_writer_whatever_the_form():
    assert gid_key(PLANT) == gid_key(bytes(PLANT)) == gid_key(bytearray(PLANT))
    assert gid_key(PLANT) == gid_key(bytes(PLANT) + bytes(8))     # 16 and 24 byte bindings
    assert gid_key(PLANT) != gid_key(PLANT_RESTARTED)


def test_the_supervisor_built_from_the_wiring_pins_the_plant_only():
    """The tables the node will pass in: its subscriptions and their publishers from the
    contract (the wiring and sros2_policy's extra edges)."""
    inputs = node_profile('safety_supervisor').subscribe
    ids = WriterIdentity('safety_supervisor', {t: publishers_of(t) for t in inputs},
                         safety_topics=[t for t in inputs if t != '/clock'])
    assert ids.inputs[FBG].allowed == {'plant_simulator'}
    assert ids.inputs['/safety/break'].allowed == {'safety_supervisor'}
    ids.publishers_seen(FBG, [('plant_simulator', '/', PLANT)], 0.0)
    ids.activate(0.0)
    assert ids.sample(FBG, PLANT, 0.1).accepted
    assert not ids.sample(FBG, INTRUDER, 0.1).accepted
