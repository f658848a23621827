"""CPU time of a run's processes over its run window, read from ``/proc`` (no rclpy import).

The figure of merit of the node network's efficiency is the CPU all its processes spend per
link and per step *while the run goes on* — start-up (imports, discovery) and shutdown are
not part of it. :class:`CpuWindow` samples every process's user + system time
(``/proc/<pid>/stat``, all threads) at the run's first step and at its last planned step,
in a background thread of the runner, and reports the difference.
"""

from __future__ import annotations

import os
import threading
import time

__all__ = ["process_cpu_s", "CpuWindow"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU of a process (all its threads), s; None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / _TICK


class CpuWindow:
    """Sample the CPU of some processes at two instants of the monotonic clock.

    Parameters
    ----------
    pids : dict
        Process name → PID.
    """

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = dict(pids)
        self.start: dict[str, float | None] = {}
        self.end: dict[str, float | None] = {}
        self.t_start = self.t_end = None
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()

    def sample(self) -> dict[str, float | None]:
        return {name: process_cpu_s(pid) for name, pid in self.pids.items()}

    def schedule(self, t_start: float, t_end: float) -> None:
        """Sample at ``t_start`` and ``t_end`` (monotonic s) in a daemon thread."""

        def run() -> None:
            for when, target in ((t_start, "start"), (t_end, "end")):
                if self._cancel.wait(max(0.0, when - time.monotonic())):
                    return
                values = self.sample()
                if target == "start":
                    self.start, self.t_start = values, time.monotonic()
                else:
                    self.end, self.t_end = values, time.monotonic()

        self._thread = threading.Thread(target=run, name="cpu-window", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """End the sampling (a window not finished by now is reported as incomplete)."""
        self._cancel.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)

    def report(self, rate: float, links: int) -> dict:
        """Per-process CPU over the window and ``cpu_us_per_link_step`` (None if incomplete)."""
        if self.t_start is None or self.t_end is None:
            return {"complete": False}
        window = self.t_end - self.t_start
        per = {}
        for name in self.pids:
            a, b = self.start.get(name), self.end.get(name)
            per[name] = None if a is None or b is None else round(b - a, 4)
        total = sum(v for v in per.values() if v is not None)
        steps = window * rate
        return {"complete": all(v is not None for v in per.values()), "window_s": window,
                "steps": steps, "cpu_s": per, "cpu_total_s": total,
                "cores": total / window if window > 0 else None,
                "cpu_us_per_link_step": 1e6 * total / (steps * links) if steps > 0 else None}
