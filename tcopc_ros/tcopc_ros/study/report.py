"""``report.md`` and its figures: the per-variant table, distributions, metric vs parameter."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .distributions import Grid
from .spec import StudySpec

__all__ = ["write_report", "DEFAULT_METRICS", "available_metrics", "format_number"]

#: Metrics the report shows when the study file names none (those present in the results).
DEFAULT_METRICS = ("sync_error_worst", "dissipated_total", "braked_fraction",
                   "force_distortion.max", "transparency_error_rms", "min_energy", "hub_speed_peak",
                   "peak_force_modification")
_MAX_PARAMETER_FIGURES = 10
_DPI = 80


def available_metrics(spec: StudySpec, columns: Sequence[str]) -> tuple[list[str], list[str]]:
    """(metrics to show, requested metrics that are not result columns)."""
    wanted = list(spec.metrics) or list(DEFAULT_METRICS)
    present = [m for m in wanted if m in columns]
    missing = [m for m in spec.metrics if m not in columns]
    return present, missing


def format_number(x: Any) -> str:
    """A table cell: 4 significant digits, ``–`` for missing."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, int):
        return str(x)
    return f"{x:.4g}"


def _variation_text(variation) -> str:
    spec = variation.spec
    if isinstance(spec, Grid):
        values = ", ".join(json.dumps(v) for v in spec.values[:6])
        return f"grid of {len(spec)}: {values}" + (", …" if len(spec) > 6 else "")
    extra = " (one draw for every node)" if spec.shared else ""
    if spec.kind == "normal":
        mean, std, lo, hi = spec.params
        return f"normal(mean {mean:g}, std {std:g}) in [{lo:g}, {hi:g}]{extra}"
    if spec.kind == "choice":
        return f"choice of {list(spec.params)}" + (
            f" weights {[round(w, 3) for w in spec.weights]}" if spec.weights else "") + extra
    return f"{spec.kind}[{spec.params[0]:g}, {spec.params[1]:g}]{extra}"


def _percent(fraction: float | None) -> str:
    return "–" if fraction is None else f"{100 * fraction:.1f} %"


def _cell(stats: dict, metric: str) -> str:
    m = stats["metrics"].get(metric)
    if m is None:
        return _percent(stats["fractions"].get(metric))
    if "median" not in m:
        return "–"
    return f"{format_number(m['median'])} [{format_number(m['q05'])}, {format_number(m['q95'])}]"


def _parameter_series(spec: StudySpec, rows: Sequence[dict]) -> list[tuple[str, str, list]]:
    """(label, file slug, one value per row) of each numeric varied parameter."""
    series = []
    for variation in spec.variations:
        path = variation.path
        if path.expands:
            columns = [path.concrete(i) for i in range(spec.max_nodes)]
            label = f"max over nodes of {path.text}"
            values = []
            for row in rows:
                numbers = [row.get(c) for c in columns if isinstance(row.get(c), (int, float))]
                values.append(max(numbers) if numbers else None)
        else:
            label = "node count" if path.is_node_count else path.text
            values = [row.get(path.text) for row in rows]
        numeric = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if len(set(numeric)) >= 2:
            slug = re.sub(r"[^A-Za-z0-9]+", "-", path.text.replace("[*]", "")).strip("-")
            series.append((label, slug, values))
    active = [row.get("active_nodes") for row in rows]
    if len({a for a in active if a is not None}) >= 2:
        series.insert(0, ("active (non-passive) nodes", "active-nodes", active))
    return series[:_MAX_PARAMETER_FIGURES]


#: Variants a legend inside the first axes holds; more go in one below the axes, in columns.
_LEGEND_INSIDE = 8
_LEGEND_COLUMNS = 4
#: With the 10 colours, 70 distinct lines: more than the variants a study may have.
_LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)), (0, (1, 3)))


def _linestyle(index: int) -> str | tuple:
    """The line style of the ``index``-th variant: a new one each time the colours repeat."""
    return _LINESTYLES[(index // 10) % len(_LINESTYLES)]


def _variant_legend(fig, ax) -> tuple[float, float, float, float]:
    """Put the variants' legend on ``fig`` (few: inside ``ax``; many: below every axes, the
    figure made taller for it) and return the rect ``tight_layout`` should keep for the axes."""
    handles, labels = ax.get_legend_handles_labels()
    if len(labels) <= _LEGEND_INSIDE:
        ax.legend(fontsize=7)
        return (0.0, 0.0, 1.0, 1.0)
    width, height = fig.get_size_inches()
    extra = 0.18 * math.ceil(len(labels) / _LEGEND_COLUMNS) + 0.2      # inches
    fig.set_size_inches(width, height + extra)
    fig.legend(handles, labels, loc="lower center", ncol=_LEGEND_COLUMNS, fontsize=7,
               frameon=False)
    return (0.0, extra / (height + extra), 1.0, 1.0)


def _ecdf_axes(ax, values_by_variant: dict[str, np.ndarray], metric: str) -> None:
    """One metric's empirical CDFs. Positive data spanning > 2 decades: log axis (values
    <= 0 drawn at its left edge); signed data spanning > 3 decades: symlog with few ticks."""
    from matplotlib.ticker import SymmetricalLogLocator

    everything = np.concatenate(list(values_by_variant.values()) or [np.zeros(0)])
    positive, nonzero = everything[everything > 0], np.abs(everything[everything != 0])
    label = metric
    floor = None
    if positive.size and not np.any(everything < 0) and positive.max() > 100 * positive.min():
        floor = float(positive.min())
        if np.any(everything <= 0):
            label += " (values <= 0 at the left edge)"
    for index, (variant, values) in enumerate(values_by_variant.items()):
        if values.size:
            ordered = np.sort(values if floor is None else np.maximum(values, floor))
            ax.step(ordered, np.arange(1, ordered.size + 1) / ordered.size, where="post",
                    label=variant, color=f"C{index % 10}", ls=_linestyle(index))
    if floor is not None:
        ax.set_xscale("log")
    elif nonzero.size and np.any(everything < 0) and nonzero.max() > 1e3 * nonzero.min():
        linthresh = float(np.quantile(nonzero, 0.05))
        ax.set_xscale("symlog", linthresh=linthresh)
        ax.xaxis.set_major_locator(SymmetricalLogLocator(base=10, linthresh=linthresh,
                                                         subs=[1.0]))
        ax.xaxis.get_major_locator().set_params(numticks=7)
        ax.tick_params(axis="x", labelsize=7)
    ax.set_xlabel(label)
    ax.set_ylabel("fraction of runs <= x")
    ax.grid(True, alpha=0.3)


def _finite(rows: Sequence[dict], column: str) -> np.ndarray:
    values = [r.get(column) for r in rows]
    return np.array([v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)
                     and math.isfinite(v)], dtype=float)


def _figure_distributions(rows, variants, metrics, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2
    nrows = max(1, math.ceil(len(metrics) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(10, 2.8 * nrows), squeeze=False)
    for ax, metric in zip(axes.flat, metrics):
        by_variant = {v: _finite([r for r in rows if r["variant"] == v], metric) for v in variants}
        _ecdf_axes(ax, by_variant, metric)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    rect = _variant_legend(fig, axes.flat[0])
    fig.suptitle("Distribution of each metric over the networks (empirical CDF, finite values)")
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _figure_sensitivity(rows, variants, metrics, repeats: int, path: Path) -> None:
    """Per metric: the distribution over the networks of the reruns' relative spread."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .sensitivity import network_spreads

    floor = 1e-17
    cols = 2
    nrows = max(1, math.ceil(len(metrics) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(10, 2.8 * nrows), squeeze=False)
    for ax, metric in zip(axes.flat, metrics):
        for index, variant in enumerate(variants):
            _, spread = network_spreads(rows, variant, metric, repeats)
            if spread.size:
                ordered = np.sort(np.maximum(spread, floor))
                ax.step(ordered, np.arange(1, ordered.size + 1) / ordered.size, where="post",
                        label=variant, color=f"C{index % 10}", ls=_linestyle(index))
        for x in (0.01, 0.1):
            ax.axvline(x, color="grey", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_xlim(floor / 2, 3)
        ax.set_xlabel(f"{metric}: (max - min) / max|x| over the reruns (0 at the left edge)",
                      fontsize=8)
        ax.set_ylabel("fraction of networks <= x", fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    rect = _variant_legend(fig, axes.flat[0])
    fig.suptitle(f"Spread of each metric over {repeats + 1} reruns of a network (empirical CDF "
                 "over the networks; dashed: 1 %, 10 %)")
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _sensitivity_lines(study: dict, variants: Sequence[str], metrics: Sequence[str]) -> list[str]:
    info = study["perturb"]
    paths = ", ".join(f"`{p}`" for p in info["paths"])
    lines = ["", "## Sensitivity to round-off-size perturbations", "",
             f"Every network ran {info['repeats'] + 1} times under every variant: as drawn "
             f"(rerun 0, the tables above) and {info['repeats']} times with {paths} multiplied "
             f"by 1 + {info['relative']:g}·u, u uniform on [-1, 1). Per network the spread is "
             "(max - min) / max|x| over its reruns; cells: median over the networks [share of "
             "networks above 1 %, above 10 %].", "",
             "| variant | " + " | ".join(metrics) + " | flags flipped |",
             "|---|" + "---|" * (len(metrics) + 1)]
    for variant in variants:
        entry = study["sensitivity"].get(variant, {})
        cells = []
        for metric in metrics:
            m = entry.get("metrics", {}).get(metric)
            cells.append("–" if m is None else
                         f"{format_number(m['relative']['median'])} "
                         f"[{_percent(m['above_1pct'])}, {_percent(m['above_10pct'])}]")
        flags = ", ".join(f"{k} {_percent(v['flipped'])}"
                          for k, v in entry.get("flags", {}).items()) or "–"
        lines.append(f"| {variant} | " + " | ".join(cells) + f" | {flags} |")
    return lines


def _verdict_lines(study: dict) -> list[str]:
    perturbed = "perturb" in study
    lines = ["", "## Paired verdicts", ""]
    if perturbed:
        lines += ["Network by network: A below B in every rerun (share, exact 95 % interval), "
                  "above in every rerun, neither (the verdict flips under round-off, or a tie); "
                  "by the median over the reruns; the share as drawn (rerun 0) and its range over "
                  "single reruns; a two-sided sign test (flipping networks left out); the "
                  "median over the networks of A / B with a bootstrap 95 % interval.", ""]
    else:
        lines += ["Network by network (no perturbed reruns: each verdict is that of the "
                  "network as drawn): A below B (share, exact 95 % interval), above, a "
                  "two-sided sign test, the median of A / B with a bootstrap 95 % interval.",
                  ""]
    for pair in study["paired_verdicts"]:
        a, b = pair["a"], pair["b"]
        lines += [f"### `{a}` vs `{b}`", ""]
        if perturbed:
            lines += [f"| metric | networks | {a} lower, every rerun | {a} higher, every rerun "
                      f"| neither (flips, ties) | lower by median | lower as drawn | "
                      f"lower, single reruns | sign test p | median {a}/{b} |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
        else:
            lines += [f"| metric | networks | {a} lower | {a} higher | sign test p | "
                      f"median {a}/{b} |", "|---|---|---|---|---|---|"]
        for metric, m in pair["metrics"].items():
            n = m["networks"]
            share = (f"{m['all']['a_lower']} ({_percent(m['a_lower_fraction'])}, "
                     f"[{_percent(m['ci95'][0])}, {_percent(m['ci95'][1])}])")
            ratio = m["median_ratio"]
            ratio_text = "–" if ratio["median"] is None else (
                f"{format_number(ratio['median'])} [{format_number(ratio['ci95'][0])}, "
                f"{format_number(ratio['ci95'][1])}]")
            p_text = f"{m['sign_test_p']:.2g}"
            if perturbed:
                lo, hi = m["a_lower_fraction_per_rerun"]
                lines.append(f"| {metric} | {n} | {share} | {m['all']['a_higher']} | "
                             f"{m['all']['mixed']} | {m['median']['a_lower']} | "
                             f"{m['drawn']['a_lower']} | {_percent(lo)} – {_percent(hi)} | "
                             f"{p_text} | {ratio_text} |")
            else:
                lines.append(f"| {metric} | {n} | {share} | {m['all']['a_higher']} | "
                             f"{p_text} | {ratio_text} |")
        lines.append("")
    return lines


def _bins(values: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Bin index per value and bin labels: each value when few, else quantile bins."""
    unique = np.unique(values)
    if unique.size <= 12:
        return np.searchsorted(unique, values), [format_number(float(u)) for u in unique]
    edges = np.unique(np.quantile(values, np.linspace(0, 1, 9)))
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, edges.size - 2)
    return index, [format_number(float(0.5 * (a + b))) for a, b in zip(edges[:-1], edges[1:])]


def _figure_parameter(rows, variants, label, values, metric, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keep = [i for i, v in enumerate(values) if isinstance(v, (int, float)) and math.isfinite(v)]
    x = np.array([values[i] for i in keep], dtype=float)
    index, labels = _bins(x)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    positions = np.arange(len(labels))
    for number, variant in enumerate(variants):
        style = {"color": f"C{number % 10}", "ls": _linestyle(number)}
        stable, median = [], []
        for b in range(len(labels)):
            members = [rows[keep[i]] for i in np.nonzero(index == b)[0]
                       if rows[keep[i]]["variant"] == variant]
            stable.append(np.mean([not r.get("diverged") for r in members]) if members
                          else np.nan)
            column = _finite(members, metric) if metric else np.zeros(0)
            median.append(float(np.median(column)) if column.size else np.nan)
        top.plot(positions, stable, marker="o", label=variant, **style)
        if metric:
            bottom.plot(positions, median, marker="o", label=variant, **style)
    top.set_ylabel("stable fraction")
    top.set_ylim(-0.05, 1.05)
    top.grid(True, alpha=0.3)
    bottom.set_ylabel(f"median {metric}" if metric else "")
    bottom.grid(True, alpha=0.3)
    finite_medians = [ln.get_ydata() for ln in bottom.get_lines()]
    flat = np.concatenate(finite_medians) if finite_medians else np.zeros(0)
    flat = flat[np.isfinite(flat) & (flat > 0)]
    if flat.size and flat.max() / flat.min() > 100:
        bottom.set_yscale("log")   # medians <= 0 (a variant that never dissipates) drop out
    bottom.set_xticks(positions)
    bottom.set_xticklabels(labels, rotation=30, fontsize=7)
    bottom.set_xlabel(f"{label} (bin centres)")
    fig.suptitle(f"Stability and {metric or 'metrics'} vs {label}")
    fig.tight_layout(rect=_variant_legend(fig, top))
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def write_report(out: Path, spec: StudySpec, rows: Sequence[dict], study: dict[str, Any],
                 columns: Sequence[str], figures: bool = True) -> list[Path]:
    """Write ``report.md`` and (unless ``figures`` is false) ``figures/*.png``.

    Returns
    -------
    list of Path
        The figures written.
    """
    variants = [v.name for v in spec.variants]
    metrics, missing = available_metrics(spec, columns)
    written: list[Path] = []
    # the figures and tables of the networks as drawn (rerun 0); the reruns have their own
    drawn = [r for r in rows if not r.get("perturbation")] if spec.repeats else rows
    if figures:
        figures_dir = out / "figures"
        figures_dir.mkdir(exist_ok=True)
        if metrics:
            written.append(figures_dir / "distributions.png")
            _figure_distributions(drawn, variants, metrics, written[-1])
        primary = next((m for m in metrics if m in study["variants"][variants[0]]["metrics"]),
                       None)
        if spec.repeats and metrics:
            written.append(figures_dir / "sensitivity.png")
            _figure_sensitivity(rows, variants, metrics, spec.repeats, written[-1])
        for label, slug, values in _parameter_series(spec, drawn):
            written.append(figures_dir / f"vs-{slug}.png")
            _figure_parameter(drawn, variants, label, values, primary, written[-1])

    run_info = study["run"]
    lines = [f"# Study `{spec.name}`", ""]
    if spec.source.get("description"):
        lines += [spec.source["description"].strip(), ""]
    base = spec.source["base"] if isinstance(spec.source["base"], str) else "inline"
    lines += [
        f"- base scenario: `{base}`; {spec.total_runs} networks ({spec.grid_points} grid "
        f"point(s) x {spec.runs} draws), "
        f"seed {spec.seed}; {len(variants)} variant(s)"
        + (f"; {spec.repeats} perturbed rerun(s) of every network" if spec.repeats else "")
        + f": {len(rows)} runs",
        f"- engine `{run_info['engine']}`, {run_info['where']}; wall time "
        f"{run_info['wall_time_s']:.1f} s, {run_info['runs_per_s']:.2f} runs/s",
        "",
        "## Variants", "", "| variant | overrides |", "|---|---|"]
    for variant in spec.variants:
        text = ", ".join(f"`{p.text}: {json.dumps(v)}`" for p, v in variant.overrides) or "—"
        lines.append(f"| {variant.name} | {text} |")
    lines += ["", "## What varies", "", "| path | values |", "|---|---|"]
    for variation in spec.variations:
        lines.append(f"| `{variation.path.text}` | {_variation_text(variation)} |")
    if spec.min_active_nodes:
        lines.append(f"\nEach network has at least {spec.min_active_nodes} active (non-passive) "
                     "node(s): networks that fail this are redrawn.")
    lines += ["", "## Results per variant", "",
              "Fractions of runs; metrics as median [5 %, 95 %] over the runs (finite values)"
              + ("; the networks as drawn (rerun 0)." if spec.repeats else "."),
              ""]
    header = ["variant", "runs", "passive", "stable"] + metrics
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for variant in variants:
        stats = study["variants"][variant]
        cells = [variant, str(stats["runs"]), _percent(stats["passive_fraction"]),
                 _percent(stats["stable_fraction"])] + [_cell(stats, m) for m in metrics]
        lines.append("| " + " | ".join(cells) + " |")
    paired = study.get("paired") or {}
    if paired:
        ref = paired["reference"]
        lines += ["", f"## Network by network, against `{ref}`", "",
                  "Stable = not diverged.", "",
                  f"| variant | both stable | only {ref} | only the variant | neither |",
                  "|---|---|---|---|---|"]
        for variant, counts in paired["by_variant"].items():
            lines.append(f"| {variant} | {counts['both_stable']} | "
                         f"{counts['only_reference_stable']} | {counts['only_variant_stable']} | "
                         f"{counts['neither']} |")
    compared = paired.get("metrics") or {}
    if compared:
        ref = paired["reference"]
        lines += ["", f"Metrics network by network: the share of networks where the variant's "
                  f"value is below `{ref}`'s, and the median ratio variant / `{ref}`.", "",
                  "| variant | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
        for variant, entry in compared.items():
            cells = []
            for metric in metrics:
                m = entry.get(metric)
                cells.append("–" if m is None else f"{_percent(m['variant_lower'])} lower, "
                             f"x{format_number(m['median_ratio'])}")
            lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    if study.get("sensitivity"):
        lines += _sensitivity_lines(study, variants, metrics)
    if study.get("paired_verdicts"):
        lines += _verdict_lines(study)
    if missing:
        lines += ["", "Requested metrics that are not result columns (left out): "
                  + ", ".join(f"`{m}`" for m in missing)]
    if written:
        lines += ["", "## Figures", ""]
        lines += [f"![{f.stem}](figures/{f.name})" for f in written]
    lines += ["", "## Files", "",
              "- `results.parquet`, `results.csv`: one row per run x variant (columns: "
              "docs/study.md)",
              "- `study.json`: per variant fractions and quantiles of every metric, timing",
              "- `scenarios.jsonl`: every sampled network (before the variant overrides)",
              f"- replay a run: `tcopc_study --replay {out} RUN --variant {variants[0]} "
              "--out run.yaml`, then `tcopc_sim --scenario run.yaml --out DIR`", ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    return written
