#!/usr/bin/env python3
"""Regenerate the figures the docs print and diff them against the printed digits.

Runs every study and script the docs name for their tables (``docs/robustness.md``,
``docs/baselines.md``, ``docs/usable.md``, ``docs/sensitivity.md``, ``docs/results.md``,
``docs/comparison_table.md``), exactly as the docs give the commands, into ``--out``. Then,
for every table row of those pages whose label (its leading text cells: a variant, a family
and variant, a case) is also the label of a row the regenerated outputs print, checks each
number of the doc's row against the numbers of the regenerated row at the doc's printed
precision (``0.48`` is ±0.005, ``1.5e5`` ±5e3, ``1.3 kN`` ±50 N; the complement ``100 − p``
of a percentage counts, for "diverged" against "stable"). Prints, per page, the rows
checked and every number that does not match; rows with no regenerated counterpart (the
doc's own reference tables, transposed summaries) are counted as not checked.

    python scripts/check_doc_figures.py --out out/docs-check            # everything, ~30 min
    python scripts/check_doc_figures.py --out out/docs-check --only robustness,results
    python scripts/check_doc_figures.py --out out/docs-check --reuse    # compare only

Exit status: 0 every checked number matches, 1 some do not, 2 bad arguments or a failed
command. Not a test (it takes tens of minutes): run it after a change that could move a
number; issue 24 ran it (docs/models.md).
"""

from __future__ import annotations

import argparse
import math
import re
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Job:
    """Commands (run from the repository root, ``{out}`` the job's folder), the pages whose
    tables they regenerate and the tables the docs derive from the study's results (the
    name of a function below, which writes them into the job's folder as markdown)."""

    commands: tuple[str, ...]
    pages: tuple[str, ...]
    derived: tuple[str, ...] = ()


def _results(folder: Path, columns: list[str]) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(folder / "study" / "results.parquet", columns=columns).to_pylist()


def _median(values) -> float:
    import numpy as np

    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(values)) if values else math.nan


def bounds_tables(folder: Path) -> str:
    """docs/robustness.md's bound sweep: stable share and median carried deficit per bound
    and policy, over the first 20 networks and over all."""
    rows = _results(folder, ["replicate", "variant", "controller.alpha_max", "diverged",
                             "uncompensated_deficit"])
    bounds = sorted({r["controller.alpha_max"] for r in rows})
    out = []
    for first in (20, None):
        chosen = [r for r in rows if first is None or r["replicate"] < first]
        out.append("| alpha_max, N·s/m | " + " | ".join(f"{b:g}" for b in bounds) + " |")
        for policy in ("carry", "redistribute"):
            cells_s, cells_d = [], []
            for b in bounds:
                runs = [r for r in chosen if r["variant"] == policy
                        and r["controller.alpha_max"] == b]
                stable = sum(not r["diverged"] for r in runs) / len(runs)
                cells_s.append(f"{100 * stable:.4g} %")
                cells_d.append(f"{_median(r['uncompensated_deficit'] for r in runs):.4g}")
            out.append(f"| stable, {policy} | " + " | ".join(cells_s) + " |")
            out.append(f"| median carried deficit, {policy} | " + " | ".join(cells_d) + " |")
    return "\n".join(out) + "\n"


def peak_force_table(folder: Path) -> str:
    """docs/usable.md's largest damping forces: per variant the median, 10 % and 90 %
    points and the least of ``peak_force_modification``, and the shares within 40 N, 1 kN."""
    import numpy as np

    rows = _results(folder, ["variant", "peak_force_modification"])
    out = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        force = np.array([r["peak_force_modification"] for r in rows
                          if r["variant"] == variant
                          and r["peak_force_modification"] is not None], dtype=float)
        force = force[np.isfinite(force)]
        if force.size == 0:
            continue
        out.append(f"| {variant} | {np.median(force):.6g} | {np.percentile(force, 10):.6g} | "
                   f"{np.percentile(force, 90):.6g} | {force.min():.6g} | "
                   f"{100 * np.mean(force <= 40):.4g} % | {100 * np.mean(force <= 1e3):.4g} % |")
    return "\n".join(out) + "\n"


JOBS: dict[str, Job] = {
    "robustness": Job(("tcopc_study --study studies/robustness.yaml --out {out}/study "
                       "--no-figures",), ("robustness.md",)),
    "bounds": Job(("tcopc_study --study studies/bounds.yaml --out {out}/study --no-figures",),
                  ("robustness.md",), ("bounds_tables",)),
    "baselines": Job(("tcopc_study --study studies/baselines.yaml --out {out}/study "
                      "--no-figures",), ("baselines.md",)),
    "baselines-perturbed": Job(("tcopc_study --study studies/baselines-perturbed.yaml "
                                "--runs 100 --out {out}/study --no-figures",),
                               ("baselines.md",)),
    "usable": Job(("tcopc_study --study studies/usable.yaml --out {out}/study --runs 200 "
                   "--no-figures",
                   "python scripts/usable_figure.py --results {out}/study",
                   "python scripts/usable_figure.py --results {out}/study "
                   "--reference tdpa-dev40"), ("usable.md",), ("peak_force_table",)),
    "model_error": Job(("tcopc_study --study studies/model_error.yaml --out {out}/study "
                        "--runs 200 --no-figures",
                        "python scripts/usable_figure.py --results {out}/study"),
                       ("usable.md",)),
    "sensitivity-q": Job(("tcopc_study --study studies/robustness.yaml --perturb 5 "
                          "--perturb-path controller.q[*] --out {out}/study --no-figures",),
                         ("sensitivity.md",)),
    "sensitivity-gain": Job(("tcopc_study --study studies/robustness.yaml --perturb 5 "
                             "--perturb-path input.gain --out {out}/study --no-figures",),
                            ("sensitivity.md",)),
    "results": Job(("python scripts/reproduce_paper.py --out {out}/paper --no-sweep",),
                   ("results.md", "comparison_table.md")),
}

_NUMBER = re.compile(r"(?<![\w.])[-−]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+−]?\d+)?"
                     r"(?:\s?(?P<prefix>[kM])(?=[NJWs]))?")


@dataclass(frozen=True)
class Number:
    value: float
    tolerance: float    #: half a unit of the last printed digit
    text: str


def numbers(cell: str) -> list[Number]:
    """The numbers a table cell prints, with their printed precision."""
    out = []
    for match in _NUMBER.finditer(cell.replace("**", "")):
        text = match.group(0)
        core = text.split()[0] if " " in text else text
        prefix = match.group("prefix")
        if prefix and core.endswith(prefix):
            core = core[:-1]
        core = core.replace("−", "-")
        try:
            value = float(core)
        except ValueError:
            continue
        scale = {"k": 1e3, "M": 1e6}.get(prefix or "", 1.0)
        mantissa, _, exponent = core.lower().partition("e")
        decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
        unit = 10.0 ** (-decimals + (int(exponent) if exponent else 0))
        if "." not in mantissa:     # 1070 may be 1068 printed to 3 digits
            trailing = len(mantissa) - len(mantissa.rstrip("0"))
            if mantissa.strip("-0"):
                unit *= 10.0 ** trailing
        out.append(Number(value * scale, 0.5 * unit * scale, text))
    return out


def _label(cells: list[str]) -> tuple[str, ...]:
    """The leading cells without a number: a row's name (markup, units in parentheses out)."""
    key = []
    for cell in cells:
        clean = re.sub(r"\s*\(.*?\)", "", cell.replace("**", "").replace("`", "")).strip()
        if not clean or numbers(clean):
            break
        key.append(clean.lower())
    return tuple(key)


def tables(text: str):
    """``(label, data cells)`` of every markdown table row of a text."""
    for line in text.splitlines():
        line = line.strip()
        if not line.startswith("|") or set(line) <= set("|-: "):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        label = _label(cells)
        if label:
            yield label, cells[len(label):]


def regenerated_rows(folder: Path) -> dict[tuple[str, ...], list[Number]]:
    """Every row the job's outputs print (report.md files and saved tool outputs)."""
    rows: dict[tuple[str, ...], list[Number]] = {}
    for path in sorted(folder.rglob("*.md")):
        for label, cells in tables(path.read_text(encoding="utf-8")):
            found = rows.setdefault(label, [])
            for cell in cells:
                for number in numbers(cell):
                    found.append(number)
                    if "%" in cell:     # "diverged" is 100 − "stable"
                        found.append(Number(100.0 - number.value, number.tolerance,
                                            f"100-{number.text}"))
    return rows


def matches(doc: Number, candidates: list[Number]) -> bool:
    return any(abs(doc.value - c.value) <= doc.tolerance + c.tolerance
               + 1e-9 * abs(doc.value) for c in candidates) or (
        math.isinf(doc.value) and any(math.isinf(c.value) for c in candidates))


def check_page(page: Path, rows: dict) -> tuple[int, int, int, list[str]]:
    """``(rows checked, numbers checked, rows not checked, mismatches)`` of one doc page."""
    checked = counted = skipped = 0
    bad = []
    for label, cells in tables(page.read_text(encoding="utf-8")):
        candidates = rows.get(label)
        if candidates is None:
            skipped += 1
            continue
        checked += 1
        for cell in cells:
            for number in numbers(cell):
                counted += 1
                if not matches(number, candidates):
                    bad.append(f"{page.name}: row {' | '.join(label)}: {number.text!r} "
                               f"(in {cell!r}) not among the regenerated numbers")
    return checked, counted, skipped, bad


def run_job(name: str, job: Job, out: Path) -> None:
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    for index, command in enumerate(job.commands):
        argv = shlex.split(command.format(out=folder))
        if argv[0] == "python":
            argv[0] = sys.executable
        elif (BIN / argv[0]).exists():
            argv[0] = str(BIN / argv[0])
        start = time.monotonic()
        print(f"check_doc_figures: {name}: {command.format(out=folder)}", file=sys.stderr,
              flush=True)
        done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
        (folder / f"stdout-{index}.md").write_text(done.stdout, encoding="utf-8")
        if done.returncode != 0:
            raise SystemExit(f"check_doc_figures: {name}: exit {done.returncode}: "
                             f"{done.stderr.strip().splitlines()[-1:]}")
        print(f"check_doc_figures: {name}: done in {time.monotonic() - start:.0f} s",
              file=sys.stderr, flush=True)


def derive(name: str, job: Job, out: Path) -> None:
    """Write the job's derived tables (from the study's results) into its folder."""
    for function in job.derived:
        (out / name / f"{function}.md").write_text(globals()[function](out / name),
                                                   encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the regenerated outputs")
    ap.add_argument("--only", help="comma-separated jobs: " + ", ".join(JOBS))
    ap.add_argument("--reuse", action="store_true", help="compare the outputs already in --out")
    args = ap.parse_args(argv)
    names = args.only.split(",") if args.only else list(JOBS)
    unknown = [n for n in names if n not in JOBS]
    if unknown:
        print(f"check_doc_figures: error: --only: expected jobs among {', '.join(JOBS)}, "
              f"got {', '.join(unknown)}", file=sys.stderr)
        return 2
    if not args.reuse:
        for name in names:
            run_job(name, JOBS[name], args.out)
    pages: dict[str, dict] = {}
    for name in names:
        derive(name, JOBS[name], args.out)
        for page in JOBS[name].pages:
            rows = pages.setdefault(page, {})
            for label, found in regenerated_rows(args.out / name).items():
                rows.setdefault(label, []).extend(found)
    failed = 0
    for page, rows in pages.items():
        checked, counted, skipped, bad = check_page(ROOT / "docs" / page, rows)
        print(f"{page}: {checked} rows checked ({counted} numbers), {skipped} rows without a "
              f"regenerated counterpart, {len(bad)} numbers differ")
        for line in bad:
            print(f"  {line}")
        failed += len(bad)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
