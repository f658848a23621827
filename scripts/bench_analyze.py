#!/usr/bin/env python3
"""Benchmark of ``tcopc_analyze`` on a 60 s, 1 kHz, M = 3 recording.

    scripts/bench_analyze.py [--duration 60] [--repeat 5] [--bag DIR] [--keep DIR] [--no-figures]

Synthesizes the recording once (:func:`tcopc_ros.analysis.synthetic.synthesize`:
the paper-sine scenario message by message through the nodes' own per-message
code, the remote-node models and a relay model; every topic of the full recording
(``run_network.py --record-links``): hub/state in ~10 ms batches, relay/log,
run/info and the 12 link topics, ~727 000 messages, 91 MB for 60 s) unless
``--bag`` names an existing one, then runs the complete command
``python -m tcopc_ros.cli.analyze BAG --out DIR`` (start-up, reading, checks,
report and figures) ``--repeat`` times and prints each wall time and the
median. No ROS processes are started.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_analyze.py", description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="recording length, s")
    ap.add_argument("--repeat", type=int, default=5, help="analyses to time")
    ap.add_argument("--bag", help="analyze this bag instead of synthesizing one")
    ap.add_argument("--keep", help="synthesize into this folder and keep it")
    ap.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    ap.add_argument("--no-figures", action="store_true", help="time without the figures")
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    try:
        if args.bag:
            bag = Path(args.bag)
        else:
            from tcopc_ros.analysis.synthetic import synthesize

            bag = Path(args.keep) if args.keep else work / "bag"
            if bag.exists():
                print(f"bench_analyze: reusing {bag}")
            else:
                start = time.perf_counter()
                truth = synthesize(bag, "paper-sine", duration=args.duration,
                                   storage=args.storage)
                size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
                print(f"bench_analyze: synthesized {truth.steps} steps, M = {len(truth.names)}, "
                      f"{args.storage}, {size:.0f} MB in {time.perf_counter() - start:.1f} s "
                      f"-> {bag}")
        times = []
        for k in range(args.repeat):
            out = work / f"out{k}"
            cmd = [sys.executable, "-m", "tcopc_ros.cli.analyze", str(bag), "--out", str(out),
                   "--quiet"] + (["--no-figures"] if args.no_figures else [])
            start = time.perf_counter()
            res = subprocess.run(cmd, capture_output=True, text=True)
            elapsed = time.perf_counter() - start
            if res.returncode not in (0, 1):
                sys.stderr.write(res.stderr)
                return res.returncode
            times.append(elapsed)
            print(f"bench_analyze: run {k + 1}/{args.repeat}: {elapsed:.2f} s "
                  f"(exit {res.returncode})")
        print(f"bench_analyze: median {statistics.median(times):.2f} s over {len(times)} analyses "
              f"(min {min(times):.2f} s, max {max(times):.2f} s)"
              + (" without figures" if args.no_figures else ""))
        return 0
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
