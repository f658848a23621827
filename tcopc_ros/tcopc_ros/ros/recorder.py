"""ROS 2 node ``recorder``: raw subscriptions → a rosbag2 bag (MCAP by default) via ``rosbags``.

It subscribes with ``raw=True`` (the CDR bytes as received) to every topic of
the run (:func:`tcopc_ros.ros.topics.network_topics`) and writes them with
``rosbags.rosbag2.Writer`` (format version 9, the ROS 2 Jazzy type store for
message definitions and type hashes, the QoS each topic is published with).
The timestamp of a message is its reception time (ns since the epoch).

On SIGINT/SIGTERM it drains what is still queued, then closes the bag (which
writes the MCAP summary and ``metadata.yaml``) and exits 0.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray, String

from ..errors import ConfigError
from . import topics as T
from ._rosutil import Params, diag_array, diag_status, qos, run_node, write_summary

__all__ = ["main", "bag_qos"]

_ROS_TYPES = {T.FLOAT64_MULTI_ARRAY: Float64MultiArray, T.STRING: String,
              T.DIAGNOSTIC_ARRAY: DiagnosticArray}


def _qos_kind(topic: str) -> str:
    if topic == T.RUN_INFO:
        return "latched"
    if topic == T.DIAGNOSTICS:
        return "diagnostics"
    if topic in (T.HUB_STATE, T.RELAY_LOG):
        return "analysis"
    return "stream"


def bag_qos(kind: str) -> Qos:
    """The offered QoS of a topic kind, as rosbags stores it in the bag metadata."""
    spec = T.QOS[kind]
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, spec.depth,
               QosReliability.RELIABLE if spec.reliability == "reliable"
               else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if spec.durability == "transient_local"
               else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def _body(node, stop) -> int:
    log = node.get_logger()
    P = Params(node)
    names = P.get("node_names", [], "Link names (their cmd/force topics are recorded)",
                  kind="string_array")
    bag_path = P.get("bag_path", "bag", "Bag folder to create (must not exist)")
    record_links = P.get("record_links", True, "Record the cmd/force topics of every link")
    storage = P.get("storage", "mcap", "rosbag2 storage", choices=("mcap", "sqlite3"))
    extra = P.get("extra_topics", [], "More topics as 'name:pkg/msg/Type' (Float64MultiArray, "
                  "String or DiagnosticArray)", kind="string_array")
    summary_file = P.get("summary_file", "", "Write a JSON summary here at exit")
    diag_period = P.get("diagnostics_period", 1.0, "Diagnostics period, s", lower=0.01)
    poll = P.get("poll_period", 0.005, "Take queued messages this often, s (subscription "
                 "queues hold 5000 messages per topic)", lower=0.0001, upper=1.0)
    topics = T.network_topics(names, links=record_links)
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

    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap"
                    else StoragePlugin.SQLITE3)
    writer.open()
    subs, conns = [], []
    for topic, typ in topics:
        full = node.resolve_topic_name(topic)
        kind = _qos_kind(topic)
        conns.append(writer.add_connection(full, typ, typestore=typestore,
                                           offered_qos_profiles=[bag_qos(kind)]))
        sub_q = qos(kind)
        if kind in ("stream", "analysis", "diagnostics"):
            sub_q.depth = 5000
        subs.append(node.create_subscription(_ROS_TYPES[typ], topic, lambda _m: None, sub_q,
                                             raw=True))
    writer.set_custom_data("tcopc_ros.recorder", "1")
    counts = [0] * len(subs)
    log.info(f"recording {len(subs)} topics into {path} ({storage})")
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

    try:
        while not stop:
            time.sleep(poll)
            drain()
            now = time.monotonic()
            if now >= diag_next:
                diag_next = now + diag_period
                pub_diag.publish(diag_array(node, [diag_status(
                    "tcopc: recorder", hw, 0, "recording",
                    {"messages": sum(counts), "bag": str(path)})]))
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
                                 "messages": sum(counts), "per_topic": per_topic})
    log.info(f"bag closed: {sum(counts)} messages in {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("recorder", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
