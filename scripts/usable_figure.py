#!/usr/bin/env python3
"""The device-limits study's Pareto figure and the issue's moonshot figures.

    python scripts/usable_figure.py --results out/usable [--png docs/figures/usable.png]
    python scripts/usable_figure.py --results out/model_error --png docs/figures/model_error.png \
        --title "Hub model error (studies/model_error.yaml)"

Reads ``results.parquet`` of ``tcopc_study --study studies/usable.yaml`` and prints, per
variant over every network of every family: the share that stayed stable, the median held
fraction, the median worst sync error, the share whose carried deficit is at most 1 % of the
operator's work, and the share of networks on which it tracks better than the reference (the
study's first variant, ``tdpa``; a diverged run tracks worse than a stable one). Then the
moonshot: a variant with deficit <= 1 % on every network, hub held <= 10 % of the steps
(median) and better tracking than the reference on >= 50 % of the networks (``--reference``
names another variant, e.g. TDPA on the same device). The PNG plots median held fraction
against median sync error, coloured by the median deficit: per variant over all networks, and
per family and variant.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path


def _rows(results: Path) -> list[dict]:
    import pyarrow.parquet as pq

    columns = ["family", "run", "variant", "diverged", "braked_fraction", "sync_error_worst",
               "deficit_relative"]
    return pq.read_table(results / "results.parquet", columns=columns).to_pylist()


def _median(values: list[float]) -> float:
    values = sorted(v for v in values if v is not None and not math.isnan(v))
    if not values:
        return math.nan
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])


def _sync(row: dict) -> float:
    """A diverged run tracks worse than any stable one."""
    return math.inf if row["diverged"] else float(row["sync_error_worst"])


def figures(rows: list[dict], reference: str | None = None
            ) -> tuple[list[str], dict[str, dict[str, float]]]:
    """Per variant (in the study's order) the printed figures; tracking is compared with
    ``reference`` (default: the study's first variant)."""
    order: list[str] = []
    by_variant: dict[str, list[dict]] = defaultdict(list)
    by_key: dict[tuple, dict] = {}
    for row in rows:
        if row["variant"] not in by_variant:
            order.append(row["variant"])
        by_variant[row["variant"]].append(row)
        by_key[(row["family"], row["run"], row["variant"])] = row
    reference = reference or order[0]
    if reference not in by_variant:
        print(f"usable_figure: error: --reference: expected one of the study's variants "
              f"({', '.join(order)}), got {reference!r}", file=sys.stderr)
        raise SystemExit(2)
    out = {}
    for variant in order:
        vrows = by_variant[variant]
        n = len(vrows)
        better = 0
        for row in vrows:
            ref = by_key.get((row["family"], row["run"], reference))
            better += ref is not None and _sync(row) < _sync(ref)
        deficit = [r["deficit_relative"] for r in vrows]
        out[variant] = {
            "networks": n,
            "stable": sum(not r["diverged"] for r in vrows) / n,
            "braked": _median([r["braked_fraction"] for r in vrows]),
            "sync_error": _median([r["sync_error_worst"] for r in vrows]),
            "deficit_ok": sum(d is not None and d <= 0.01 for d in deficit) / n,
            "deficit": _median([d for d in deficit if d is not None]),
            "better_than_reference": better / n,
        }
    return order, out


def pareto_png(rows: list[dict], path: Path,
               title: str = "Device limits (studies/usable.yaml)") -> None:
    """Median held fraction against median sync error, coloured by the median deficit: one
    labelled point per variant over every network (left), one per family and variant with
    the family as the marker (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    def point(group: list[dict]) -> tuple[float, float, float]:
        deficit = _median([r["deficit_relative"] for r in group
                           if r["deficit_relative"] is not None])
        return (100 * _median([r["braked_fraction"] for r in group]),
                _median([r["sync_error_worst"] for r in group]), max(1e-6, deficit))

    by_variant: dict[str, list[dict]] = defaultdict(list)
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        by_variant[row["variant"]].append(row)
        cells[(row["family"], row["variant"])].append(row)
    overall = {v: point(g) for v, g in by_variant.items()}
    per_cell = {k: point(g) for k, g in cells.items()}
    top = max(c for _, _, c in [*overall.values(), *per_cell.values()])
    norm = LogNorm(vmin=1e-6, vmax=max(top, 1e-5))
    fig, (left, right) = plt.subplots(1, 2, figsize=(15, 6.6), sharey=True)
    sc = None
    for x, y, c in overall.values():
        sc = left.scatter([x], [y], c=[c], cmap="viridis", norm=norm, s=52, edgecolors="k",
                          linewidths=0.4)
    for x, y, names in _label_groups({v: (x, y) for v, (x, y, _) in overall.items()}):
        left.annotate("\n".join(names), (x, y), fontsize=6.5, xytext=(6, 0),
                      textcoords="offset points", va="center", linespacing=1.1)
    left.set_title("per variant, all networks", fontsize=9)
    markers = "osD^vP*X"
    families = sorted({f for f, _ in cells})
    for k, family in enumerate(families):
        pts = [p for (f, _), p in per_cell.items() if f == family]
        right.scatter([p[0] for p in pts], [p[1] for p in pts], c=[p[2] for p in pts],
                      cmap="viridis", norm=norm, s=30, marker=markers[k % len(markers)],
                      edgecolors="k", linewidths=0.3, label=family)
    right.legend(fontsize=7, loc="upper right", title="family", title_fontsize=7)
    right.set_title("per family and variant", fontsize=9)
    for ax in (left, right):
        ax.set_yscale("log")
        ax.set_xlabel("hub held, median % of the steps")
        ax.axvline(10, color="0.5", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
    left.set_ylabel("worst sync error, median (m)")
    fig.colorbar(sc, ax=[left, right], label="carried deficit / operator's work, median "
                 "(1e-6: none)", fraction=0.03, pad=0.01)
    fig.suptitle(f"{title}: lower left is better", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _label_groups(points: dict[str, tuple[float, float]], held: float = 8.0,
                  decades: float = 0.15) -> list[tuple[float, float, list[str]]]:
    """Variants whose points nearly coincide (within ``held`` percentage points and
    ``decades`` of sync error of a group's first point) labelled once, their names stacked
    (top to bottom as their points), right of the group's rightmost point and at its
    geometric-mean height: ``(x, y, names)``."""
    groups: list[list[tuple[str, float, float]]] = []
    for name, (x, y) in sorted(points.items(), key=lambda item: item[1]):
        y = max(y, 1e-12)
        for group in groups:
            _, gx, gy = group[0]
            if abs(gx - x) <= held and abs(math.log10(gy) - math.log10(y)) <= decades:
                group.append((name, x, y))
                break
        else:
            groups.append([(name, x, y)])
    out = []
    for group in groups:
        group.sort(key=lambda member: -member[2])
        height = 10 ** (sum(math.log10(y) for _, _, y in group) / len(group))
        out.append((max(x for _, x, _ in group), height, [name for name, _, _ in group]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", required=True, type=Path, help="the study's --out folder")
    ap.add_argument("--png", type=Path, help="write the Pareto figure here")
    ap.add_argument("--title", default="Device limits (studies/usable.yaml)",
                    help="the figure's title (the study)")
    ap.add_argument("--reference", help="the variant tracking is compared with (default: the "
                    "study's first; e.g. tdpa-dev40 for the same device)")
    args = ap.parse_args(argv)
    if not (args.results / "results.parquet").is_file():
        print(f"usable_figure: error: --results: expected a study folder with results.parquet, "
              f"got {str(args.results)!r}", file=sys.stderr)
        return 2
    rows = _rows(args.results)
    order, table = figures(rows, args.reference)
    reference = args.reference or order[0]
    print(f"| variant | networks | stable % | held (median) | sync error (median, m) | "
          f"deficit <= 1 % of work | deficit (median) | tracks better than {reference} |")
    print("|---|---|---|---|---|---|---|---|")
    for variant in order:
        f = table[variant]
        print(f"| {variant} | {f['networks']} | {100 * f['stable']:.1f} | "
              f"{100 * f['braked']:.1f} % | {f['sync_error']:.3g} | "
              f"{100 * f['deficit_ok']:.1f} % | {100 * f['deficit']:.3g} % | "
              f"{100 * f['better_than_reference']:.1f} % |")
    hits = [v for v in order if table[v]["deficit_ok"] == 1.0 and table[v]["braked"] <= 0.10
            and table[v]["better_than_reference"] >= 0.5]
    print("moonshot (deficit <= 1 % everywhere, held <= 10 %, better than "
          f"{reference} on >= 50 %): " + (", ".join(hits) if hits else "no variant"))
    if args.png:
        pareto_png(rows, args.png, args.title)
        print(f"figure: {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
