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
    assert "not yet in the graph" in guard.refusal(TOPIC, RELAY)
    assert guard.intrusions == [] and guard.unverified == 1
    graph.publishers[RELAY] = "delay_relay"          # discovery done
    guard.refresh_all()
    assert guard.refusal(TOPIC, RELAY) is None
    assert guard.unverified == 1


def test_an_unexpected_publisher_is_dropped_and_reported():
    graph, guard = _guard()
    graph.publishers[RELAY] = "delay_relay"
    graph.publishers[INTRUDER] = "intruder"
    guard.pin()
    assert guard.refusal(TOPIC, RELAY) is None
    assert guard.refusal(TOPIC, INTRUDER) == "an unexpected publisher"
    assert guard.refusal(TOPIC, None) is None        # publisher unknown: rclpy fallback
    assert [i.node for i in guard.intrusions] == ["intruder"]
    assert guard.intruders_per_link(1) == [1]


RESTARTED = b"\x03" * 16


def _trusted_relay_then_restart():
    graph, guard = _guard()
    graph.publishers[RELAY] = "delay_relay"
    guard.pin()
    return graph, guard


def test_a_backlog_of_the_killed_publisher_does_not_block_its_restarted_successor():
    import time

    graph, guard = _trusted_relay_then_restart()
    # a descheduled reader takes, now, samples DDS received 1 s ago from the old relay
    old = time.time_ns() - 1_000_000_000
    assert guard.refusal(TOPIC, RELAY, old) is None
    # restarted under its name; the graph still lists the dead one (until its lease ends)
    graph.publishers[RESTARTED] = "delay_relay"
    assert guard.refusal(TOPIC, RESTARTED, time.time_ns()) is None    # takes over
    assert guard.intrusions == []


def test_without_reception_times_the_same_backlog_makes_the_successor_an_intruder():
    """What the nodes did before they passed DDS's reception time (the kill-test failure)."""
    graph, guard = _trusted_relay_then_restart()
    assert guard.refusal(TOPIC, RELAY) is None         # taken now, reception time unknown
    graph.publishers[RESTARTED] = "delay_relay"
    assert guard.refusal(TOPIC, RESTARTED) == "an unexpected publisher"
    assert len(guard.intrusions) == 1


def test_a_second_publisher_under_the_expected_name_while_the_first_sends_is_an_intrusion():
    import time

    graph, guard = _trusted_relay_then_restart()
    assert guard.refusal(TOPIC, RELAY, time.time_ns()) is None       # received just now
    graph.publishers[RESTARTED] = "delay_relay"
    assert guard.refusal(TOPIC, RESTARTED, time.time_ns()) == "an unexpected publisher"
    assert [i.gid for i in guard.intrusions] and guard.intruders_per_link(1) == [1]
