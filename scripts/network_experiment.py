#!/usr/bin/env python3
"""The paper's experiment on the distributed ROS 2 network, into one output folder.

Runs, one after the other, with scripts/run_network.py's runner:

    impulse-tcopc        paper-impulse, TCoPC            (stability test, stabilized)
    impulse-none         paper-impulse, no stabilizer    (diverges: detected and reported)
    sine-q-1-1-1         paper-sine, Q = diag(1, 1, 1)   (distribution test)
    sine-q-1-1e-4-1      paper-sine, Q = diag(1, 1e-4, 1)
    sine-q-1-1e4-1       paper-sine, Q = diag(1, 1e4, 1)

Each case is a complete run folder (bag/, logs/, params/, run.json). ``experiment.json``
summarises them (status, minimum energy, dissipated energy and its share per node read
back from the recording). The folder is printed on the last line.

    scripts/network_experiment.py [--out DIR] [--duration S] [--rate HZ]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from tcopc_ros.ros.bagread import read_recording
from tcopc_ros.ros.runner import build_parser, run

CASES = [
    ("impulse-tcopc", "paper-impulse", "tcopc", None),
    ("impulse-none", "paper-impulse", "none", None),
    ("sine-q-1-1-1", "paper-sine", "tcopc", "1,1,1"),
    ("sine-q-1-1e-4-1", "paper-sine", "tcopc", "1,1e-4,1"),
    ("sine-q-1-1e4-1", "paper-sine", "tcopc", "1,1e4,1"),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="network_experiment.py", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="output folder (default out/network-<time>)")
    ap.add_argument("--duration", type=float, default=None,
                    help="run length of every case, s (default: the scenario's, 20 s)")
    ap.add_argument("--rate", type=float, default=None)
    ap.add_argument("--rt-priority", type=int, default=10)
    ap.add_argument("--quiet", action="store_true", help="no progress lines from the runs")
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    out = Path(args.out) if args.out else root / "out" / f"network-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    worst = 0
    for case, scenario, controller, q in CASES:
        print(f"== {case}: {scenario}, controller {controller}" + (f", Q = diag({q})" if q else ""),
              flush=True)
        cli = ["--scenario", scenario, "--controller", controller, "--out", str(out / case),
               "--rt-priority", str(args.rt_priority)] + (["--quiet"] if args.quiet else [])
        if q:
            cli += ["--q", q]
        if args.duration:
            cli += ["--duration", str(args.duration)]
        if args.rate:
            cli += ["--rate", str(args.rate)]
        code = run(build_parser().parse_args(cli), argv0=f"network_experiment[{case}]")
        worst = max(worst, code)
        entry = {"exit_code": code}
        try:
            entry.update(json.loads((out / case / "run.json").read_text()))
            st = read_recording(out / case / "bag").state
            dissipated = st["dissipated"][-1]
            total = float(dissipated.sum())
            entry["dissipated"] = dissipated.tolist()
            entry["dissipated_share"] = (dissipated / total).tolist() if total > 0 else None
            entry["energy_min_recorded"] = float(np.min(st["energy"]))
            entry["final_speed"] = float(np.abs(st["output"][-1]).max())
        except (OSError, ValueError, KeyError) as exc:
            entry["error"] = f"{type(exc).__name__}: {exc}"
        results[case] = entry
    (out / "experiment.json").write_text(json.dumps(results, indent=2), encoding="utf-8")
    print("\ncase               status      min energy [J]   dissipated share per node")
    for case, e in results.items():
        share = e.get("dissipated_share")
        share_s = ", ".join(f"{s:.4f}" for s in share) if share else "-"
        emin = e.get("energy_min_recorded")
        print(f"{case:18s} {e.get('status', '?'):11s} "
              f"{emin if emin is None else format(emin, '.3g'):>14}   {share_s}")
    print(f"network experiment written to {out}")
    return worst


if __name__ == "__main__":
    sys.exit(main())
