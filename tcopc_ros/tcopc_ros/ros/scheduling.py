"""Timing of the node loops: real-time priority, accurate sleeps, the kernel's timer slack."""

from __future__ import annotations

import ctypes
import os
import time

__all__ = ["enter_realtime", "leave_realtime", "apply_rt_priority", "sleep_until",
           "set_timer_slack"]


def enter_realtime(node) -> None:
    """Give the calling (main) thread the priority in ``TCOPC_RT_PRIORITY`` (if set).

    Call it after every publisher, subscription and model is set up, right before the
    node's loop: threads inherit the policy of the thread that creates them, so DDS and
    BLAS worker threads created later would otherwise run at real-time priority too
    (spinning OpenBLAS workers at SCHED_FIFO starved a whole network in an experiment).
    First the start-up heap is collected and frozen (:func:`tcopc_ros.ros.memory.settle_heap`):
    no garbage collection in the loop walks it again.
    """
    from .diagnostics import warm_up
    from .memory import settle_heap

    warm_up()
    for note in (settle_heap(), apply_rt_priority(os.environ.get("TCOPC_RT_PRIORITY", ""))):
        if note:
            node.get_logger().info(note)


def leave_realtime() -> None:
    """Return the calling thread to normal scheduling (no-op when it is not real-time).

    Called on stop and before shutdown: tearing down DDS waits for DDS threads at normal
    priority; a real-time thread spinning in that wait could starve them (a livelock that
    was observed with two such nodes on two cores).
    """
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def apply_rt_priority(text: str) -> str:
    """``TCOPC_RT_PRIORITY=N`` (1..99): SCHED_FIFO priority N for this process.

    Applied to the calling (main) thread only, after the DDS threads exist, so they keep
    normal priority (no priority inversion against them). Returns a note (empty if unset).
    """
    if not text or text == "0":
        return ""
    try:
        prio = int(text)
        if not 1 <= prio <= 99:
            raise ValueError
    except ValueError:
        return f"TCOPC_RT_PRIORITY: expected an integer 1..99, got {text!r}; ignored"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (OSError, AttributeError) as exc:
        return f"real-time priority {prio} not available ({exc}); running with normal scheduling"
    return f"main thread running with SCHED_FIFO priority {prio}"


def sleep_until(deadline: float, margin: float = 0.0, clock=time.monotonic) -> float:
    """Sleep until ``deadline`` (monotonic s); return the time it woke (monotonic s).

    A coarse ``time.sleep`` to ``margin`` s before the deadline, then a busy wait for
    the rest (``margin = 0``: sleep only; the timer slack is tightened by
    :func:`set_timer_slack`). The hub's tick and the relay's releases both use it.
    """
    now = clock()
    remaining = deadline - now
    if remaining > margin:
        time.sleep(remaining - margin)
    now = clock()
    while now < deadline:
        now = clock()
    return now


def set_timer_slack(ns: int = 1000) -> None:
    """Tighten the kernel's timer slack (default 50 µs) for accurate sleeps."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(29, int(ns), 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass
