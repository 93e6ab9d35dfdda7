"""ros/writers.py WriterGuard on a fake node's graph (no DDS): what the graph shows, when."""

from __future__ import annotations

from types import SimpleNamespace

from coil_deploy.ros.writers import UNKNOWN, WriterGuard

FBG = '/fbg/joint_states'
PLANT_GID = bytes(range(16)) + bytes(8)


class FakeNode:
    def __init__(self):
        self.graph = {FBG: [('plant_simulator', '/', PLANT_GID)]}
        self.logged = []
        self.context = SimpleNamespace(ok=lambda: False)

    def get_name(self):
        return 'joint_controller'

    def create_timer(self, *args, **kwargs):
        return None

    def get_logger(self):
        log = self.logged.append
        return SimpleNamespace(info=log, error=log, warning=log)

    def get_publishers_info_by_topic(self, topic):
        self.list_reads = getattr(self, 'list_reads', 0) + 1
        return [SimpleNamespace(node_name=n, node_namespace=ns, endpoint_gid=list(g))
                for n, ns, g in self.graph.get(topic, [])]

    def count_publishers(self, topic):
        return len(self.graph.get(topic, []))


def active_guard():
    node = FakeNode()
    guard = WriterGuard(node)
    guard.add(FBG)
    guard.refresh(FBG)
    guard.activate()
    assert guard.ids.active and guard.admit(FBG)
    return node, guard


def test_a_pinned_writer_shown_nameless_for_a_moment_keeps_its_samples():
    node, guard = active_guard()
    node.graph[FBG] = [(UNKNOWN[0], UNKNOWN[1], PLANT_GID)]     # another participant joined
    guard.refresh(FBG)                                          # (the poll, a matched event)
    assert guard.admit(FBG) and FBG not in guard.suspect
    assert guard.dropped == 0 and not guard.findings


def test_a_new_nameless_writer_is_foreign_at_once_and_named_later():
    """The exception is for the pinned GID only: another, nameless writer is reported by
    GID on the first look (an active node pinned every expected writer) and its samples
    dropped; when its name comes, the finding is reported again, named."""
    node, guard = active_guard()
    other = bytes([9] * 16) + bytes(8)
    node.graph[FBG] = [('plant_simulator', '/', PLANT_GID), (UNKNOWN[0], UNKNOWN[1], other)]
    guard.refresh(FBG)
    assert [f.writer.node for f in guard.findings] == ['']
    assert not guard.admit(FBG) and guard.dropped == 1
    node.graph[FBG][-1] = ('fbg_spoofer', '/', other)
    guard.refresh(FBG)
    assert not guard.unnamed and not guard.admit(FBG)


def test_a_new_match_is_reported_with_when_it_happened():
    """A reader's new match is stamped (system time) and reported on /diagnostics as
    writers_matched_at<topic>: what an intruder's detection latency counts from
    (test_foreign_writer); a writer leaving (a negative change) does not move it."""
    import time
    node, guard = active_guard()
    sent = []
    node.context = SimpleNamespace(ok=lambda: True)
    node.pub_diag = SimpleNamespace(publish=sent.append)
    node.get_clock = lambda: SimpleNamespace(now=lambda: SimpleNamespace(nanoseconds=0))
    before = time.time()
    guard.matched(FBG, SimpleNamespace(current_count_change=1))
    at = guard.matched_wall[FBG]
    assert before <= at <= time.time()
    guard.matched(FBG, SimpleNamespace(current_count_change=-1))
    assert guard.matched_wall[FBG] == at
    guard.poll()                                    # the state changed: reported
    from coil_deploy.contract import cdr
    _, statuses = cdr.read_diagnostic_array(sent[-1])
    values = dict(statuses[0][4])
    assert float(values[f'writers_matched_at{FBG}']) == round(at, 6)


def test_the_poll_reads_a_publisher_list_only_where_it_can_have_changed(monkeypatch):
    """The 50 ms poll compares the cheap publisher count and reads the list (rclpy builds
    its QoS objects in Python: a third of a composed graph's executor time) only when the
    count changed, a writer awaits its name, or FULL_READ_S has passed; a new writer is
    still found by the first poll after it appeared, before it has sent anything."""
    import coil_deploy.ros.writers as writers
    clock = [100.0]
    monkeypatch.setattr(writers.time, 'monotonic', lambda: clock[0])
    node, guard = active_guard()
    node.list_reads = 0
    for _ in range(5):                              # nothing changed: counts only
        clock[0] += writers.POLL_S
        guard.poll()
    assert node.list_reads == 0
    other = bytes([9] * 16) + bytes(8)
    node.graph[FBG] = [('plant_simulator', '/', PLANT_GID), ('fbg_republisher', '/', other)]
    clock[0] += writers.POLL_S
    guard.poll()                                    # the count changed: read, found
    assert node.list_reads == 1
    assert [f.writer.node for f in guard.findings] == ['fbg_republisher']
    # a new nameless writer: reported by GID at once, then read on every poll (it awaits
    # its name) until it has one
    third = bytes([7] * 16) + bytes(8)
    node.graph[FBG].append((UNKNOWN[0], UNKNOWN[1], third))
    node.list_reads = 0
    for _ in range(3):
        clock[0] += 0.001
        guard.poll()
    assert node.list_reads == 3 and guard.findings[-1].writer.node == ''
    node.graph[FBG][-1] = ('fbg_spoofer', '/', third)
    guard.poll()
    assert not guard.unnamed
    # the backstop: a list is read again after FULL_READ_S whatever the count says
    node.list_reads = 0
    clock[0] += 0.01
    guard.poll()
    assert node.list_reads == 0
    node.list_reads = 0
    clock[0] += writers.FULL_READ_S
    guard.poll()
    assert node.list_reads == 1
