#!/usr/bin/env python3
"""Reproduce the paper's offline results: cases, comparison table, Q overlay, sweep.

Usage: reproduce_paper.py --out DIR [--no-sweep] [--docs DOCS_DIR]
Writes DIR/<case>/{summary.json,*.png}, DIR/comparison.{md,json}, DIR/q_cases.png,
DIR/sweep.{png,json}; with --docs also copies the headline figures and tables there.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from tcopc_ros.console import fail, make_output_dir
from tcopc_ros.errors import ConfigError
from tcopc_ros.sim import experiments as ex
from tcopc_ros.sim.summary import write_json


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--no-sweep", action="store_true")
    parser.add_argument("--docs", help="also refresh the figures and tables in this docs folder")
    args = parser.parse_args()
    try:
        out = make_output_dir(args.out)
    except ConfigError as exc:
        fail("reproduce_paper", exc)
    start = time.monotonic()
    results, summaries = {}, []
    for k, case in enumerate(ex.PAPER_CASES, start=1):
        result, summary = ex.run_case(case, out / case.slug)
        results[case.slug] = result
        summaries.append(summary)
        verdict = "DIVERGED" if summary["diverged"] else "stable"
        print(f"[{k:2d}/{len(ex.PAPER_CASES)}] {case.slug:28s} {verdict:8s} "
              f"min E = {summary['min_energy']:.3g} J, shares = "
              f"{', '.join(f'{x:.4g}' for x in summary['dissipation_share'])} "
              f"({time.monotonic() - start:.0f} s)", flush=True)
    rows = ex.comparison_rows(summaries)
    table = ex.comparison_markdown(rows)
    (out / "comparison.md").write_text(table, encoding="utf-8")
    write_json(out / "comparison.json", {"rows": rows})
    q_results = {label: results[slug] for label, slug in zip(
        ex.Q_CASES, ("sine-tcopc-q-identity", "sine-tcopc-q-node2-low", "sine-tcopc-q-node2-high"))}
    ex.write_q_overlay(q_results, out / "q_cases.png")
    if not args.no_sweep:
        print("sweep of the open modelling choices (omega_f, delay split, dt):", flush=True)
        sweep_rows = ex.sweep(progress=lambda line: print("  " + line, flush=True))
        write_json(out / "sweep.json", {"rows": sweep_rows})
        ex.write_sweep_figure(sweep_rows, out / "sweep.png")
    if args.docs:
        docs = Path(args.docs)
        figures = docs / "figures"
        figures.mkdir(parents=True, exist_ok=True)
        for slug in ("impulse-tcopc", "impulse-none", "sine-tcopc-q-identity"):
            for name in ("states.png", "energy.png", "alpha.png", "forces.png", "dissipation.png"):
                shutil.copy(out / slug / name, figures / f"{slug}-{name}")
        for name in ("q_cases.png", "sweep.png"):
            if (out / name).exists():
                shutil.copy(out / name, figures / name)
        shutil.copy(out / "comparison.md", docs / "comparison_table.md")
    print(table)
    print(f"reproduce_paper: results in {out} (open {out / 'comparison.md'} and the PNGs) "
          f"in {time.monotonic() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
