"""A network recording as arrays, in a few lines (no rclpy import).

A small view for the tests, the benchmarks and the runners' checks; the full
analysis (time base, recomputation, invariants) is ``tcopc_analyze``. It reads
the bag with the one reader (:func:`~.reader.read_bag`), decodes ``run/info``,
stacks the steps of every ``hub/state`` message (one step, or a batch of them as
rows) into one array split into fields (:func:`tcopc_ros.wire.topics.decode_state`)
and every ``relay/log`` row (the columns ``run/info`` lists).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import topics as T
from ..cdr_bulk import decode_each_f64, decode_json_string, stack_rows
from .reader import read_bag

__all__ = ["RecordingArrays", "read_recording"]


@dataclass
class RecordingArrays:
    """What :func:`read_recording` returns.

    Attributes
    ----------
    info : dict
        ``run/info`` (the last one).
    state : dict
        ``hub/state`` field → (N, size) array, sorted by step.
    relay : ndarray, shape (R, len(run/info relay_log_fields))
        Every ``relay/log`` row, in recording order.
    counts : dict
        Topic as recorded (``/tcopc/link/node1/cmd_out``) → message count.
    links : dict
        Relative link topic → list of ``(timestamp_ns, values)`` (with ``with_links``).
    """

    info: dict
    state: dict
    relay: np.ndarray
    counts: dict = field(default_factory=dict)
    links: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(self.state["step"].shape[0]) if self.state else 0


def read_recording(bag: str | Path, with_links: bool = False) -> RecordingArrays:
    """Read a bag's ``run/info``, ``hub/state`` and ``relay/log`` (and its link topics)."""
    raw = read_bag(bag, recover=False)
    topics = raw.topics
    info = decode_json_string(topics[T.RUN_INFO].payload(-1)) if T.RUN_INFO in topics else {}
    state: dict = {}
    if T.HUB_STATE in topics and info:
        m, dof = len(info["node_names"]), int(info["dof"])
        # the run's own layout (run/info; tdpn/wave runs have the port fields)
        fields = info.get("state_fields") or T.state_fields(m, dof)
        size = sum(int(s) for _, s in fields)
        stack = stack_rows(topics[T.HUB_STATE].payloads, size)[0]
        state = T.decode_state(stack[np.argsort(stack[:, 0], kind="stable")], m, dof, fields)
    ncols = len(info.get("relay_log_fields") or T.RELAY_LOG_FIELDS)
    relay = stack_rows(topics[T.RELAY_LOG].payloads, ncols)[0] if T.RELAY_LOG in topics \
        else np.zeros((0, ncols))
    links = {}
    if with_links:
        for rel, td in topics.items():
            if rel.startswith("link/"):
                values = decode_each_f64(td.payloads)[0]
                links[rel] = list(zip(td.stamps.tolist(), values))
    return RecordingArrays(info=info, state=state, relay=relay,
                           counts={td.topic: td.count for td in topics.values()}, links=links)
