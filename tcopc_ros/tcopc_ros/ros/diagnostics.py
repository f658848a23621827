"""What nodes report: ``/diagnostics`` statuses, throttled log lines, the JSON summary at exit."""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["diag_status", "diag_array", "Throttle", "percentile", "write_summary", "cpu_s",
           "warm_up", "LoopLogger"]


def diag_status(name: str, hardware_id: str, level: int, message: str,
                values: dict[str, Any]) -> DiagnosticStatus:
    st = DiagnosticStatus()
    st.level = bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return st


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return json.dumps([float(x) if isinstance(x, (float, np.floating)) else x for x in v])
    return str(v)


def diag_array(node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    arr.status = statuses
    return arr


class LoopLogger:
    """A node's logger for its deadline loop: the same lines, without rclpy's caller lookup.

    rclpy's ``logger.info`` finds its caller with ``inspect`` on every call (0.45 ms here) and
    reads the caller's source file on the first call from each line (19 ms): a progress line
    or the first rejected sample in the hub's loop cost a tick. This calls rcutils directly
    (10 µs), which writes the line to the console and ``/rosout`` as before; only the
    caller's function, file and line, which the default console format does not show, are
    not filled in.

    Parameters
    ----------
    logger : rclpy logger
        ``node.get_logger()``.
    """

    def __init__(self, logger) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.logging import LoggingSeverity

        self.logger = logger
        self.name = logger.name
        self._log = getattr(_rclpy, "rclpy_logging_rcutils_log", None)
        self._enabled = getattr(_rclpy, "rclpy_logging_logger_is_enabled_for", None)
        self._sev = {"debug": int(LoggingSeverity.DEBUG), "info": int(LoggingSeverity.INFO),
                     "warning": int(LoggingSeverity.WARN), "error": int(LoggingSeverity.ERROR)}

    def _emit(self, kind: str, message: str) -> None:
        if self._log is None or self._enabled is None:
            getattr(self.logger, kind)(message)         # an rclpy without these entry points
            return
        severity = self._sev[kind]
        if self._enabled(self.name, severity):
            self._log(severity, self.name, str(message), "", "", 0)

    def debug(self, message: str) -> None:
        self._emit("debug", message)

    def info(self, message: str) -> None:
        self._emit("info", message)

    def warning(self, message: str) -> None:
        self._emit("warning", message)

    def error(self, message: str) -> None:
        self._emit("error", message)


class Throttle:
    """At most one log line per ``period`` s per key; counts what was suppressed."""

    def __init__(self, period: float = 1.0) -> None:
        self.period = period
        self._last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, key: str) -> int | None:
        """None if suppressed; else the number suppressed since the last line."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period:
            self._last[key] = now
            return self.suppressed.pop(key, 0)
        self.suppressed[key] = self.suppressed.get(key, 0) + 1
        return None


def percentile(values, q: float) -> float:
    arr = np.asarray(values, dtype=float)
    return float(np.percentile(arr, q)) if arr.size else float("nan")


def warm_up() -> None:
    """Run once, before a deadline loop, what the loops' diagnostics first do lazily.

    numpy imports and sets up parts of ``percentile`` on its first call: 18 ms here, which
    was the one 10–14 ms stall of every network run — the hub's and the relay's first
    diagnostics, one second into the run (the relay's stall delayed every link, so the
    remote nodes' periods showed it too).
    """
    percentile([0.0, 1.0], 99)
    _fmt([0.0])


def cpu_s() -> float:
    """CPU this process used so far (user + system, all threads), s."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def write_summary(path: str, data: dict) -> None:
    """Write a JSON summary atomically (``path`` empty: nothing)."""
    if not path:
        return
    import resource

    from .memory import gc_report

    ru = resource.getrusage(resource.RUSAGE_SELF)
    data = {**data, "cpu_user_s": ru.ru_utime, "cpu_system_s": ru.ru_stime,
            "process_uptime_s": time.monotonic() - _START, "threads": _threads(),
            "gc": gc_report()}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default), encoding="utf-8")
    os.replace(tmp, p)


_START = time.monotonic()


def _threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 0


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)
