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

__all__ = ["process_cpu_s", "machine_cpu_s", "CpuWindow"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU of a process (all its threads), s; None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / _TICK


def machine_cpu_s() -> dict[str, float] | None:
    """The whole machine's CPU time by kind (``/proc/stat``, all cores), s; None if unreadable.

    ``steal`` is the time the hypervisor ran something else while this VM's CPUs had work:
    during it every process here stands still, whatever its priority.
    """
    try:
        with open("/proc/stat", encoding="ascii") as handle:
            fields = handle.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    kinds = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    return {k: int(v) / _TICK for k, v in zip(kinds, fields[1:9])}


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
        self.machine_start: dict[str, float] | None = None
        self.machine_end: dict[str, float] | None = None
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()

    def sample(self) -> dict[str, float | None]:
        return {name: process_cpu_s(pid) for name, pid in self.pids.items()}

    def _sample_all(self) -> tuple[dict[str, float | None], dict[str, float] | None]:
        return self.sample(), machine_cpu_s()

    def schedule(self, t_start: float, t_end: float) -> None:
        """Sample at ``t_start`` and ``t_end`` (monotonic s) in a daemon thread."""

        def run() -> None:
            for when, target in ((t_start, "start"), (t_end, "end")):
                if self._cancel.wait(max(0.0, when - time.monotonic())):
                    return
                values, machine = self._sample_all()
                if target == "start":
                    self.start, self.machine_start, self.t_start = values, machine, \
                        time.monotonic()
                else:
                    self.end, self.machine_end, self.t_end = values, machine, time.monotonic()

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
        machine = None
        if self.machine_start and self.machine_end:
            machine = {k: round(self.machine_end[k] - self.machine_start[k], 3)
                       for k in self.machine_start}
        return {"complete": all(v is not None for v in per.values()), "window_s": window,
                "t_start_monotonic": self.t_start,
                # the whole machine over the window (other users' work and the VM's steal)
                "machine_s": machine, "loadavg": _loadavg(),
                "steps": steps, "cpu_s": per, "cpu_total_s": total,
                "cores": total / window if window > 0 else None,
                "cpu_us_per_link_step": 1e6 * total / (steps * links) if steps > 0 else None}


def _loadavg() -> list[float] | None:
    """The 1, 5 and 15 min load averages, or None."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None
