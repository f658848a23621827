"""``tcopc_monitor``: a live, read-only view of a running TCoPC network.

    tcopc_monitor [--namespace NS] [--domain N] [--once] [--json] [--wait S]
                  [--refresh HZ] [--connect-timeout S]
                  [--foxglove [PORT]] [--foxglove-host ADDRESS] [--foxglove-linger S]
                  [--foxglove-hold S]

It attaches to a network that is already running — started by the runners, or one
with nodes of its own — and shows, a few times a second: the observed energy and its
minimum, α and the dissipated share of every link (next to the share Q prescribes), the
hub's rate and tick period p99, each link's delay and what the relay dropped, rejected
samples, intrusions when the nodes report them, every node's diagnostic status and the
run's status. It exits with the run: when the hub reports ``completed``, ``diverged``
or ``stopped``, or leaves the graph.

Read-only: it creates subscriptions only (``hub/state`` best effort, so a slow monitor
never holds the hub up), no publisher, no parameter services, no ``/rosout``; it never
publishes on the run's topics. Its data: ``run/info`` (the layouts of ``hub/state`` and
``relay/log``, read from its ``state_fields`` and ``relay_log_fields``: a message may
carry several rows), ``hub/state``, ``relay/log``, ``/diagnostics`` and the ROS graph
(publishers of the link topics).

``--foxglove [PORT]`` also serves the run live over the Foxglove WebSocket protocol
(:mod:`.foxglove_live`; 127.0.0.1:8765 by default, read-only), on the channels of
``tcopc_analyze --export foxglove`` (:mod:`tcopc_ros.wire.viewer`); for it the monitor
also subscribes to the followers' ``follower_state``.

:class:`RunView` holds what was received and computes the snapshot (no rclpy);
:class:`Tap` is the rclpy side; :func:`render` draws a snapshot as text.

Exit status: 0 the run ended with a final hub status (or ``--once`` printed its
snapshot); 1 no run found within ``--connect-timeout``, or the hub left the graph
without a final status; 2 bad arguments; 130 interrupted.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from collections import deque
from typing import Any

import numpy as np

from ..console import OneLineParser, int_range, positive_float
from ..wire import topics as T
from ..wire.cdr import DecodeError, decode_f64

__all__ = ["RunView", "Tap", "render", "json_safe", "main", "build_parser", "FINAL_STATUSES"]

PROG = "tcopc_monitor"
#: Statuses the hub reports when it stops.
FINAL_STATUSES = T.FINAL_HUB_STATUSES
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
EXIT_OK, EXIT_NO_RUN, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: Default port of ``--foxglove`` (Foxglove's own default for WebSocket connections).
DEFAULT_FOXGLOVE_PORT = 8765
#: Relay/log columns the monitor reads (names of ``run/info``'s ``relay_log_fields``).
_RELAY_COLUMNS = ("link", "direction", "t_send", "target_delay", "t_release", "status")
_DIRECTIONS = ("forward", "backward")


def parse_value(text: str) -> Any:
    """A diagnostics value (text): JSON (numbers, lists) when it parses, else the text."""
    try:
        return json.loads(text)
    except ValueError:
        try:
            return float(text)   # nan, inf
        except ValueError:
            return text


def _finite(x: Any) -> float | None:
    try:
        value = float(x)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _weights(q: Any, m: int) -> list[float] | None:
    """The dissipation shares Q prescribes, ``Q⁻¹1 / 1ᵀQ⁻¹1`` (None if Q is unusable)."""
    try:
        arr = np.asarray(q, dtype=float)
        mat = arr.reshape(m, m) if arr.size == m * m else np.diag(arr.reshape(m))
        w = np.linalg.solve(mat, np.ones(m))
        return (w / w.sum()).tolist()
    except (ValueError, TypeError, np.linalg.LinAlgError):
        return None


class RunView:
    """What the monitor received from one run, and the snapshot made of it (no rclpy).

    Parameters
    ----------
    namespace : str
        The run's namespace (``/tcopc``): diagnostics of other namespaces are ignored.
    window : float
        Rates, period percentiles, freshness and delays are over the last ``window``
        seconds of the run (the hub's own wall clock), s.
    """

    def __init__(self, namespace: str, window: float = 2.0) -> None:
        self.ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        self.window = window
        self.info: dict | None = None
        self.nodes: dict[str, dict] = {}
        self.hub: dict[str, Any] = {}
        self.counts = {T.RUN_INFO: 0, T.HUB_STATE: 0, T.RELAY_LOG: 0, T.DIAGNOSTICS: 0,
                       "malformed": 0}
        self.publishers: dict[str, list[str]] = {}
        self.hub_gone = False
        #: objects that get what is received, as it is received (``tcopc_monitor
        #: --foxglove``: :class:`~tcopc_ros.ros.foxglove_live.LiveViewer`)
        self.listeners: list[Any] = []
        self._reset_run()

    def _reset_run(self) -> None:
        self._state: dict[str, slice] = {}
        self._row_size = 0
        self.last_row: dict[str, np.ndarray] | None = None
        self.min_energy_seen = math.inf
        self.rows_seen = 0
        #: the first step the monitor saw (it may attach to a run that is under way)
        self.first_step_seen: int | None = None
        self._ticks: deque = deque()        # (step, wall_time, fresh (M,))
        self._relay: deque = deque()        # (t_release or t_send, link, dir, delay, target)
        self.relay_totals: dict[tuple[int, int], dict[str, int]] = {}
        self._relay_cols: dict[str, int] = {}
        self._relay_ncols = len(T.RELAY_LOG_FIELDS)

    # ------------------------------------------------------------------ inputs
    @property
    def names(self) -> list[str]:
        return list((self.info or {}).get("node_names") or [])

    def on_info(self, info: dict) -> None:
        """``run/info`` of the run: node names and the ``hub/state``/``relay/log`` layouts."""
        if not isinstance(info, dict):
            return
        if self.info is not None and info.get("t0_epoch") != self.info.get("t0_epoch"):
            self._reset_run()            # a new run in the same namespace
        self.info = info
        self.counts[T.RUN_INFO] += 1
        m, dof = len(self.names), int(info.get("dof") or 1)
        fields = info.get("state_fields") or T.state_fields(m, dof)
        offset = 0
        self._state = {}
        for name, size in fields:
            self._state[str(name)] = slice(offset, offset + int(size))
            offset += int(size)
        self._row_size = offset
        cols = list(info.get("relay_log_fields") or T.RELAY_LOG_FIELDS)
        self._relay_cols = {name: cols.index(name) for name in _RELAY_COLUMNS if name in cols}
        self._relay_ncols = len(cols)
        for listener in self.listeners:
            listener.on_info(info)

    def on_diagnostic(self, name: str, hardware_id: str, level: int, message: str,
                      values: dict[str, str], now: float) -> None:
        """One ``DiagnosticStatus``; those of other namespaces are ignored."""
        if self.ns and not (hardware_id.startswith(self.ns + "/") or hardware_id == self.ns):
            return
        self.counts[T.DIAGNOSTICS] += 1
        parsed = {k: parse_value(v) for k, v in values.items()}
        self.nodes[hardware_id or name] = {"name": name, "hardware_id": hardware_id,
                                           "level": LEVELS.get(int(level), str(level)),
                                           "message": message, "values": parsed, "t": now}
        if name.startswith("tcopc: hub"):
            self.hub = parsed

    def on_state(self, values: np.ndarray) -> None:
        """A ``hub/state`` message: one row per step, or several rows."""
        self.counts[T.HUB_STATE] += 1
        if not self._row_size or values.size == 0 or values.size % self._row_size:
            self.counts["malformed"] += 1
            return
        rows = values.reshape(-1, self._row_size)
        sl = self._state
        self.rows_seen += rows.shape[0]
        first = int(rows[:, sl["step"]][:, 0].min())
        if self.first_step_seen is None or first < self.first_step_seen:
            self.first_step_seen = first
        energy = rows[:, sl["energy"]][:, 0]
        finite = energy[np.isfinite(energy)]
        if finite.size:
            self.min_energy_seen = min(self.min_energy_seen, float(finite.min()))
        for row in rows:
            self._ticks.append((int(row[sl["step"]][0]), float(row[sl["wall_time"]][0]),
                                row[sl["fresh"]].copy() if "fresh" in sl else None))
        last = rows[np.argmax(rows[:, sl["step"]][:, 0])]
        if self.last_row is None or last[sl["step"]][0] >= self.last_row["step"][0]:
            self.last_row = {name: last[s] for name, s in sl.items()}
        horizon = self._ticks[-1][1] - self.window
        while self._ticks and self._ticks[0][1] < horizon:
            self._ticks.popleft()
        if self.listeners:
            fields = {name: rows[:, s] for name, s in sl.items()}
            for listener in self.listeners:
                listener.on_state(fields)

    def on_relay_log(self, values: np.ndarray) -> None:
        """A ``relay/log`` message (rows of ``relay_log_fields``)."""
        self.counts[T.RELAY_LOG] += 1
        if values.size == 0 or values.size % self._relay_ncols or len(self._relay_cols) < 6:
            self.counts["malformed"] += 1
            return
        rows = values.reshape(-1, self._relay_ncols)
        c = self._relay_cols
        for row in rows:
            key = (int(row[c["link"]]), int(row[c["direction"]]))
            tot = self.relay_totals.setdefault(key, {"logged": 0, "forwarded": 0, "stale": 0,
                                                     "lost": 0, "silenced": 0})
            tot["logged"] += 1
            status = row[c["status"]]
            kind = {1.0: "forwarded", 0.0: "stale", 2.0: "lost", 3.0: "silenced"}.get(
                float(status))
            if kind:
                tot[kind] += 1
            t_send, t_release = float(row[c["t_send"]]), float(row[c["t_release"]])
            delay = t_release - t_send if kind == "forwarded" else math.nan
            self._relay.append((t_release if math.isfinite(t_release) else t_send, key,
                                delay, float(row[c["target_delay"]])))
        latest = max(t for t, *_ in self._relay)
        while self._relay and self._relay[0][0] < latest - self.window:
            self._relay.popleft()
        if self.listeners:
            fwd = rows[rows[:, c["status"]] == T.RELAY_STATUS["forwarded"]]
            for listener in self.listeners:
                listener.on_relay(fwd[:, c["link"]], fwd[:, c["direction"]], fwd[:, c["t_send"]],
                                  fwd[:, c["target_delay"]], fwd[:, c["t_release"]])

    def on_follower_state(self, name: str, values: np.ndarray) -> None:
        """A ``link/<name>/follower_state`` message (rows of ``follower_state_fields``)."""
        if self.info is None or name not in self.names:
            return
        dof = int(self.info.get("dof") or 1)
        width = len(T.follower_state_fields(dof))
        if values.size == 0 or values.size % width:
            self.counts["malformed"] += 1
            return
        rows = values.reshape(-1, width)
        t = rows[:, 0] - float(self.info.get("t0_epoch") or 0.0)
        for listener in self.listeners:
            listener.on_follower(self.names.index(name), t, rows[:, 1 + dof:])

    # ------------------------------------------------------------------ derived
    @property
    def status(self) -> str:
        """``waiting`` (no run/info), ``starting``, ``running``, a final status, ``hub gone``."""
        hub_status = str(self.hub.get("status", ""))
        if hub_status in FINAL_STATUSES:
            return hub_status
        if self.hub_gone:
            return "hub gone"
        if self.info is None:
            return "waiting"
        return "running" if self.last_row is not None or hub_status == "running" else "starting"

    @property
    def finished(self) -> bool:
        return self.status in FINAL_STATUSES or self.status == "hub gone"

    def _hub_timing(self) -> dict:
        ticks = list(self._ticks)
        out: dict[str, Any] = {"rate_hz": None, "period_p99_ms": None, "period_max_ms": None}
        if len(ticks) >= 2:
            steps = np.array([t[0] for t in ticks])
            wall = np.array([t[1] for t in ticks])
            order = np.argsort(steps, kind="stable")
            steps, wall = steps[order], wall[order]
            span = wall[-1] - wall[0]
            if span > 0:
                out["rate_hz"] = float((steps[-1] - steps[0]) / span)
            consecutive = np.diff(steps) == 1
            periods = np.diff(wall)[consecutive]
            if periods.size:
                out["period_p99_ms"] = float(np.percentile(periods, 99) * 1e3)
                out["period_max_ms"] = float(periods.max() * 1e3)
        return out

    def _links(self) -> dict:
        names = self.names
        m = len(names)
        row = self.last_row
        weights = _weights((self.info or {}).get("q") or [1.0] * m, m) if m else None
        out: dict[str, dict] = {}
        fresh = [t[2] for t in self._ticks if t[2] is not None]
        fresh_mean = np.mean(np.vstack(fresh), axis=0) if fresh else None
        dissipated = row["dissipated"] if row is not None and "dissipated" in row else None
        total = float(np.sum(dissipated)) if dissipated is not None else 0.0
        hub_rejected = self.hub.get("rejected_per_link")
        for i, name in enumerate(names):
            entry: dict[str, Any] = {
                "alpha": _finite(row["alpha"][i]) if row is not None and "alpha" in row
                else None,
                "alpha_inf": bool(row is not None and "alpha" in row
                                  and math.isinf(row["alpha"][i])),
                "dissipated": _finite(dissipated[i]) if dissipated is not None else None,
                "dissipated_share": float(dissipated[i] / total)
                if dissipated is not None and total > 0 else None,
                "share_prescribed": weights[i] if weights else None,
                "fresh_fraction": float(fresh_mean[i]) if fresh_mean is not None else None,
                "rejected": int(row["rejected"][i]) if row is not None and "rejected" in row
                else (int(hub_rejected[i]) if isinstance(hub_rejected, list)
                      and i < len(hub_rejected) else None),
                # with command fan-out the hub's commands for every link are on hub/cmd_out
                "publishers": {kind: self.publishers.get(topic(name))
                               for kind, topic in (("cmd_out", self._cmd_topic),
                                                   ("cmd_in", T.cmd_in),
                                                   ("force_out", T.force_out),
                                                   ("force_in", T.force_in))},
            }
            for d, direction in enumerate(_DIRECTIONS):
                entry[direction] = self._relay_stream(i, d)
            out[name] = entry
        return out

    def _cmd_topic(self, name: str) -> str:
        return T.HUB_CMD if (self.info or {}).get("command_fanout") else T.cmd_out(name)

    def _relay_stream(self, i: int, d: int) -> dict:
        tot = dict(self.relay_totals.get((i, d), {"logged": 0, "forwarded": 0, "stale": 0,
                                                   "lost": 0, "silenced": 0}))
        recent = [(delay, target) for _t, key, delay, target in self._relay
                  if key == (i, d) and math.isfinite(delay)]
        delays = np.array([r[0] for r in recent])
        targets = np.array([r[1] for r in recent])
        dropped = tot["stale"] + tot["lost"] + tot["silenced"]
        tot.update({
            "delay_ms": float(delays.mean() * 1e3) if delays.size else None,
            "target_ms": float(targets.mean() * 1e3) if targets.size else None,
            "delay_error_p99_ms": float(np.percentile(delays - targets, 99) * 1e3)
            if delays.size else None,
            "loss": dropped / tot["logged"] if tot["logged"] else None,
        })
        return tot

    def _intrusions(self) -> dict:
        out = {}
        for key, node in self.nodes.items():
            found = {k: v for k, v in node["values"].items() if k.startswith("intrusion")}
            if found:
                out[key] = found
        return out

    def snapshot(self, now: float | None = None) -> dict:
        """Everything shown, as plain data (what ``--json`` prints)."""
        now = time.monotonic() if now is None else now
        info = self.info or {}
        row = self.last_row
        hub = self.hub
        energy_row = _finite(row["energy"][0]) if row is not None and "energy" in row else None
        timing = self._hub_timing()
        return {
            "kind": "tcopc_ros.monitor", "namespace": self.ns or "/", "status": self.status,
            "run": {key: info.get(key) for key in ("scenario_name", "controller", "solver",
                                                   "node_names", "dof", "rate", "steps", "q",
                                                   "host", "t0_epoch")},
            "hub": {
                "step": int(row["step"][0]) + 1 if row is not None else hub.get("step"),
                "time": _finite(row["time"][0]) if row is not None and "time" in row else None,
                "energy": energy_row if energy_row is not None else _finite(hub.get("energy")),
                "min_energy": _finite(hub.get("min_energy")) if "min_energy" in hub else (
                    self.min_energy_seen if math.isfinite(self.min_energy_seen) else None),
                "min_energy_observed": self.min_energy_seen
                if math.isfinite(self.min_energy_seen) else None,
                "output": [float(v) for v in row["output"]] if row is not None
                and "output" in row else None,
                **timing,
                "lateness_p99_ms": _finite(hub.get("lateness_p99_ms")),
                "overruns": hub.get("overruns"),
                "rejected_per_link": hub.get("rejected_per_link"),
                "diverged_step": hub.get("diverged_step"),
                "status_message": next((n["message"] for n in self.nodes.values()
                                        if n["name"].startswith("tcopc: hub")), None),
            },
            "links": self._links(),
            "intrusions": self._intrusions(),
            "nodes": {key: {"name": n["name"], "level": n["level"], "message": n["message"],
                            "age_s": round(now - n["t"], 3), "values": n["values"]}
                      for key, n in sorted(self.nodes.items())},
            "messages": dict(self.counts, hub_state_rows=self.rows_seen,
                             first_step_seen=self.first_step_seen),
        }


# ---------------------------------------------------------------------------- text
def _num(value: Any, fmt: str = ".4g", unit: str = "") -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return f"{value:{fmt}}{unit}" if isinstance(value, (int, float)) else str(value)


def _pct(value: Any) -> str:
    return "–" if value is None else f"{100 * value:.1f} %"


def render(snap: dict, width: int = 100) -> list[str]:
    """The snapshot as terminal lines (no colours, at most ``width`` characters each)."""
    run, hub = snap["run"], snap["hub"]
    lines = [f"tcopc_monitor  {snap['namespace']}  status: {snap['status'].upper()}"
             + (f" ({hub['status_message']})" if hub.get("status_message") else ""),
             f"run: {run.get('scenario_name') or '–'}  {run.get('controller') or '–'}/"
             f"{run.get('solver') or '–'}  links: {', '.join(run.get('node_names') or []) or '–'}"
             f"  dof {_num(run.get('dof'))}  steps planned {_num(run.get('steps'))}",
             f"hub: step {_num(hub['step'], 'd')}  t {_num(hub['time'], '.3f', ' s')}  "
             f"rate {_num(hub['rate_hz'], '.1f', ' Hz')}  period p99 "
             f"{_num(hub['period_p99_ms'], '.3f', ' ms')}  max "
             f"{_num(hub['period_max_ms'], '.2f', ' ms')}  overruns {_num(hub['overruns'])}",
             f"energy: {_num(hub['energy'], '.6g', ' J')}  min "
             f"{_num(hub['min_energy'], '.3g', ' J')}  (observed here "
             f"{_num(hub['min_energy_observed'], '.3g')})",
             "",
             f"{'link':<12}{'alpha':>11}{'share':>9}{'Q share':>9}{'fresh':>8}{'rej':>6}"
             f"{'fwd delay':>11}{'bwd delay':>11}{'fwd loss':>10}{'bwd loss':>10}"]
    for name, e in snap["links"].items():
        alpha = "inf" if e["alpha_inf"] else _num(e["alpha"], ".3g")
        f, b = e["forward"], e["backward"]
        lines.append(f"{name[:11]:<12}{alpha:>11}{_pct(e['dissipated_share']):>9}"
                     f"{_pct(e['share_prescribed']):>9}{_pct(e['fresh_fraction']):>8}"
                     f"{_num(e['rejected']):>6}{_num(f['delay_ms'], '.1f', ' ms'):>11}"
                     f"{_num(b['delay_ms'], '.1f', ' ms'):>11}{_pct(f['loss']):>10}"
                     f"{_pct(b['loss']):>10}")
        extra = [f"{k} publishers: {len(v)} ({', '.join(v)})"
                 for k, v in e["publishers"].items() if v is not None and len(v) > 1]
        if extra:
            lines.append("  ! " + "; ".join(extra))
    lines.append("")
    if snap["intrusions"]:
        for node, values in snap["intrusions"].items():
            lines.append(f"INTRUSION {node}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    else:
        lines.append("intrusions: none reported")
    lines.append("")
    lines.append(f"{'node':<34}{'level':<7}{'age':>7}  message")
    for key, n in snap["nodes"].items():
        lines.append(f"{key[:33]:<34}{n['level']:<7}{n['age_s']:>6.1f}s  {n['message']}")
    msgs = snap["messages"]
    lines.append("")
    lines.append(f"received: hub/state {msgs[T.HUB_STATE]} msgs ({msgs['hub_state_rows']} rows), "
                 f"relay/log {msgs[T.RELAY_LOG]}, diagnostics {msgs[T.DIAGNOSTICS]}"
                 + (f", malformed {msgs['malformed']}" if msgs["malformed"] else ""))
    return [ln[:width] for ln in lines]


# ---------------------------------------------------------------------------- rclpy
class Tap:
    """The monitor's rclpy node: subscriptions only, polled (no executor, no publisher).

    Parameters
    ----------
    namespace : str
        The run's namespace.
    domain_id : int or None
        ROS domain id (None: ``ROS_DOMAIN_ID``, else 0).
    """

    def __init__(self, namespace: str, domain_id: int | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray, String

        from .qos import qos

        self.ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.context = rclpy.Context()
        kwargs = {"domain_id": domain_id} if domain_id is not None else {}
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
        self.node = rclpy.create_node(f"tcopc_monitor_{os.getpid()}", namespace=self.ns,
                                      context=self.context, start_parameter_services=False,
                                      enable_rosout=False)
        best_effort = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                                 reliability=ReliabilityPolicy.BEST_EFFORT,
                                 durability=DurabilityPolicy.VOLATILE)

        def sub(msg_type, topic, profile):
            return self.node.create_subscription(msg_type, topic, lambda _m: None, profile)

        self.subs = {
            T.RUN_INFO: (sub(String, T.RUN_INFO, qos("latched")), False),
            T.DIAGNOSTICS: (sub(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics")), False),
            T.HUB_STATE: (sub(Float64MultiArray, T.HUB_STATE, best_effort), True),
            # transient local, as the recorder: the relay's rows published before this
            # monitor matched the relay (history of 5000 batches) are counted too
            T.RELAY_LOG: (sub(Float64MultiArray, T.RELAY_LOG, qos("analysis")), True),
        }
        self._sub = sub
        self._float_array = Float64MultiArray
        self._analysis_qos = qos("analysis")
        #: link name → topic of its follower_state (subscribed with follow_followers)
        self.follower_topics: dict[str, str] = {}

    def follow_followers(self, names: list[str]) -> None:
        """Also subscribe to the followers' ``follower_state`` (for ``--foxglove``)."""
        for name in names:
            topic = T.follower_state(name)
            if topic not in self.subs:
                self.subs[topic] = (self._sub(self._float_array, topic, self._analysis_qos), True)
                self.follower_topics[name] = topic

    def _take(self, topic: str):
        """Every message waiting on ``topic`` (raw bytes for the Float64MultiArray ones)."""
        sub, raw = self.subs[topic]
        while True:
            res = sub.handle.take_message(sub.msg_type, raw)
            if res is None:
                return
            yield res[0]

    def poll(self, view: RunView) -> None:
        """Hand everything received since the last call to ``view``."""
        now = time.monotonic()
        for msg in self._take(T.RUN_INFO):
            try:
                view.on_info(json.loads(msg.data))
            except ValueError:
                view.counts["malformed"] += 1
        for msg in self._take(T.DIAGNOSTICS):
            for st in msg.status:
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                view.on_diagnostic(st.name, st.hardware_id, level, st.message,
                                   {kv.key: kv.value for kv in st.values}, now)
        # relay/log and the followers before hub/state: a step's delays and follower
        # positions are then in (for --foxglove) when its row is handed over
        handlers = [(T.RELAY_LOG, view.on_relay_log)]
        handlers += [(topic, lambda v, n=name: view.on_follower_state(n, v))
                     for name, topic in self.follower_topics.items()]
        handlers.append((T.HUB_STATE, view.on_state))
        for topic, handler in handlers:
            for data in self._take(topic):
                try:
                    values = decode_f64(data)
                except DecodeError:
                    view.counts["malformed"] += 1
                    continue
                handler(values)

    def publishers(self, topic: str) -> list[str]:
        """Nodes publishing on a topic of the run (relative name), as ``ns/name``."""
        full = f"{self.ns.rstrip('/')}/{topic}"
        return sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                      for i in self.node.get_publishers_info_by_topic(full))

    def own_publishers(self) -> list[str]:
        """Topics this node publishes on (for the read-only test: only rclpy's own)."""
        return sorted(name for name, _types in
                      self.node.get_publisher_names_and_types_by_node(self.node.get_name(),
                                                                      self.ns))

    def close(self) -> None:
        import rclpy

        try:
            self.node.destroy_node()
            rclpy.shutdown(context=self.context)
        except Exception:  # noqa: BLE001 - shutting down: nothing left to report
            pass


def _graph(tap: Tap, view: RunView, state: dict) -> None:
    """Refresh link-topic publishers and notice a hub that left the graph."""
    for name in view.names:
        for topic in T.link_topics(name):
            view.publishers[topic] = tap.publishers(topic)
    if (view.info or {}).get("command_fanout"):
        view.publishers[T.HUB_CMD] = tap.publishers(T.HUB_CMD)
    hub_pubs = tap.publishers(T.HUB_STATE)
    now = time.monotonic()
    if hub_pubs:
        state["hub_seen"] = now
    elif state.get("hub_seen") is not None and now - state["hub_seen"] > 1.5:
        view.hub_gone = True


# ---------------------------------------------------------------------------- main
def build_parser() -> OneLineParser:
    ap = OneLineParser(prog=PROG, description="Live, read-only view of a running TCoPC "
                       "network: energy, damping, rates, delays, loss, status.",
                       epilog="Exit: 0 the run ended (or --once printed), 1 no run found or the "
                       "hub left without a final status, 2 bad arguments, 130 interrupted.")
    ap.add_argument("--namespace", default=T.DEFAULT_NAMESPACE,
                    help="the run's ROS namespace (default /tcopc)")
    ap.add_argument("--domain", type=int_range("--domain", 0, 232),
                    help="ROS domain id (default: ROS_DOMAIN_ID, else 0)")
    ap.add_argument("--once", action="store_true",
                    help="print one snapshot after --wait seconds of data (or when the run "
                         "ends, if sooner) and exit")
    ap.add_argument("--json", action="store_true",
                    help="JSON instead of the text view (with --once: one object; live: one "
                         "object per line per refresh)")
    ap.add_argument("--wait", type=positive_float("--wait"), default=2.0,
                    help="with --once: seconds of data to collect (default 2)")
    ap.add_argument("--refresh", type=positive_float("--refresh"), default=4.0,
                    help="redraws per second (default 4)")
    ap.add_argument("--connect-timeout", type=positive_float("--connect-timeout"), default=30.0,
                    help="give up when no run appears within this many seconds (default 30)")
    ap.add_argument("--foxglove", nargs="?", const=DEFAULT_FOXGLOVE_PORT, default=None,
                    type=int_range("--foxglove", 0, 65535), metavar="PORT",
                    help="also serve the run live to Foxglove (WebSocket, read-only) on PORT "
                         f"(default {DEFAULT_FOXGLOVE_PORT}; 0: any free port): the channels of "
                         "tcopc_analyze --export foxglove (docs/viewing.md)")
    ap.add_argument("--foxglove-host", default="127.0.0.1", metavar="ADDRESS",
                    help="address the Foxglove server binds (default 127.0.0.1: this machine "
                         "only)")
    ap.add_argument("--foxglove-linger", type=positive_float("--foxglove-linger"), default=2.0,
                    metavar="S", help="keep the Foxglove server up this many seconds after "
                    "the run ended (default 2): the last steps wait for rows still on their "
                    "way, then go to the viewer")
    ap.add_argument("--foxglove-hold", type=positive_float("--foxglove-hold"), default=0.25,
                    metavar="S", help="longest a hub step waits for the relay's and the "
                    "followers' rows before it is sent with the newest values held (default "
                    "0.25 s of hub time)")
    return ap


def _prepare_environment() -> None:
    """Discovery on loopback unless the user chose otherwise; the runners' Fast DDS profile."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if "FASTDDS_DEFAULT_PROFILES_FILE" not in os.environ and \
            "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ and \
            os.environ.get("TCOPC_FASTDDS_PROFILE", "1") != "0":
        from .runner import fastdds_profile

        profile = fastdds_profile()
        if profile is not None:
            os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
            os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)


class _Screen:
    """The live text view: ANSI redraws on a terminal, a plain block per second otherwise."""

    def __init__(self, stream=sys.stdout) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.first = True
        self.last_plain = 0.0

    def draw(self, lines: list[str], final: bool = False) -> None:
        if self.tty:
            head = "\x1b[H\x1b[2J" if self.first else "\x1b[H"
            self.stream.write(head + "".join(ln + "\x1b[K\n" for ln in lines) + "\x1b[J")
        else:
            now = time.monotonic()
            if not final and now - self.last_plain < 1.0:
                return
            self.last_plain = now
            self.stream.write("\n".join(lines) + "\n\n")
        self.first = False
        self.stream.flush()


def run(args) -> int:
    _prepare_environment()
    view = RunView(args.namespace)
    stop = {"sig": None}

    def on_signal(signum, _frame):
        stop["sig"] = signum

    live = None
    if getattr(args, "foxglove", None) is not None:
        from .foxglove_live import LiveViewer

        try:
            live = LiveViewer(args.foxglove_host, args.foxglove, hold=args.foxglove_hold)
        except Exception as exc:  # noqa: BLE001 - the SDK's error (address in use, bad host)
            sys.stderr.write(f"{PROG}: error: --foxglove: expected a free port on "
                             f"{args.foxglove_host}, got {args.foxglove} "
                             f"({' '.join(str(exc).split())})\n")
            return EXIT_USAGE
        view.listeners.append(live)
        sys.stderr.write(f"{PROG}: Foxglove live view on {live.url} once the run is found "
                         "(open a Foxglove WebSocket connection to it)\n")
        sys.stderr.flush()
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    tap = Tap(args.namespace, args.domain)
    screen = _Screen()
    graph: dict = {}
    start = time.monotonic()
    data_since: float | None = None
    period = 1.0 / args.refresh
    next_draw = next_graph = 0.0
    code = EXIT_OK
    try:
        while True:
            tap.poll(view)
            now = time.monotonic()
            if live is not None and view.names and set(tap.follower_topics) != set(view.names):
                tap.follow_followers(view.names)
            if now >= next_graph:
                next_graph = now + 0.5
                _graph(tap, view, graph)
            if data_since is None and view.info is not None and (view.last_row is not None
                                                                 or view.hub):
                data_since = now
            if stop["sig"]:
                code = EXIT_INTERRUPTED
                break
            if view.info is None and now - start > args.connect_timeout:
                domain = args.domain if args.domain is not None else \
                    os.environ.get("ROS_DOMAIN_ID", "0")
                sys.stderr.write(f"{PROG}: error: --namespace: expected a running network, got "
                                 f"no run/info in {view.ns or '/'} on domain {domain} within "
                                 f"{args.connect_timeout:g} s\n")
                return EXIT_NO_RUN
            waited = now - data_since if data_since is not None else \
                now - start - args.connect_timeout      # run/info but no step yet: give up
            if args.once and (view.finished or waited >= args.wait):
                break
            if not args.once and now >= next_draw:
                next_draw = now + period
                _show(view, args, screen)
            if not args.once and view.finished:
                break
            time.sleep(0.05)
        tap.poll(view)
        _show(view, args, screen, final=True)
        if view.status == "hub gone" and code == EXIT_OK:
            code = EXIT_NO_RUN
        if live is not None:
            # the last steps wait for the rows still on their way (within the linger), then
            # the viewer gets them before the server stops
            linger = args.foxglove_linger if code != EXIT_INTERRUPTED else 0.0
            end = time.monotonic() + linger
            while live.pending and time.monotonic() < end and not stop["sig"]:
                tap.poll(view)
                live.flush()
                time.sleep(0.05)
            live.flush(everything=True)
            end = max(end, time.monotonic() + min(linger, 0.5))
            while time.monotonic() < end and not stop["sig"]:
                time.sleep(0.05)
            sys.stderr.write(
                f"{PROG}: Foxglove live view: {live.sent} steps sent, {live.sent_uncovered} "
                f"of them before the relay's and followers' rows up to their time had "
                f"arrived (--foxglove-hold {live.hold:g} s; only those may differ from the "
                "recording)\n")
    finally:
        if live is not None:
            live.close()
        tap.close()
        for s, h in old.items():
            signal.signal(s, h)
    return code


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as None (strict JSON) and tuples as lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def _show(view: RunView, args, screen: _Screen, final: bool = False) -> None:
    snap = view.snapshot()
    if args.json:
        sys.stdout.write(json.dumps(json_safe(snap), allow_nan=False) + "\n")
        sys.stdout.flush()
        return
    screen.draw(render(snap), final=final)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
