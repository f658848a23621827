"""A study's results: one flat row per run x variant, the tables, and the per-variant figures.

Row columns, in order (see ``docs/study.md``):

- ``run``, ``grid_point``, ``replicate``, ``variant``, ``attempts`` — which run;
  ``active_nodes`` — its non-passive nodes (when impedance coefficients are varied or
  ``require:`` counts them);
- the sampled values, named by their path (``nodes[2].delay.a``; ``nodes`` is the
  node count); lists and mappings set by a grid are JSON text;
- every ``summary.json`` key, flattened: numbers, flags and text as they are;
  ``nodes`` (the names) as ``node_names``, comma-separated, plus ``n_nodes``; a
  per-node list ``x`` as ``x[0]`` … ``x[K-1]`` (K: the study's largest node count,
  empty where a network has fewer nodes) and ``x.max`` (its worst node, NaN entries
  left out); other
  lists of numbers as ``x[i]``; nested lists (a full Q) as JSON text; mappings as
  ``x.key``. A summary key equal to a sampled column is written ``summary.<key>``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["flatten_summary", "build_rows", "write_tables", "variant_statistics",
           "paired_stability", "paired_metrics", "QUANTILES", "ID_COLUMNS"]

ID_COLUMNS = ("run", "grid_point", "replicate", "perturbation", "variant", "attempts",
              "active_nodes")
#: Lists of one entry per degree of freedom (not per node), even when DOF = node count.
_DOF_KEYS = {"final_position"}
#: Quantiles of every numeric metric in study.json.
QUANTILES = {"q05": 0.05, "q25": 0.25, "median": 0.5, "q75": 0.75, "q95": 0.95}


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def flatten_summary(summary: dict, max_nodes: int, prefix: str = "") -> dict[str, Any]:
    """One summary dict as flat columns (the rules in the module docstring)."""
    names = summary.get("nodes")
    n_nodes = len(names) if isinstance(names, list) else None
    out: dict[str, Any] = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if key == "nodes" and not prefix and isinstance(value, list):
            out["node_names"] = ",".join(map(str, value))
            out["n_nodes"] = len(value)
        elif isinstance(value, dict):
            out.update(flatten_summary(value, max_nodes, prefix=f"{name}."))
        elif isinstance(value, (list, tuple)):
            if all(_is_number(x) or x is None for x in value):
                per_node = n_nodes is not None and len(value) == n_nodes and key not in _DOF_KEYS
                width = max_nodes if per_node else len(value)
                for i in range(width):
                    out[f"{name}[{i}]"] = value[i] if i < len(value) else None
                if per_node:
                    known = [x for x in value if x is not None and x == x]  # not null, not NaN
                    out[f"{name}.max"] = max(known) if known else None
            elif all(isinstance(x, str) for x in value):
                out[name] = ",".join(value)
            else:
                out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def build_rows(networks: Sequence, variants: Sequence[str],
               summaries: dict[tuple[int, str, int], dict], value_columns: Sequence[str],
               max_nodes: int, repeats: int = 0) -> list[dict[str, Any]]:
    """Rows in run order, then perturbation (with ``repeats``), then variants in study order.

    ``summaries`` is keyed by ``(run, variant, perturbation)``. With ``repeats > 0`` every
    row has a ``perturbation`` column (0: the network as drawn, 1 … repeats: the perturbed
    reruns); without, the rows are those of a study without ``perturb:``.
    """
    rows = []
    sampled = set(value_columns)
    for network in networks:
        for perturbation in range(repeats + 1):
            for variant in variants:
                row: dict[str, Any] = {"run": network.run, "grid_point": network.grid_point,
                                       "replicate": network.replicate}
                if repeats:
                    row["perturbation"] = perturbation
                row.update(variant=variant, attempts=network.attempts)
                if network.active_nodes is not None:
                    row["active_nodes"] = network.active_nodes
                for column in value_columns:
                    row[column] = network.values.get(column)
                for key, value in flatten_summary(summaries[(network.run, variant, perturbation)],
                                                  max_nodes).items():
                    row[f"summary.{key}" if key in sampled or key in ID_COLUMNS else key] = value
                rows.append(row)
    return rows


def _columns(rows: Sequence[dict]) -> list[str]:
    seen: dict[str, None] = {}
    for row in rows:
        for key in row:
            seen.setdefault(key, None)
    return list(seen)


def _arrow_table(rows: Sequence[dict]):
    import pyarrow as pa

    arrays, names = [], []
    for column in _columns(rows):
        values = [row.get(column) for row in rows]
        present = [v for v in values if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            kind = pa.bool_()
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            kind = pa.int64()
        elif present and all(_is_number(v) for v in present):
            kind = pa.float64()
            values = [None if v is None else float(v) for v in values]
        elif not present:
            kind = pa.float64()
        else:
            kind = pa.string()
            values = [None if v is None else v if isinstance(v, str) else json.dumps(v)
                      for v in values]
        arrays.append(pa.array(values, type=kind))
        names.append(column)
    return pa.Table.from_arrays(arrays, names=names)


def write_tables(rows: Sequence[dict], out: Path) -> list[str]:
    """Write ``results.parquet`` and ``results.csv``; return the column names."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = _arrow_table(rows)
    pq.write_table(table, out / "results.parquet")
    pacsv.write_csv(table, out / "results.csv")
    return table.column_names


def _numeric(values: Sequence[Any]) -> np.ndarray:
    return np.array([v for v in values if _is_number(v)], dtype=float)


def _quantiles(values: np.ndarray) -> dict[str, Any]:
    finite = values[np.isfinite(values)]
    stats: dict[str, Any] = {"count": int(values.size), "nonfinite": int(values.size - finite.size)}
    if finite.size:
        stats.update(mean=float(np.mean(finite)), min=float(np.min(finite)),
                     max=float(np.max(finite)))
        stats.update({k: float(np.quantile(finite, q)) for k, q in QUANTILES.items()})
    return stats


def metric_columns(rows: Sequence[dict], exclude: set[str]) -> list[str]:
    """Summary columns worth statistics: numbers or flags, not per-node entries ``x[i]``."""
    out = []
    for column in _columns(rows):
        if column in exclude or column in ID_COLUMNS or column.endswith("]"):
            continue
        values = [r.get(column) for r in rows if r.get(column) is not None]
        if values and all(_is_number(v) or isinstance(v, bool) for v in values):
            out.append(column)
    return out


def variant_statistics(rows: Sequence[dict], variants: Sequence[str],
                       exclude: set[str]) -> dict[str, dict[str, Any]]:
    """Per variant: runs, passive/stable fractions, fractions of every flag, quantiles of
    every numeric metric (non-finite values counted apart)."""
    columns = metric_columns(rows, exclude)
    out = {}
    for variant in variants:
        mine = [r for r in rows if r["variant"] == variant]
        entry: dict[str, Any] = {"runs": len(mine)}
        fractions, metrics = {}, {}
        for column in columns:
            values = [r.get(column) for r in mine if r.get(column) is not None]
            if values and all(isinstance(v, bool) for v in values):
                fractions[column] = float(np.mean(values))
            elif values:
                metrics[column] = _quantiles(_numeric(values))
        entry["passive_fraction"] = fractions.get("passive")
        entry["stable_fraction"] = (1.0 - fractions["diverged"]) if "diverged" in fractions \
            else None
        entry["fractions"] = fractions
        entry["metrics"] = metrics
        out[variant] = entry
    return out


def paired_stability(rows: Sequence[dict], variants: Sequence[str]) -> dict[str, Any]:
    """Network by network, each variant against the first: who stayed stable (not diverged)."""
    if len(variants) < 2:
        return {}
    reference = variants[0]
    diverged = {(r["run"], r["variant"]): bool(r.get("diverged")) for r in rows}
    runs = sorted({r["run"] for r in rows})
    out: dict[str, Any] = {"reference": reference, "by_variant": {}}
    for variant in variants[1:]:
        counts = {"both_stable": 0, "only_reference_stable": 0, "only_variant_stable": 0,
                  "neither": 0}
        for run in runs:
            ref_ok = not diverged[(run, reference)]
            var_ok = not diverged[(run, variant)]
            key = ("both_stable" if ref_ok and var_ok else "only_reference_stable" if ref_ok
                   else "only_variant_stable" if var_ok else "neither")
            counts[key] += 1
        out["by_variant"][variant] = counts
    return out


def paired_metrics(rows: Sequence[dict], variants: Sequence[str],
                   metrics: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Network by network, each variant's metrics against the first variant's.

    For every metric and every variant after the first: ``networks`` (runs where both
    values are finite), ``variant_lower`` / ``variant_higher`` (share of those where the
    variant's value is below / above the reference's) and ``median_ratio`` (median of
    variant / reference over the networks where the reference is > 0).
    """
    if len(variants) < 2:
        return {}
    reference = variants[0]
    by_key = {(r["run"], r["variant"]): r for r in rows}
    runs = sorted({r["run"] for r in rows})
    out: dict[str, dict[str, Any]] = {}
    for variant in variants[1:]:
        entry = {}
        for metric in metrics:
            pairs = [(by_key[(run, reference)].get(metric), by_key[(run, variant)].get(metric))
                     for run in runs]
            pairs = [(a, b) for a, b in pairs if _is_number(a) and _is_number(b)
                     and math.isfinite(a) and math.isfinite(b)]
            if not pairs:
                continue
            ref, var = (np.array(x, dtype=float) for x in zip(*pairs))
            positive = ref > 0
            entry[metric] = {
                "networks": len(pairs),
                "variant_lower": float(np.mean(var < ref)),
                "variant_higher": float(np.mean(var > ref)),
                "median_ratio": float(np.median(var[positive] / ref[positive]))
                if np.any(positive) else None,
            }
        out[variant] = entry
    return out


def finite_or_none(x: Any) -> Any:
    """``x`` if it is a finite number, else None (for tables)."""
    return x if _is_number(x) and math.isfinite(x) else None
