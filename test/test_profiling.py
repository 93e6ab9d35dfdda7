"""ros/profiling.py: the per-stage timings COIL_DEPLOY_PROFILE=1 prints, and nothing
recorded (the publisher untouched) without it."""

import re

from coil_deploy.ros.profiling import TickProfile, realtime_report


class FakePublisher:
    def __init__(self):
        self.sent = []

    def publish(self, data):
        self.sent.append(data)


def test_off_it_records_nothing_and_leaves_publishers_alone(monkeypatch):
    monkeypatch.delenv('COIL_DEPLOY_PROFILE', raising=False)
    prof = TickProfile()
    pub = FakePublisher()
    publish = pub.publish
    assert prof.timed(pub, '/fbg/joint_states').publish == publish
    prof.new_tick()
    prof.since_tick('torque')
    prof.add('step_and_publish', 0.001)
    assert prof.samples == {} and prof.report() == []


def test_on_it_times_stages_and_publishes(monkeypatch):
    monkeypatch.setenv('COIL_DEPLOY_PROFILE', '1')
    prof = TickProfile()
    pub = prof.timed(FakePublisher(), '/clock')
    pub.publish(b'x')
    assert pub.sent == [b'x']                         # still delivered
    prof.new_tick()
    prof.since_tick('torque')
    prof.since_tick('torque')
    prof.add('step_and_publish', 0.002)
    prof.add('step_and_publish', 0.001)
    prof.add('step_and_publish', 0.100)            # one stall: the max says it
    assert set(prof.samples) == {'pub /clock', 'publish', 'torque', 'step_and_publish'}
    assert len(prof.samples['torque']) == 2
    lines = prof.report()
    step = next(line for line in lines if line.startswith('profile step_and_publish'))
    assert re.fullmatch(r'profile step_and_publish: median 2\.000 ms, p90 80\.400 ms, '
                        r'max 100\.000 ms \(n 3\)', step), step


def test_the_realtime_report_names_the_worst_passes_in_order():
    lines = realtime_report([0.1] * 20 + [5.0, 0.2], [1.0, 2.5])
    assert lines[0].startswith('profile worst loop passes (pass, lateness ms): ')
    assert '20: 5.0' in lines[0] and lines[0].count(':') == 11
    assert lines[1] == 'profile first latencies (ms): 1.0, 2.5'
