"""SourceGuard without ROS: trusted, unknown-yet and unexpected publishers of a link topic."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("rclpy")     # graph_guard sits in the node layer (rcl_io's gid_text)

from tcopc_ros.ros.graph_guard import _UNKNOWN_NODE, SourceGuard  # noqa: E402

TOPIC = "link/node1/force_in"
RELAY, INTRUDER = b"\x01" * 16, b"\x02" * 16


class FakeGraph:
    """The few rclpy.Node calls SourceGuard makes; ``publishers`` is what the graph shows."""

    def __init__(self):
        self.publishers: dict[bytes, str] = {}

    def get_namespace(self) -> str:
        return "/tcopc"

    def resolve_topic_name(self, name: str) -> str:
        return "/tcopc/" + name

    def get_publishers_info_by_topic(self, _full: str):
        return [SimpleNamespace(endpoint_gid=list(g), node_name=n, node_namespace="/tcopc")
                for g, n in self.publishers.items()]


def _guard():
    graph = FakeGraph()
    guard = SourceGuard(graph, [(TOPIC, 0, [("", "delay_relay")])])
    return graph, guard


def test_a_publisher_not_yet_in_the_graph_is_dropped_but_no_intrusion():
    graph, guard = _guard()
    graph.publishers[RELAY] = _UNKNOWN_NODE          # endpoint known, its node not yet
    before = guard.unverified
    assert not guard.accept(TOPIC, RELAY)
    assert "not yet in the graph" in guard.dropped_publisher(before)
    assert guard.intrusions == []
    graph.publishers[RELAY] = "delay_relay"          # discovery done
    guard.refresh_all()
    before = guard.unverified
    assert guard.accept(TOPIC, RELAY)
    assert guard.unverified == before


def test_an_unexpected_publisher_is_dropped_and_reported():
    graph, guard = _guard()
    graph.publishers[RELAY] = "delay_relay"
    graph.publishers[INTRUDER] = "intruder"
    guard.pin()
    before = guard.unverified
    assert guard.accept(TOPIC, RELAY)
    assert not guard.accept(TOPIC, INTRUDER)
    assert guard.dropped_publisher(before) == "an unexpected publisher"
    assert [i.node for i in guard.intrusions] == ["intruder"]
    assert guard.intruders_per_link(1) == [1]
