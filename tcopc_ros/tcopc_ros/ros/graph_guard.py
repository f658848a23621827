"""Who may publish on a run's link topics, who else does, and which samples to trust.

Fast DDS in these wheels has no DDS-Security: any process on the domain can publish on
``link/<n>/force_in``. A :class:`SourceGuard` watches the ROS graph for a set of topics,
each with the node(s) expected to publish on it (by namespace and node name), and

- counts every *other* publisher as an **intrusion** (reported once per publisher, with
  its node name, namespace and GID), and
- tells, from a sample's publisher GID (:class:`~tcopc_ros.ros.rcl_io.RawReader`), whether
  the sample came from an expected publisher: :meth:`accept`.

Trust is pinned: the expected publishers present when :meth:`pin` is called (the start of
the run) are trusted. A publisher that appears later under an expected name is either a
restarted process (a relay or node that was killed: its predecessor may stay in the graph
as a ghost until its DDS lease runs out, ~20 s) or an impostor. It is a *candidate*: its
samples are not used while a trusted publisher of the topic is still sending (it is then
reported as an intrusion); once the trusted ones have been silent for ``takeover`` s, the
candidate's first sample makes it the trusted publisher. A sample from a GID the graph does
not know yet triggers an immediate refresh of that topic before it is judged (a publisher
is in the graph before its samples can arrive). Graph queries cost ~50–90 µs each here, so
:meth:`poll` refreshes one topic at a time, spread over the loop's idle time.

What this does not do: authenticate. A process that takes the expected node name *before*
the run starts is indistinguishable from the real one; see docs/security.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from .rcl_io import gid_text

__all__ = ["Intrusion", "SourceGuard"]

#: The node name rmw reports for an endpoint whose node it has not learned yet.
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


@dataclass(frozen=True)
class Intrusion:
    """An unexpected publisher on a watched topic."""

    topic: str          # relative topic name, e.g. link/node1/force_in
    link: int           # index of the link the topic belongs to (-1: none)
    node: str           # node name the publisher's node reports
    namespace: str
    gid: str            # hex
    time: float         # monotonic s when it was first seen

    def describe(self) -> str:
        who = f"{self.namespace.rstrip('/')}/{self.node}" if self.node else "an unnamed node"
        return f"unexpected publisher {who} (gid {self.gid[:12]}…) on {self.topic}"


@dataclass
class _Topic:
    name: str                     # relative
    full: str                     # resolved
    link: int
    expected: frozenset           # {(namespace, node_name)}
    trusted: set = field(default_factory=set)     # GIDs (bytes)
    intruders: set = field(default_factory=set)   # GIDs (bytes)
    candidates: dict = field(default_factory=dict)   # GID -> endpoint info
    unresolved: set = field(default_factory=set)     # GIDs whose node is not known yet
    last_sample: float = -1e300                    # monotonic s of the last trusted sample
    last_refresh: float = -1.0


class SourceGuard:
    """Watch the publishers of some topics; trust the expected ones, report the others.

    Parameters
    ----------
    node : rclpy.node.Node
    topics : iterable of (relative topic, link index, expected publishers)
        Expected publishers as ``(namespace, node_name)``; an empty namespace means the
        node's own.
    on_intrusion : callable, optional
        Called once per new :class:`Intrusion`.
    period : float
        Every topic is refreshed at least this often by :meth:`poll`, s.
    takeover : float
        A newcomer under an expected name replaces the trusted publisher once that one has
        sent nothing for this long, s.
    """

    def __init__(self, node, topics: Iterable[tuple[str, int, Iterable[tuple[str, str]]]],
                 on_intrusion: Callable[[Intrusion], None] | None = None,
                 period: float = 0.5, takeover: float = 0.5) -> None:
        self.takeover = float(takeover)
        self.node = node
        own_ns = node.get_namespace()
        self.topics: list[_Topic] = []
        self.by_name: dict[str, _Topic] = {}
        for name, link, expected in topics:
            exp = frozenset((ns or own_ns, n) for ns, n in expected)
            t = _Topic(name, node.resolve_topic_name(name), link, exp)
            self.topics.append(t)
            self.by_name[name] = t
        self.on_intrusion = on_intrusion
        self.intrusions: list[Intrusion] = []
        self.period = float(period)
        #: samples dropped because their publisher's node was not known yet
        self.unverified = 0
        self._next = 0
        self._pinned = False

    # ------------------------------------------------------------------ graph
    def refresh(self, topic: _Topic, now: float | None = None) -> None:
        """Read the topic's publishers from the graph and classify them."""
        now = time.monotonic() if now is None else now
        topic.last_refresh = now
        try:
            infos = self.node.get_publishers_info_by_topic(topic.full)
        except Exception:  # noqa: BLE001 - a graph query that fails is retried next time
            return
        present = {bytes(info.endpoint_gid): info for info in infos}
        topic.trusted &= present.keys()       # publishers that left are trusted no more
        for gid in [g for g in topic.candidates if g not in present]:
            del topic.candidates[gid]
        topic.unresolved = set()
        for gid, info in present.items():
            if gid in topic.trusted or gid in topic.intruders or gid in topic.candidates:
                continue
            if info.node_name == _UNKNOWN_NODE:
                # the graph knows the endpoint but not yet its node (discovery in
                # progress): judged at a later refresh, its samples wait until then
                topic.unresolved.add(gid)
                continue
            if (info.node_namespace, info.node_name) not in topic.expected:
                self._intrusion(topic, gid, info, now)
            elif not self._pinned:
                topic.trusted.add(gid)
            elif topic.trusted and now - topic.last_sample < self.takeover:
                self._intrusion(topic, gid, info, now)   # a second one, the first is active
            else:
                topic.candidates[gid] = info

    def _intrusion(self, topic: _Topic, gid: bytes, info, now: float) -> None:
        topic.candidates.pop(gid, None)
        topic.intruders.add(gid)
        event = Intrusion(topic.name, topic.link, info.node_name, info.node_namespace,
                          gid_text(gid), now)
        self.intrusions.append(event)
        if self.on_intrusion is not None:
            self.on_intrusion(event)

    def refresh_all(self) -> None:
        now = time.monotonic()
        for t in self.topics:
            self.refresh(t, now)

    def pin(self) -> None:
        """Trust the expected publishers present now (call at the start of the run)."""
        self._pinned = False
        self.refresh_all()
        self._pinned = True

    def poll(self, now: float) -> None:
        """Refresh the next topic if it is due (call from the loop's idle time)."""
        if not self.topics:
            return
        t = self.topics[self._next]
        if now - t.last_refresh >= self.period / len(self.topics):
            self._next = (self._next + 1) % len(self.topics)
            if now - t.last_refresh >= self.period:
                self.refresh(t, now)

    # ---------------------------------------------------------------- samples
    def accept(self, topic: str, gid: bytes | None, received_ns: int = 0) -> bool:
        """Whether a sample published by ``gid`` on ``topic`` may be used.

        ``gid`` None (publisher unknown: the rclpy fallback) is accepted. ``received_ns``
        (system clock, ns) is when DDS received the sample, if known: a trusted publisher
        counts as active from then, not from when a descheduled reader took the sample —
        a backlog of a killed publisher's samples must not make it look alive when its
        restarted successor appears.
        """
        if gid is None:
            return True
        t = self.by_name[topic]
        now = time.monotonic()
        seen = now if received_ns <= 0 else \
            min(now, now - (time.time_ns() - received_ns) * 1e-9)
        if gid in t.trusted:
            t.last_sample = max(t.last_sample, seen)
            return True
        if gid in t.intruders:
            return False
        if gid in t.unresolved and now - t.last_refresh < 0.002:
            self.unverified += 1
            return False
        if gid not in t.candidates:
            # a publisher the graph did not show at the last look (each new GID costs one
            # graph query; known intruders and candidates cost none)
            self.refresh(t, now)
            if gid in t.trusted:
                t.last_sample = max(t.last_sample, seen)
                return True
        info = t.candidates.get(gid)
        if info is None:
            if gid not in t.intruders:
                # its node not known yet, or the endpoint not in the graph yet (the sample
                # came before its discovery data): judged at a later sample
                self.unverified += 1
            return False
        if t.trusted and now - t.last_sample < self.takeover:
            self._intrusion(t, gid, info, now)   # the trusted publisher is still sending
            return False
        # the trusted publisher went silent (killed and restarted): the newcomer takes over
        del t.candidates[gid]
        t.trusted = {gid}
        t.last_sample = seen
        return True

    def refusal(self, topic: str, gid: bytes | None, received_ns: int = 0) -> str | None:
        """:meth:`accept`, for the node loops: None when the sample may be used, otherwise
        who sent it, for the log line.

        A sample whose publisher the graph does not know yet (discovery in progress, e.g.
        right after a restart) is no intrusion; it is dropped all the same.
        """
        before = self.unverified
        if self.accept(topic, gid, received_ns):
            return None
        if self.unverified > before:
            return "a publisher not yet in the graph (discovery in progress)"
        return "an unexpected publisher"

    # ---------------------------------------------------------------- reports
    def intruders_per_link(self, links: int) -> list[int]:
        """Unexpected publishers seen so far on each link's topics."""
        out = [0] * links
        for t in self.topics:
            if 0 <= t.link < links:
                out[t.link] += len(t.intruders)
        return out

    def report(self) -> list[dict]:
        """Every intrusion as a JSON-ready dict."""
        return [{"topic": i.topic, "link": i.link, "node": i.node, "namespace": i.namespace,
                 "gid": i.gid} for i in self.intrusions]
