"""Studies over several families of networks under one set of variants.

A *family study* (``studies/baselines.yaml``) names its families, each a study
file of its own that says which networks to draw (``base``, ``set``, ``runs``,
``seed``, ``vary``, ``require``); the family study holds what they share, the
``variants``, the ``report`` and the ``perturb`` reruns (docs/sensitivity.md).
Each family is run as an ordinary study into ``<out>/<family>/`` (its own
``results.*``, ``study.json`` and ``report.md``), and the families are then put side
by side:

- ``<out>/results.parquet`` / ``results.csv``: every family's rows, with a
  ``family`` column first;
- ``<out>/families.json``: per family and variant the figures of
  :func:`family_table`, the paired comparisons with the first variant and the
  wall times;
- ``<out>/report.md`` and ``<out>/families.png``.

Schema: docs/study.md ("Families").
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..scenario import load_yaml_file
from ..sim.summary import json_safe
from .spec import StudySpec, parse_study, with_runs

__all__ = ["FamilyStudy", "is_family_study", "load_family_study", "parse_family_study",
           "run_family_study", "family_table", "markdown_table", "paired_table",
           "paired_both_stable", "write_family_outputs",
           "TABLE_COLUMNS"]

_TOP_KEYS = {"name", "description", "families", "variants", "report", "perturb"}
#: Keys a family file may hold (the variants and the report are the family study's).
_FAMILY_KEYS = {"description", "base", "set", "runs", "seed", "vary", "require"}

#: Columns of the family x variant table: (key, heading, how it is computed).
TABLE_COLUMNS = (
    ("stable", "stable %", "share of the networks whose run did not diverge"),
    ("passive", "passive %", "share whose closed-loop observed energy stayed >= 0"),
    ("channel_passive", "channels passive %", "share whose every channel stayed passive"),
    ("braked", "braked (median)", "median share of the steps the hub was held"),
    ("sync_error", "sync error (median, m)", "median of the worst node's RMS position error"),
    ("transparency", "transparency (median)", "median relative RMS force error felt vs sent"),
    ("dissipation", "dissipated (median, J)", "median energy dissipated by the stabilizer"),
    ("deficit", "deficit (median, % of work)", "median carried deficit over the operator's "
     "work (deficit_relative; — where the study does not report it)"),
)


#: Metrics of the paired table: (summary column, what "lower" means).
PAIRED_METRICS = (("sync_error_worst", "tracks better"), ("braked_fraction", "holds the hub less"),
                  ("transparency_error_relative", "is more transparent"))


@dataclass(frozen=True)
class FamilyStudy:
    """A validated family study: its name and each family's study (in file order)."""

    name: str
    description: str
    families: tuple[tuple[str, StudySpec], ...]
    source: dict

    @property
    def variants(self) -> list[str]:
        return [v.name for v in self.families[0][1].variants]

    @property
    def total_rows(self) -> int:
        return sum(spec.total_runs * len(spec.variants) * (spec.repeats + 1)
                   for _, spec in self.families)


def is_family_study(raw: Any) -> bool:
    """Whether a loaded study YAML is a family study (it has ``families:``)."""
    return isinstance(raw, dict) and "families" in raw


def load_family_study(path: str | Path, set_items: dict | None = None,
                      runs: int | None = None) -> FamilyStudy:
    """Read a family study file and its family files (relative to it)."""
    path = Path(path)
    return parse_family_study(load_yaml_file(path, "--study"), path.parent, path.stem,
                              set_items, runs)


def parse_family_study(raw: Any, base_dir: Path, default_name: str = "study",
                       set_items: dict | None = None, runs: int | None = None) -> FamilyStudy:
    """Validate a family study mapping; every family becomes a :class:`StudySpec`.

    ``set_items`` (``--set``) are added to every family's ``set:``; ``runs`` (``--runs``)
    replaces every family's ``runs``.
    """
    if not isinstance(raw, dict):
        raise ConfigError("study", "a mapping", type(raw).__name__)
    unknown = sorted(set(map(str, raw)) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"study.{unknown[0]}", "one of " + ", ".join(sorted(_TOP_KEYS))
                          + " in a family study", "an unknown key")
    families = raw.get("families")
    if not isinstance(families, dict) or not families:
        raise ConfigError("families", "a mapping of family names to study files", families)
    name = str(raw.get("name", default_name))
    parsed = []
    for family, file in families.items():
        field = f"families.{family}"
        if not isinstance(family, str) or not family.replace("-", "").replace("_", "").isalnum():
            raise ConfigError("families", "family names of letters, digits, - and _", family)
        if not isinstance(file, str):
            raise ConfigError(field, "the path of a study file", file)
        family_path = (base_dir / file).resolve()
        if not family_path.is_file():
            raise ConfigError(field, "a readable study file", f"{file} (not found)")
        family_raw = load_yaml_file(family_path, field)
        if not isinstance(family_raw, dict):
            raise ConfigError(field, "a mapping", type(family_raw).__name__)
        extra = sorted(set(map(str, family_raw)) - _FAMILY_KEYS)
        if extra:
            raise ConfigError(f"{field}.{extra[0]}", "one of " + ", ".join(sorted(_FAMILY_KEYS))
                              + " (variants, report and perturb are the family study's)",
                              "an unknown key")
        merged = dict(family_raw, name=f"{name}-{family}")
        for key in ("variants", "report", "perturb"):
            if key in raw:
                merged[key] = raw[key]
        if set_items:
            merged["set"] = {**(merged.get("set") or {}), **set_items}
        spec = parse_study(merged, base_dir=family_path.parent, default_name=family)
        if runs is not None:
            spec = with_runs(spec, runs)
        parsed.append((family, spec))
    return FamilyStudy(name, str(raw.get("description", "")).strip(), tuple(parsed), dict(raw))


def _median(stats: dict, metric: str) -> float | None:
    entry = stats.get("metrics", {}).get(metric)
    return entry.get("median") if entry else None


def family_table(study: dict[str, Any]) -> dict[str, dict[str, float | None]]:
    """Per variant the :data:`TABLE_COLUMNS` figures of one family's ``study.json``."""
    out = {}
    for variant, stats in study["variants"].items():
        fractions = stats.get("fractions", {})
        out[variant] = {
            "stable": stats.get("stable_fraction"),
            "passive": stats.get("passive_fraction"),
            "channel_passive": fractions.get("channel_passive"),
            "braked": _median(stats, "braked_fraction"),
            "sync_error": _median(stats, "sync_error_worst"),
            "transparency": _median(stats, "transparency_error_relative"),
            "dissipation": _median(stats, "dissipated_total"),
            "deficit": _median(stats, "deficit_relative"),
        }
    return out


def _combine_tables(out: Path, families: list[str]) -> int:
    """``results.*`` of every family under ``out``, with a ``family`` column first."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    tables = []
    for family in families:
        table = pq.read_table(out / family / "results.parquet")
        tables.append(table.add_column(0, "family", pa.array([family] * table.num_rows)))
    combined = pa.concat_tables(tables, promote_options="permissive")
    pq.write_table(combined, out / "results.parquet")
    pacsv.write_csv(combined, out / "results.csv")
    return combined.num_rows


def run_family_study(fs: FamilyStudy, out: Path,
                     run_one: Callable[[StudySpec, Path], dict[str, Any]],
                     figures: bool = True) -> dict[str, Any]:
    """Run every family with ``run_one(spec, folder)`` (a :func:`~.run.run_study` call) and
    write the side-by-side outputs (module docstring); the content of ``families.json``."""
    start = time.perf_counter()
    for family, spec in fs.families:
        folder = out / family
        folder.mkdir(exist_ok=True)
        run_one(spec, folder)
    return write_family_outputs(fs, out, time.perf_counter() - start, figures)


def write_family_outputs(fs: FamilyStudy, out: Path, wall_time: float,
                         figures: bool = True) -> dict[str, Any]:
    """The side-by-side outputs from the families' finished study folders under ``out``."""
    import pyarrow.parquet as pq

    entries = {}
    for family, spec in fs.families:
        study = json.loads((out / family / "study.json").read_text(encoding="utf-8"))
        family_rows = pq.read_table(out / family / "results.parquet").to_pylist()
        entries[family] = {
            "networks": study["networks"], "rows": study["rows"],
            "wall_time_s": study["run"]["wall_time_s"],
            "table": family_table(study),
            "paired": study.get("paired", {}),
            "paired_stable": paired_both_stable(family_rows, fs.variants),
            "description": spec.source.get("description", ""),
        }
    rows = _combine_tables(out, [f for f, _ in fs.families])
    result = {
        "name": fs.name, "description": fs.description, "variants_order": fs.variants,
        "families_order": [f for f, _ in fs.families], "rows": rows,
        "wall_time_s": wall_time, "families": entries,
        "columns": {key: text for key, _, text in TABLE_COLUMNS},
    }
    (out / "families.json").write_text(json.dumps(json_safe(result), indent=2) + "\n",
                                       encoding="utf-8")
    if figures:
        _figure(result, out / "families.png")
    (out / "report.md").write_text(_report(result, figures), encoding="utf-8")
    return result


def _cell(key: str, value: float | None) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if key in ("stable", "passive", "channel_passive"):
        return f"{100 * value:.1f}"
    if key == "braked":
        return f"{100 * value:.1f} %"
    if key == "deficit":
        return f"{100 * value:.3g} %"
    return f"{value:.3g}"


def markdown_table(result: dict[str, Any]) -> str:
    """The family x variant table as Markdown (docs/baselines.md embeds it)."""
    head = "| family | variant | " + " | ".join(h for _, h, _ in TABLE_COLUMNS) + " |"
    lines = [head, "|" + "---|" * (2 + len(TABLE_COLUMNS))]
    for family in result["families_order"]:
        table = result["families"][family]["table"]
        for variant in result["variants_order"]:
            row = table.get(variant, {})
            cells = " | ".join(_cell(key, row.get(key)) for key, _, _ in TABLE_COLUMNS)
            lines.append(f"| {family} | {variant} | {cells} |")
    return "\n".join(lines) + "\n"


def paired_both_stable(rows: list[dict], variants: list[str]) -> dict[str, dict[str, Any]]:
    """Network by network, each variant against the first, on :data:`PAIRED_METRICS`,
    over the networks where *both* runs stayed stable (a diverged run's metrics stop at
    the divergence): :func:`~.results.paired_metrics` of those networks."""
    from .results import paired_metrics

    reference = variants[0]
    rows = [r for r in rows if not r.get("perturbation")]     # the networks as drawn
    diverged = {(r["run"], r["variant"]) for r in rows if r.get("diverged")}
    metrics = [metric for metric, _ in PAIRED_METRICS]
    out: dict[str, dict[str, Any]] = {}
    for variant in variants[1:]:
        both = [r for r in rows if r["variant"] in (reference, variant)
                and (r["run"], reference) not in diverged and (r["run"], variant) not in diverged]
        out[variant] = paired_metrics(both, [reference, variant], metrics).get(variant, {}) \
            if both else {}
    return out


def paired_table(result: dict[str, Any]) -> str:
    """Network by network, each variant against the first (Markdown): who stays stable,
    and, over the networks where both stayed stable, on what share the variant's metric
    is lower than the first's."""
    reference = result["variants_order"][0]
    head = (f"| family | variant | stable: both / only {reference} / only variant / neither | "
            + " | ".join(f"{what} than {reference} (`{m}` lower)" for m, what in PAIRED_METRICS)
            + " |")
    lines = [head, "|" + "---|" * (3 + len(PAIRED_METRICS))]
    for family in result["families_order"]:
        paired = result["families"][family].get("paired") or {}
        for variant in result["variants_order"][1:]:
            counts = paired.get("by_variant", {}).get(variant)
            stable = "—" if not counts else (
                f"{counts['both_stable']} / {counts['only_reference_stable']} / "
                f"{counts['only_variant_stable']} / {counts['neither']}")
            cells = []
            for metric, _ in PAIRED_METRICS:
                entry = result["families"][family].get("paired_stable", {}).get(
                    variant, {}).get(metric)
                cells.append("—" if not entry else
                             f"{100 * entry['variant_lower']:.1f} % of {entry['networks']}")
            lines.append(f"| {family} | {variant} | {stable} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _report(result: dict[str, Any], figures: bool) -> str:
    parts = [f"# {result['name']}\n", f"{result['description']}\n" if result["description"]
             else "", f"{result['rows']} runs in {result['wall_time_s']:.1f} s.\n",
             "Per family and variant (each family's own report: `<family>/report.md`):\n",
             markdown_table(result), ""]
    parts += [f"- **{h}**: {text}" for _, h, text in TABLE_COLUMNS]
    parts += ["", "Network by network against the first variant (metrics compared over the "
              "networks where both runs stayed stable):\n", paired_table(result)]
    if figures:
        parts.append("\n![families](families.png)\n")
    return "\n".join(parts) + "\n"


def _figure(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families, variants = result["families_order"], result["variants_order"]
    panels = (("stable", "stable %", 100.0, False), ("braked", "hub held, median %", 100.0,
                                                     False),
              ("sync_error", "sync error, median (m)", 1.0, True))
    fig, axes = plt.subplots(1, len(panels), figsize=(15, 4.2))
    width = 0.8 / len(variants)
    x = np.arange(len(families))
    colors = plt.get_cmap("tab10").colors
    for ax, (key, label, scale, log) in zip(axes, panels):
        for j, variant in enumerate(variants):
            values = [result["families"][f]["table"].get(variant, {}).get(key) for f in families]
            values = [scale * v if v is not None else np.nan for v in values]
            ax.bar(x + (j - (len(variants) - 1) / 2) * width, values, width, label=variant,
                   color=colors[j % len(colors)])
        ax.set_xticks(x, families)
        ax.set_title(label)
        if log:
            ax.set_yscale("log")
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(variants), fontsize=9,
               frameon=False)
    fig.suptitle(f"{result['name']}: which stabilizer wins where (medians over all networks, "
                 "diverged runs included)", fontsize=11)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
