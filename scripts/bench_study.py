#!/usr/bin/env python3
"""Benchmark studies end to end: fresh ``tcopc_study`` processes, wall time from the shell.

Two workloads (each a fresh process, interpreter start, imports, parsing, the runs on
every core, the tables and report written; figures off):

- ``tablei``: 1000 Table-I-size runs — the paper's impulse scenario (three nodes, 20 s
  at 1 ms) with each node's m, b, k drawn log-uniform around Table I (a factor 2 either
  way), its sign kept, the mean round-trip delay 0.025–0.3 s and the forward split
  0.3–0.7; TCoPC (exact). Written to a temporary study file.
- ``robustness``: ``studies/robustness.yaml`` in full (1000 networks × 5 variants).

Each with the model memo empty (``cold``: every node discretized during the run) and
as a user's would be after a first run (``warm``). Prints the median and spread of
``--repeat`` processes and the load average (the machine is shared). Not a test: it
asserts nothing.

Usage: bench_study.py [--workload tablei|robustness|both] [--memo cold|warm|both]
                      [--repeat N] [--workers N]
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

import yaml

ROOT = Path(__file__).resolve().parents[1]
#: Goals of issue 15 (wall time on 2 cores, process start included).
GOALS = {"tablei": 5.0, "robustness": 60.0}

TABLE_I_STUDY = {
    "name": "tablei-1000",
    "description": "1000 Table-I-size runs (bench_study.py)",
    "base": "paper-impulse",
    "runs": 1000,
    "seed": 20261218,
    "variants": {"tcopc": {"controller.kind": "tcopc", "controller.solver": "exact"}},
    "vary": {
        "nodes[*].impedance.m": {"loguniform": [5.0, 40.0]},
        "nodes[*].impedance.b": {"loguniform": [2.5, 20.0]},
        "nodes[*].impedance.k": {"loguniform": [200.0, 1600.0]},
        "nodes[*].impedance.sign": {"choice": [1, -1]},
        "nodes[*].delay.a": {"uniform": [0.025, 0.3]},
        "nodes[*].delay.split": {"uniform": [0.3, 0.7]},
    },
}


def time_study(study: Path, workers: int | None, repeat: int, cold: bool) -> list[float]:
    exe = Path(sys.executable).with_name("tcopc_study")
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            out = Path(tmp) / f"out{i}"
            out.mkdir()
            cmd = [str(exe), "--study", str(study), "--out", str(out), "--no-figures"]
            if workers:
                cmd += ["--workers", str(workers)]
            env = dict(os.environ)
            if cold:       # an empty model memo: every node discretized in the run
                env["TCOPC_MODEL_CACHE"] = str(Path(tmp) / f"models{i}")
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           env=env)
            times.append(time.perf_counter() - t0)
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workload", choices=("tablei", "robustness", "both"), default="both")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workers", type=int, help="worker processes (default: every core)")
    parser.add_argument("--memo", choices=("warm", "cold", "both"), default="both",
                        help="the model memo as the user's (warm: the nodes seen before) or "
                             "empty (cold: every node discretized during the run)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        studies = {}
        if args.workload in ("tablei", "both"):
            path = Path(tmp) / "tablei.yaml"
            path.write_text(yaml.safe_dump(TABLE_I_STUDY), encoding="utf-8")
            studies["tablei"] = path
        if args.workload in ("robustness", "both"):
            studies["robustness"] = ROOT / "studies" / "robustness.yaml"
        memos = ("cold", "warm") if args.memo == "both" else (args.memo,)
        for (name, path), memo in ((item, memo) for item in studies.items() for memo in memos):
            load = os.getloadavg()[0]
            times = time_study(path, args.workers, args.repeat, memo == "cold")
            median = statistics.median(times)
            print(f"{name:10s} memo {memo}, {len(times)} fresh processes: wall median "
                  f"{median:.2f} s "
                  f"(min {min(times):.2f}, max {max(times):.2f}); goal <= {GOALS[name]:g} s: "
                  f"{'met' if median <= GOALS[name] else 'MISSED'}; load average "
                  f"{load:.2f} -> {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
