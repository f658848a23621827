#!/usr/bin/env python3
"""How still does this machine stand? A 1 kHz real-time sleeper with nothing else to do.

    scripts/platform_probe.py [--duration S] [--priority N] [--cpu K]

The thread sleeps to deadlines 1 ms apart at ``SCHED_FIFO`` priority N (default 30, above
every node of a run) and records how late it woke; ``--cpu K`` pins it to one CPU (the
benchmarks run one per CPU: the host may stop one vCPU while the other runs). Whatever
delays it — the hypervisor descheduling the VM (steal), interrupts, a kernel thread —
delays the node loops too, so
its maximum is the floor under the hub's period maximum and the relay's lateness maximum
measured in the same window (``scripts/bench_network.py`` runs it next to every run).
It stops after ``--duration`` s or on SIGINT/SIGTERM and prints one JSON line: ``max_ms``,
``p99_ms``, ``over_1ms``, ``over_2ms`` (wake-ups later than that), ``stalls`` (every wake-up
more than 0.5 ms late: deadline, monotonic s, and lateness, ms; the schedule is re-anchored
after each, so one stall is one entry) and the VM's steal time over the window.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import signal
import sys
import time

from tcopc_ros.ros.cpuwatch import machine_cpu_s


def probe(duration: float, priority: int, cpu: int | None) -> dict:
    """Sleep to 1 ms deadlines for ``duration`` s (or until a signal); the lateness figures."""
    stop = {"now": False}

    def on_signal(_s, _f) -> None:
        stop["now"] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    ctypes.CDLL(None).prctl(29, 1000, 0, 0, 0)      # PR_SET_TIMERSLACK: 1 µs
    note = ""
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            note = f"normal scheduling ({exc})"
    gc.disable()
    clock = time.monotonic
    late = []
    stalls: list[tuple[float, float]] = []
    steal0 = machine_cpu_s()
    t0 = start = clock()
    n = 0
    while not stop["now"]:
        n += 1
        deadline = t0 + n * 1e-3
        remaining = deadline - clock()
        if remaining > 0:
            time.sleep(remaining)
        now = clock()
        x = now - deadline
        late.append(x)
        if x > 5e-4:
            stalls.append((round(deadline, 4), round(1e3 * x, 3)))
            # re-anchor (as the hub does): one stall is one late wake-up, not a burst
            t0 += x
        if now - start >= duration:
            break
    steal1 = machine_cpu_s()
    srt = sorted(late)
    return {"cpu": cpu, "wakeups": len(late), "start": start, "window_s": round(clock() - start, 3),
            "p99_ms": round(1e3 * srt[int(0.99 * (len(srt) - 1))], 3) if srt else None,
            "max_ms": round(1e3 * srt[-1], 3) if srt else None,
            "over_1ms": sum(1 for v in late if v > 1e-3),
            "over_2ms": sum(1 for v in late if v > 2e-3), "stalls": stalls,
            "steal_s": round(steal1["steal"] - steal0["steal"], 3)
            if steal0 and steal1 else None, "note": note}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="platform_probe.py")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--priority", type=int, default=30)
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    args = ap.parse_args(argv)
    print(json.dumps(probe(args.duration, args.priority, args.cpu)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
