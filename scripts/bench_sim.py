#!/usr/bin/env python3
"""Benchmark the offline simulation of one paper-impulse run (20 s at ΔT = 1 ms).

Prints the median and spread of the wall time of ``run(scenario)`` (scenario
parsing, interpreter start-up and figure writing excluded) for the fast and the
reference engine, and the CPU time, which is steadier on a shared machine.

Usage: bench_sim.py [--repeat N] [--scenario NAME]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.engine import run


def measure(scenario, engine: str, repeat: int) -> tuple[list[float], list[float]]:
    run(scenario, engine=engine)  # warm-up (imports, caches)
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        run(scenario, engine=engine)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=9)
    parser.add_argument("--scenario", default="paper-impulse")
    parser.add_argument("--controller", default="tcopc")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario).with_overrides(controller=args.controller)
    print(f"{args.scenario}/{args.controller}: {scenario.steps} steps at dt = {scenario.dt:g} s, "
          f"{len(scenario.nodes)} nodes, {args.repeat} runs each")
    medians, cpu_medians = {}, {}
    for engine in ("fast", "reference"):
        repeat = args.repeat if engine == "fast" else max(3, args.repeat // 3)
        wall, cpu = measure(scenario, engine, repeat)
        medians[engine] = statistics.median(wall)
        cpu_medians[engine] = statistics.median(cpu)
        print(f"  {engine:9s} wall median {statistics.median(wall) * 1e3:7.1f} ms "
              f"(min {min(wall) * 1e3:.1f}, max {max(wall) * 1e3:.1f}); "
              f"cpu median {statistics.median(cpu) * 1e3:.1f} ms; "
              f"{statistics.median(wall) / scenario.steps * 1e6:.2f} us/step")
    print(f"  speed-up fast vs reference: {medians['reference'] / medians['fast']:.1f}x wall, "
          f"{cpu_medians['reference'] / cpu_medians['fast']:.1f}x CPU; "
          f"target <= 200 ms: {'met' if medians['fast'] <= 0.2 else 'MISSED'}; "
          f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
