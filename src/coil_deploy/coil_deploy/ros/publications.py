"""What each node process published, per topic (re-sends apart), and the wait for
its reliable readers' acknowledgements before it exits: the tests compare these counts
with the bag."""

from __future__ import annotations

from typing import Sequence

from rclpy.node import Node


class PublicationCounts(dict):
    """Messages a node published, per topic; re-sends (stall recovery) apart, because
    the recorder keeps one copy of a repeated message."""

    def __init__(self) -> None:
        super().__init__()
        self.repeats: dict[str, int] = {}
        self.repeating = False
        self.by_node: dict[str, dict[str, int]] = {}    # composed: node -> topic -> n


def count_publications() -> PublicationCounts:
    """Count every publish of every publisher this process creates from now on (before
    the node is built: a node publishes in its __init__ too)."""
    counts = PublicationCounts()
    create = Node.create_publisher

    def create_publisher(self, *args, **kwargs):
        pub = create(self, *args, **kwargs)
        topic, publish = pub.topic_name, pub.publish

        own = counts.by_node.setdefault(self.get_name(), {})

        def counted(msg):
            publish(msg)
            book = counts.repeats if counts.repeating else counts
            book[topic] = book.get(topic, 0) + 1
            if not counts.repeating:
                own[topic] = own.get(topic, 0) + 1
        pub.publish = counted
        return pub
    Node.create_publisher = create_publisher
    global _COUNTS
    _COUNTS = counts
    return counts


_COUNTS: PublicationCounts | None = None


class repeating:
    """``with repeating(node):`` publications inside are counted as re-sends."""

    def __init__(self, node: Node) -> None:
        self.counts = _COUNTS

    def __enter__(self):
        if self.counts is not None:
            self.counts.repeating = True

    def __exit__(self, *exc):
        if self.counts is not None:
            self.counts.repeating = False


def flush_publishers(node: Node | Sequence[Node], counts: PublicationCounts,
                     timeout: float = 2.0) -> None:
    """Before exiting: wait until every reliable reader (the recorder) has acknowledged
    what was published, so a stopped run loses nothing; then say what was published
    (one JSON line, which tests compare with the bag)."""
    import json
    import time
    from rclpy.duration import Duration
    unacked = []
    deadline = time.monotonic() + timeout      # shared: a reader that left never acks
    nodes = [node] if isinstance(node, Node) else list(node)
    for pub in (p for n in nodes for p in n.publishers):
        try:
            left = max(0.01, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                unacked.append(pub.topic_name)
        except Exception:                       # context already gone: nothing to wait for
            unacked.append(pub.topic_name)
    report = {'counts': dict(counts), 'repeats': counts.repeats,
              'unacknowledged': sorted(set(unacked))}
    if len(nodes) > 1:                          # composed: what each node published
        report['by_node'] = {n.get_name(): counts.by_node.get(n.get_name(), {})
                             for n in nodes}
    print('published messages: ' + json.dumps(report, sort_keys=True), flush=True)
