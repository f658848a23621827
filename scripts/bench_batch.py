#!/usr/bin/env python3
"""Benchmark the batch engine: many Table I-sized runs on every core (not a test).

Builds ``--runs`` variations of a paper scenario (each node's impedance
coefficients scaled by U(0.5, 1.5), its round-trip delay ``a`` by U(0.5, 2) and a
forward split U(0.3, 0.7)), then, per controller, evaluates them with
``tcopc_ros.sim.batch.run_batch`` in a standard-library process pool, one chunk of
runs per task, and prints the wall time, runs/s, the CPU time of each phase
(scenario parsing, node discretization and schedules, stepping) and, for
comparison, one single run of the fast engine (``scripts/bench_sim.py``'s figure).
The machine is shared: the load average is printed before and after.

Usage: bench_batch.py [--runs N] [--duration S] [--controllers tcopc,tdpa,none]
                      [--workers N] [--chunk N] [--scenario NAME] [--seed N]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy: tiny matrices only

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

from tcopc_ros.scenario import load_scenario, parse_scenario  # noqa: E402
from tcopc_ros.sim.batch import run_batch  # noqa: E402
from tcopc_ros.sim.engine import run  # noqa: E402
from tcopc_ros.sim.summary import summarize  # noqa: E402

#: Table I's node impedances as (m, b, k) of ``m s + b + k/s``.
TABLE_I = ((10.0, 5.0, 400.0), (-10.0, -5.0, -400.0), (-20.0, -10.0, -800.0))


def variations(base: str, runs: int, duration: float, seed: int) -> list[dict]:
    """Scenario mappings with varied impedances and delays (plain data for the workers)."""
    rng = np.random.default_rng(seed)
    source = load_scenario(base).source
    out = []
    for _ in range(runs):
        raw = dict(source, duration=duration)
        nodes = []
        for node, (m, b, k) in zip(source["nodes"], TABLE_I):
            m, b, k = (v * rng.uniform(0.5, 1.5) for v in (m, b, k))
            delay = dict(node["delay"], a=float(node["delay"]["a"] * rng.uniform(0.5, 2.0)),
                         split=float(rng.uniform(0.3, 0.7)))
            nodes.append(dict(node, impedance=f"{m:.6g}*s + {b:.6g} + {k:.6g}/s", delay=delay))
        raw["nodes"] = nodes
        out.append(raw)
    return out


def evaluate(task: tuple[list[dict], str]) -> dict:
    """Worker: parse and run one chunk; CPU seconds per phase."""
    raws, controller = task
    c0 = time.process_time()
    scenarios = []
    for raw in raws:
        raw = dict(raw, controller=dict(raw.get("controller", {}), kind=controller))
        scenarios.append(parse_scenario(raw))
    c1 = time.process_time()
    summaries = run_batch(scenarios, max_batch=len(scenarios))
    c2 = time.process_time()
    return {"runs": len(summaries), "parse_cpu": c1 - c0, "batch_cpu": c2 - c1,
            "diverged": sum(s["diverged"] for s in summaries),
            "braked_fraction": statistics.median(s["braked_fraction"] for s in summaries)}


def single_run(raw: dict, controller: str, repeat: int = 3) -> float:
    """Median wall time of one fast-engine run plus its summary, s."""
    sc = parse_scenario(dict(raw, controller=dict(raw.get("controller", {}), kind=controller)))
    summarize(run(sc))
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        summarize(run(sc))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--controllers", default="tcopc,tdpa,none")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--chunk", type=int, default=0,
                        help="runs per task (default: runs / workers)")
    parser.add_argument("--scenario", default="paper-impulse")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    raws = variations(args.scenario, args.runs, args.duration, args.seed)
    chunk = args.chunk or -(-args.runs // args.workers)
    chunks = [raws[i:i + chunk] for i in range(0, len(raws), chunk)]
    print(f"{args.runs} runs of {args.scenario} ({args.duration:g} s at "
          f"{load_scenario(args.scenario).dt:g} s, {len(TABLE_I)} nodes, impedances and "
          f"delays varied), {args.workers} workers, {len(chunks)} chunks of <= {chunk}; "
          f"load average {os.getloadavg()[0]:.2f}")
    total_wall = 0.0
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for controller in args.controllers.split(","):
            t0 = time.perf_counter()
            parts = list(pool.map(evaluate, [(c, controller) for c in chunks]))
            wall = time.perf_counter() - t0
            total_wall += wall
            runs = sum(p["runs"] for p in parts)
            parse = sum(p["parse_cpu"] for p in parts)
            batch = sum(p["batch_cpu"] for p in parts)
            single = single_run(raws[0], controller)
            diverged = sum(p["diverged"] for p in parts)
            braked = statistics.median(p["braked_fraction"] for p in parts)
            print(f"  {controller:6s} {wall:7.2f} s wall, {runs / wall:7.1f} runs/s "
                  f"(single run {single * 1e3:.0f} ms: {1 / single:.1f} runs/s); CPU: parse "
                  f"{parse:.1f} s, batch {batch:.1f} s (slowest worker "
                  f"{max(p['parse_cpu'] + p['batch_cpu'] for p in parts):.1f} s); diverged "
                  f"{diverged}, median braked fraction {braked:.3f}")
    print(f"  all controllers {total_wall:.2f} s wall; load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
