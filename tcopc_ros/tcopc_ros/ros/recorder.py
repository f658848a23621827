"""ROS 2 node ``recorder``: raw subscriptions → a rosbag2 bag (MCAP by default) via ``rosbags``.

It subscribes with ``raw=True`` (the CDR bytes as received) to every topic of
the run (:func:`tcopc_ros.wire.bag.writer.recorded_topics`) and writes them with
the bag layer's :class:`~tcopc_ros.wire.bag.writer.BagWriter` (rosbags ``Writer``,
format version 9, the ROS 2 Jazzy type store for message definitions and type
hashes, the QoS each topic is published with).
The timestamp of a message is its reception time (ns since the epoch).

On SIGINT/SIGTERM it drains what is still queued, then closes the bag (which
writes the MCAP summary and ``metadata.yaml``) and exits 0: nothing is lost.

Durability against SIGKILL (MCAP storage): rosbags' writer keeps the current
chunk in memory until it exceeds 1 MiB, and writes the summary, footer and
``metadata.yaml`` only at close. The recorder therefore closes the pending
chunk and flushes the file every ``flush_period`` s (default 0.25 s; the first
chunk, with the schemas and channels, right after start-up). A recorder killed
with SIGKILL leaves an MCAP file of complete chunks (plus possibly one torn
record) without footer and no ``metadata.yaml``: at most the last
``flush_period + poll_period`` s of data are lost, and
:func:`tcopc_ros.wire.bag.recover.recover_bag` rebuilds a readable bag from it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, String

from ..errors import ConfigError
from ..wire import topics as T
from ..wire.bag.writer import BagWriter, qos_kind, recorded_topics
from .diagnostics import cpu_s, diag_array, diag_status, write_summary
from .lifecycle import run_node
from .parameters import Params
from .qos import qos
from .scheduling import enter_realtime

__all__ = ["main"]

_ROS_TYPES = {T.FLOAT64_MULTI_ARRAY: Float64MultiArray, T.STRING: String,
              T.DIAGNOSTIC_ARRAY: DiagnosticArray}


def _reader_kind(kind: str) -> str:
    """The QoS kind the recorder subscribes with: control streams as our nodes read them."""
    return "stream_reader" if kind == "stream" else kind


def _body(node, stop) -> int:
    log = node.get_logger()
    P = Params(node)
    names = P.get("node_names", [], "Link names (their cmd/force topics are recorded)",
                  kind="string_array")
    bag_path = P.get("bag_path", "bag", "Bag folder to create (must not exist)")
    record_links = P.get("record_links", False, "Also record the cmd/force topics of every link "
                         "(relay/log holds every sample's values without them)")
    storage = P.get("storage", "mcap", "rosbag2 storage", choices=("mcap", "sqlite3"))
    extra = P.get("extra_topics", [], "More topics as 'name:pkg/msg/Type' (Float64MultiArray, "
                  "String or DiagnosticArray)", kind="string_array")
    summary_file = P.get("summary_file", "", "Write a JSON summary here at exit")
    diag_period = P.get("diagnostics_period", 1.0, "Diagnostics period, s", lower=0.01)
    poll = P.get("poll_period", 0.005, "Take queued messages this often, s (subscription "
                 "queues hold 20000 messages per topic)", lower=0.0001, upper=1.0)
    flush_period = P.get("flush_period", 0.25, "Write the pending MCAP chunk to the file at least "
                         "this often, s: after a SIGKILL at most this much data is lost "
                         "(0: only when rosbags' 1 MiB chunk is full)", lower=0.0, upper=3600.0)
    with_relay = P.get("with_relay", True, "Announce run/ready only once relay/log is matched "
                       "too (false: a network without a relay)")
    fanout = P.get("command_fanout", False, "With record_links: the hub publishes its commands "
                   "once on hub/cmd_out (command fan-out), record that instead of every link's "
                   "cmd_out")
    topics = recorded_topics(names, links=record_links, fanout=fanout)
    for item in extra:
        topic, _, typ = item.partition(":")
        if not topic or typ not in _ROS_TYPES:
            raise ConfigError("parameter extra_topics", "entries 'topic:" + "|".join(_ROS_TYPES)
                              + "'", item)
        topics.append((topic, typ))
    path = Path(bag_path)
    if path.exists():
        raise ConfigError("parameter bag_path", "a bag folder that does not exist yet", bag_path)
    if not path.parent.is_dir():
        raise ConfigError("parameter bag_path", "a path in an existing folder", bag_path)

    try:
        writer = BagWriter(path, storage)
    except OSError as exc:
        raise ConfigError("parameter bag_path", "a bag folder that can be created",
                          f"{bag_path} ({exc.strerror or exc})") from None
    subs, conns = [], []
    for topic, typ in topics:
        full = node.resolve_topic_name(topic)
        kind = qos_kind(topic)
        conns.append(writer.add_topic(full, typ, kind))
        sub_q = qos(_reader_kind(kind))
        if kind in ("stream", "analysis", "diagnostics"):
            sub_q.depth = 20000   # 20 s at 1 kHz: a starved recorder catches up
        subs.append(node.create_subscription(_ROS_TYPES[typ], topic, lambda _m: None, sub_q,
                                             raw=True))
    writer.set_custom_data("tcopc_ros.recorder", "1")
    flusher = writer.flusher
    if storage == "mcap" and flush_period > 0:
        if flusher.available:
            flusher.flush(force=True)   # schemas and channels on disk before any message
        else:
            log.warning("this rosbags version does not expose its MCAP chunks: no periodic "
                        "flush (a SIGKILL loses the unwritten chunk, up to 1 MiB)")
    counts = [0] * len(subs)
    log.info(f"recording {len(subs)} topics into {path} ({storage})")
    # run/ready once this side of the hub's streams is matched: a hub waiting for its
    # recorder(s) then starts only when they receive (the hub seeing our reader does not
    # mean we have seen its writer yet; a best-effort reader drops an unknown writer's data)
    pub_ready = node.create_publisher(String, T.READY, qos("ready"))
    announce_on = [subs[i] for i, (t, _) in enumerate(topics)
                   if t in (T.HUB_STATE, T.RUN_INFO) or (t == T.RELAY_LOG and with_relay)]
    ready = False
    diag_next = time.monotonic() + diag_period
    pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
    hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
    write = writer.write

    def drain() -> int:
        got = 0
        for i, sub in enumerate(subs):
            handle, mtype, conn = sub.handle, sub.msg_type, conns[i]
            while True:
                res = handle.take_message(mtype, True)
                if res is None:
                    break
                stamp = res[1].get("received_timestamp") or time.time_ns()
                write(conn, int(stamp), res[0])
                counts[i] += 1
                got += 1
        return got

    flush_next = time.monotonic() + flush_period
    cpu_at_ready = cpu_s()
    enter_realtime(node)   # the runners give the recorder the lowest real-time priority
    try:
        while not stop:
            time.sleep(poll)
            drain()
            now = time.monotonic()
            if not ready and all(s.get_publisher_count() >= 1 for s in announce_on):
                ready = True
                pub_ready.publish(String(data=json.dumps({"role": "recorder", "node": hw})))
                log.info("run/ready: the writers of hub/state, run/info"
                         + (" and relay/log" if with_relay else "") + " matched")
            if flush_period > 0 and now >= flush_next:
                flush_next = now + flush_period
                flusher.flush()
            if now >= diag_next:
                diag_next = now + diag_period
                pub_diag.publish(diag_array(node, [diag_status(
                    "tcopc: recorder", hw, 0, "recording",
                    {"messages": sum(counts), "bag": str(path),
                     "chunks_flushed": flusher.flushes})]))
        # drain until quiet: everything the publishers already sent is taken
        quiet_until = time.monotonic() + 0.3
        while time.monotonic() < quiet_until:
            time.sleep(0.02)
            if drain():
                quiet_until = time.monotonic() + 0.3
    finally:
        writer.close()
    per_topic = {node.resolve_topic_name(t): c for (t, _), c in zip(topics, counts)}
    write_summary(summary_file, {"node": "recorder", "status": "closed", "bag": str(path),
                                 "messages": sum(counts), "per_topic": per_topic,
                                 "flush_period": flush_period,
                                 "chunks_flushed": flusher.flushes,
                                 "cpu_at_ready_s": cpu_at_ready})
    log.info(f"bag closed: {sum(counts)} messages in {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("recorder", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
