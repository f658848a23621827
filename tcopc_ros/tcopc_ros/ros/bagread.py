"""Read a network recording back into arrays (rosbags; no rclpy import).

A small reader for tests, the benchmark and the runners' summaries; the full
analysis tool is ``tcopc_analyze``. It decodes ``run/info``, stacks every
``hub/state`` message into one array (split into fields with
:func:`tcopc_ros.wire.topics.decode_state`) and every ``relay/log`` row.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from ..wire import topics as T
from ..wire.cdr import decode_f64

__all__ = ["Recording", "read_recording"]


@dataclass
class Recording:
    info: dict
    state: dict                      # field -> (N, size) arrays, sorted by step
    relay: np.ndarray                # (R, len(run/info relay_log_fields))
    counts: dict = field(default_factory=dict)   # topic -> message count
    links: dict = field(default_factory=dict)    # topic -> list of (timestamp_ns, data)

    @property
    def steps(self) -> int:
        return int(self.state["step"].shape[0]) if self.state else 0


def read_recording(bag: str | Path, with_links: bool = False) -> Recording:
    bag = Path(bag)
    info: dict = {}
    states: list[np.ndarray] = []
    rows: list[np.ndarray] = []
    counts: dict[str, int] = {}
    links: dict[str, list] = {}
    with Reader(bag) as reader:
        ns = ""
        for conn in reader.connections:
            if conn.topic.endswith("/" + T.RUN_INFO):
                ns = conn.topic[: -len(T.RUN_INFO) - 1]
        for conn, stamp, data in reader.messages():
            topic = conn.topic
            counts[topic] = counts.get(topic, 0) + 1
            rel = topic[len(ns) + 1:] if ns and topic.startswith(ns + "/") else topic
            if rel == T.RUN_INFO:
                # std_msgs/String CDR: header, uint32 length, bytes (NUL-terminated)
                n = int.from_bytes(data[4:8], "little")
                info = json.loads(bytes(data[8:8 + n - 1]).decode("utf-8"))
            elif rel == T.HUB_STATE:
                states.append(decode_f64(data))
            elif rel == T.RELAY_LOG:
                rows.append(decode_f64(data))
            elif with_links and rel.startswith("link/"):
                links.setdefault(rel, []).append((stamp, decode_f64(data)))
    state: dict = {}
    ncols = len(info.get("relay_log_fields") or T.RELAY_LOG_FIELDS)
    if states and info:
        # a hub/state message holds one step, or several as rows
        m, dof = len(info["node_names"]), int(info["dof"])
        size = T.state_size(m, dof)
        stack = np.vstack([s.reshape(-1, size) for s in states if s.size % size == 0])
        stack = stack[np.argsort(stack[:, 0], kind="stable")]
        state = T.decode_state(stack, m, dof)
    relay = np.vstack([r.reshape(-1, ncols) for r in rows]) if rows else np.zeros((0, ncols))
    return Recording(info=info, state=state, relay=relay, counts=counts, links=links)
