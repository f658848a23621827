"""Memory discipline of the node loops: no garbage-collection pause inside a deadline loop.

CPython's cyclic garbage collector runs when enough container objects have been allocated;
its full (generation 2) collection walks *every* tracked object of the process. A node
process holds a few hundred thousand of them after its imports (rclpy, numpy, yaml, the
scenario), and a full collection of that heap took 10–14 ms on this project's 2-core
machine: the one stall per run that showed in the hub's period and the relay's lateness.

:func:`settle_heap` is called once, right before a node's loop (from
:func:`tcopc_ros.ros.scheduling.enter_realtime`): it collects what start-up left behind,
then *freezes* the survivors (``gc.freeze``: moved to a permanent generation the collector
never visits again). Collections still run —
reference cycles made in the loop are freed — but they only walk objects made since, a
few thousand at most: tens of µs instead of milliseconds.

:class:`GcWatch` times every collection (``gc.callbacks``) so that each process's summary
says how many there were and how long the longest took (``gc`` in ``*.summary.json``).
"""

from __future__ import annotations

import gc
import os
import time

__all__ = ["GcWatch", "settle_heap", "gc_report", "WATCH"]

class GcWatch:
    """Durations of the garbage collector's runs, per generation (via ``gc.callbacks``).

    Parameters
    ----------
    clock : callable
        Monotonic clock in s (``time.perf_counter`` by default).
    """

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock
        self.count = [0, 0, 0]
        self.total_s = [0.0, 0.0, 0.0]
        self.max_s = [0.0, 0.0, 0.0]
        #: (monotonic start s, duration s, generation) of the longest collection
        self.longest: tuple[float, float, int] | None = None
        self._t: float | None = None
        self.installed = False

    def install(self) -> None:
        """Start timing collections (idempotent)."""
        if not self.installed:
            gc.callbacks.append(self._callback)
            self.installed = True

    def uninstall(self) -> None:
        """Stop timing collections."""
        if self.installed:
            gc.callbacks.remove(self._callback)
            self.installed = False

    def _callback(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t = self.clock()
            return
        if self._t is None:
            return
        dt = self.clock() - self._t
        g = int(info.get("generation", 0))
        self.count[g] += 1
        self.total_s[g] += dt
        if dt > self.max_s[g]:
            self.max_s[g] = dt
        if self.longest is None or dt > self.longest[1]:
            self.longest = (time.monotonic() - dt, dt, g)
        self._t = None

    def report(self) -> dict:
        """Counts, total and longest duration per generation (s), and the longest run."""
        return {"collections": list(self.count), "total_s": [round(x, 6) for x in self.total_s],
                "max_s": [round(x, 6) for x in self.max_s],
                "longest_at_monotonic": self.longest[0] if self.longest else None,
                "longest_generation": self.longest[2] if self.longest else None,
                "frozen": gc.get_freeze_count(), "tracked": len(gc.get_objects())}


#: The process's watcher: installed by :func:`settle_heap`, reported by ``write_summary``.
WATCH = GcWatch()


def settle_heap() -> str:
    """Collect, freeze the start-up heap and lock memory before a deadline loop.

    ``TCOPC_GC_FREEZE=0`` leaves the collector alone (for measuring what it costs); the
    pause watcher is installed either way. Returns a note for the log ('' if none).
    """
    if os.environ.get("TCOPC_GC_FREEZE", "1") == "0":
        WATCH.install()
        return "garbage collector left as it is (TCOPC_GC_FREEZE=0)"
    gc.collect()
    gc.freeze()
    WATCH.install()     # after the collection above: it times the loop's collections only
    return ""


def gc_report() -> dict | None:
    """:meth:`GcWatch.report` of the process's watcher, or None when it never ran."""
    return WATCH.report() if WATCH.installed else None
