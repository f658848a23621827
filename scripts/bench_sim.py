#!/usr/bin/env python3
"""Benchmark offline runs: one paper-impulse run (20 s at ΔT = 1 ms) and a fresh tcopc_sim.

Prints, for the compiled and the reference engine, the median and spread of the wall
time of ``run(scenario)`` after a warm-up (scenario parsing, interpreter start-up and
figures excluded) and its CPU time (steadier on a shared machine); then the wall time
of fresh ``tcopc_sim --scenario NAME --no-figures`` processes (interpreter start, imports,
the kernel and model caches loaded, the run, summary.json written). The load average
is printed: the machine is shared. Not a test: it asserts nothing.

Usage: bench_sim.py [--repeat N] [--scenario NAME] [--controller KIND] [--processes N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.engine import run

#: Goals of issue 15 (a median after warm-up; a fresh process).
GOAL_RUN_S = 0.005
GOAL_PROCESS_S = 2.0


def measure(scenario, engine: str, repeat: int) -> tuple[list[float], list[float]]:
    run(scenario, engine=engine)  # warm-up (imports, caches, compilation)
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        run(scenario, engine=engine)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def fresh_processes(name: str, count: int) -> list[float]:
    """Wall time of ``count`` fresh tcopc_sim processes, s."""
    exe = Path(sys.executable).with_name("tcopc_sim")
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(count + 1):
            out = Path(tmp) / f"run{i}"
            t0 = time.perf_counter()
            subprocess.run([str(exe), "--scenario", name, "--no-figures", "--out", str(out)],
                           check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            if i:                       # the first one may fill the model memo
                times.append(time.perf_counter() - t0)
    return times


def spread(values: list[float], scale: float, unit: str) -> str:
    return (f"median {statistics.median(values) * scale:7.2f} {unit} "
            f"(min {min(values) * scale:.2f}, max {max(values) * scale:.2f})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=21)
    parser.add_argument("--scenario", default="paper-impulse")
    parser.add_argument("--controller", default="tcopc")
    parser.add_argument("--processes", type=int, default=5,
                        help="fresh tcopc_sim processes to time (0: none)")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario).with_overrides(controller=args.controller)
    print(f"{args.scenario}/{args.controller}: {scenario.steps} steps at dt = {scenario.dt:g} s, "
          f"{len(scenario.nodes)} nodes; load average {os.getloadavg()[0]:.2f}")
    medians = {}
    for engine in ("compiled", "reference"):
        repeat = args.repeat if engine == "compiled" else 3
        wall, cpu = measure(scenario, engine, repeat)
        medians[engine] = statistics.median(wall)
        print(f"  {engine:9s} {repeat:2d} runs: wall {spread(wall, 1e3, 'ms')}; "
              f"cpu {spread(cpu, 1e3, 'ms')}; "
              f"{statistics.median(wall) / scenario.steps * 1e9:.0f} ns/step")
    print(f"  compiled vs reference: {medians['reference'] / medians['compiled']:.0f}x; goal "
          f"<= {GOAL_RUN_S * 1e3:g} ms: {'met' if medians['compiled'] <= GOAL_RUN_S else 'MISSED'}")
    if args.processes:
        times = fresh_processes(args.scenario, args.processes)
        print(f"  fresh tcopc_sim --no-figures, {len(times)} processes: wall "
              f"{spread(times, 1, 's')}; goal <= {GOAL_PROCESS_S:g} s: "
              f"{'met' if statistics.median(times) <= GOAL_PROCESS_S else 'MISSED'}")
    print(f"  load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
