"""A run's bag from arrays: the topics, types, layouts and QoS of a network recording.

:func:`write_bag` writes ``run/info``, ``hub/state`` (the steps in batches of
``run/info``'s ``state_batch`` rows, as the hub node publishes them), ``relay/log``
(the rows in batches, as the relay publishes them), ``relay/info`` and the link
topics as a real rosbag2 bag through :class:`~.writer.BagWriter` (the recorder's
writer), each message stamped as the recorder would stamp it: at the time it was
published (s since the run start) plus a recorder latency.
The offline simulator's ``--bag`` and the synthetic bags of the tests both write
through it, so every reader sees the same bag a network run leaves.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import topics as T
from ..cdr import encode_f64, encode_rows
from ..cdr_bulk import encode_string
from .writer import full_topic, qos_kind, typestore, write_messages

__all__ = ["write_bag"]


def write_bag(path: str | Path, info: dict, states: np.ndarray, *,
              relay_rows: np.ndarray | None = None,
              links: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
              storage: str = "mcap", namespace: str = "/tcopc",
              recorder_latency: float = 1e-4, relay_period: float = 0.05,
              raw_messages: dict[str, list[tuple[float, bytes]]] | None = None,
              skip_topics: tuple[str, ...] = (),
              relay_info: list[tuple[float, dict]] | None = None,
              custom_data: dict[str, str] | None = None,
              diagnostics: list[tuple[float, list[dict]]] | None = None) -> Path:
    """Write a network-run bag.

    Parameters
    ----------
    path : path
        Bag folder to create (must not exist).
    info : dict
        ``run/info`` content (:func:`tcopc_ros.wire.run_info.hub_run_info`).
    states : ndarray, shape (N, state_size)
        ``hub/state`` rows, one per step, published ``info["state_batch"]`` rows per
        message (default 1); a message is recorded at its last row's ``wall_time`` +
        ``recorder_latency``.
    relay_rows : ndarray, shape (R, 7 + dof) or (R, 7), optional
        ``relay/log`` rows, published in batches: the rows released in each
        ``relay_period`` (s), as the relay does. Rows without the value columns (an
        older recording) set ``run/info``'s ``relay_log_fields`` to the seven columns.
    links : dict, optional
        Relative link topic → ``(t, values)`` (s since the start, (K, dof)).
    storage : str
        ``"mcap"`` or ``"sqlite3"``.
    raw_messages : dict, optional
        Relative topic → ``[(t, cdr bytes), ...]`` written as Float64MultiArray
        as they are (malformed payloads for tests).
    skip_topics : tuple of str
        Relative topics to leave out (a bag with a missing topic).
    relay_info : list of (float, dict), optional
        ``relay/info`` messages (JSON ``std_msgs/String``): recorder time (s since
        the start) and content, one per relay start.
    custom_data : dict, optional
        ``metadata.yaml`` custom data (e.g. ``{"tcopc_ros.recovered": "1"}``, what
        ``bagrecover`` writes).
    diagnostics : list of (float, list of dict), optional
        ``/diagnostics`` messages: recorder time (s since the start) and the statuses
        (``name``, ``hardware_id``, ``level``, ``message``, ``values``: key → text), as
        the nodes publish them.
    """
    dof = int(info["dof"])
    if relay_rows is not None and len(relay_rows) and \
            relay_rows.shape[1] != len(info.get("relay_log_fields", ())):
        info = {**info, "relay_log_fields": list(T.relay_log_fields(dof))[:relay_rows.shape[1]]}
    t0_ns = int(round(float(info["t0_epoch"]) * 1e9))
    lat = int(round(recorder_latency * 1e9))

    def stamp(t: float) -> int:
        return t0_ns + int(round(t * 1e9)) + lat

    items: list[tuple[int, int, bytes]] = []   # (stamp, connection index, data)
    topics: list[tuple[str, str]] = []

    def add_topic(rel: str, msgtype: str) -> int:
        topics.append((rel, msgtype))
        return len(topics) - 1

    if T.RUN_INFO not in skip_topics:
        c = add_topic(T.RUN_INFO, T.STRING)
        items.append((stamp(0.0) - lat, c, encode_string(json.dumps(info))))
    if T.HUB_STATE not in skip_topics:
        c = add_topic(T.HUB_STATE, T.FLOAT64_MULTI_ARRAY)
        wall = T.state_slices(len(info["node_names"]), dof)["wall_time"].start
        batch = max(1, int(info.get("state_batch") or 1))
        for start in range(0, len(states), batch):
            rows = np.asarray(states[start:start + batch], dtype=float)
            items.append((stamp(float(rows[-1, wall])), c, encode_rows(rows)))
    if relay_rows is not None and len(relay_rows) and T.RELAY_LOG not in skip_topics:
        c = add_topic(T.RELAY_LOG, T.FLOAT64_MULTI_ARRAY)
        # Rows are logged when released, or (dropped by an injected fault, t_release NaN)
        # when received.
        when = np.where(np.isfinite(relay_rows[:, 5]), relay_rows[:, 5], relay_rows[:, 3])
        order = np.argsort(when, kind="stable")
        rows, when = relay_rows[order], when[order]
        window = np.floor(when / relay_period).astype(np.int64)
        cuts = np.nonzero(np.diff(window))[0] + 1
        for batch, t_batch in zip(np.split(rows, cuts), np.split(when, cuts)):
            items.append((stamp(float(t_batch.max())), c, encode_rows(batch)))
    if relay_info and T.RELAY_INFO not in skip_topics:
        c = add_topic(T.RELAY_INFO, T.STRING)
        items.extend((stamp(float(t)), c, encode_string(json.dumps(content)))
                     for t, content in relay_info)
    for rel, (t, values) in (links or {}).items():
        if rel in skip_topics:
            continue
        c = add_topic(rel, T.FLOAT64_MULTI_ARRAY)
        items.extend((stamp(float(tk)), c, encode_f64(v)) for tk, v in zip(t, values))
    if diagnostics and T.DIAGNOSTICS not in skip_topics:
        c = add_topic(T.DIAGNOSTICS, T.DIAGNOSTIC_ARRAY)
        items.extend((stamp(float(t)), c, _diagnostics_cdr(statuses))
                     for t, statuses in diagnostics)
    for rel, msgs in (raw_messages or {}).items():
        c = next((i for i, (name, _) in enumerate(topics) if name == rel), None)
        if c is None:
            c = add_topic(rel, T.FLOAT64_MULTI_ARRAY)
        items.extend((stamp(tk), c, data) for tk, data in msgs)
    items.sort(key=lambda it: it[0])
    return write_messages(path, [(full_topic(namespace, rel), msgtype, qos_kind(rel))
                                 for rel, msgtype in topics], items,
                          storage=storage, custom_data=custom_data)


def _diagnostics_cdr(statuses: list[dict]) -> bytes:
    """A ``diagnostic_msgs/DiagnosticArray`` of ``statuses``, serialized as the nodes do."""
    store = typestore()
    types = store.types
    arr = types["diagnostic_msgs/msg/DiagnosticArray"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        status=[types["diagnostic_msgs/msg/DiagnosticStatus"](
            level=int(st.get("level", 0)), name=st["name"], message=st.get("message", ""),
            hardware_id=st.get("hardware_id", ""),
            values=[types["diagnostic_msgs/msg/KeyValue"](key=str(k), value=str(v))
                    for k, v in st.get("values", {}).items()]) for st in statuses])
    return bytes(store.serialize_cdr(arr, T.DIAGNOSTIC_ARRAY))
