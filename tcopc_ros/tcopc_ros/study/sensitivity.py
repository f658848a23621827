"""Sensitivity of a study's metrics to tiny perturbations, and verdicts that survive them.

A study with ``perturb: {repeats: R, ...}`` runs every network R + 1 times under every
variant: rerun 0 as drawn, reruns 1 … R with its inputs changed by a relative 1e-12 or so
(:func:`~tcopc_ros.study.sampling.perturbed_scenario`). Held and free steps of the hub switch
at round-off, so a network's metric may move far more than the perturbation: one network's
number is not a property of the network, its distribution over the reruns is.

- :func:`spread_statistics` — per variant and metric, how far the reruns of one network
  spread: ``(max - min) / max|x|`` over the reruns, summarised over the networks;
- :func:`paired_verdicts` — for pairs ``(A, B)`` of variants, network by network, whether
  A's metric is below B's **in every rerun**, above it in every rerun, or neither (the
  verdict flips under round-off), the same by the median over the reruns, with a 95 %
  Clopper–Pearson interval of the share and a two-sided sign test; and the median over the
  networks of A / B (medians over the reruns) with a bootstrap interval over the networks.

Without perturbation (R = 0) the paired verdicts are those of the networks as drawn.
See ``docs/study.md`` (schema) and ``docs/sensitivity.md`` (measured).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from fractions import Fraction
from typing import Any

import numpy as np

__all__ = ["rerun_table", "network_spreads", "spread_statistics", "paired_verdicts",
           "clopper_pearson", "sign_test", "FLAGS", "BOOTSTRAP_RESAMPLES"]

#: True/false columns whose flips between reruns are counted.
FLAGS = ("diverged", "passive")
#: Resamples of the bootstrap interval of the median ratio.
BOOTSTRAP_RESAMPLES = 2000
#: Thresholds of the relative spread reported as fractions of networks.
_THRESHOLDS = {"above_1pct": 0.01, "above_10pct": 0.10}


def _number(x: Any) -> float:
    if isinstance(x, bool):
        return float(x)
    if isinstance(x, (int, float)):
        return float(x)
    return math.nan


def rerun_table(rows: Sequence[dict], variant: str, metric: str,
                repeats: int) -> tuple[list[int], np.ndarray]:
    """(runs, values): one row per network, one column per rerun (NaN where missing)."""
    table: dict[int, list[float]] = {}
    for row in rows:
        if row["variant"] != variant:
            continue
        entry = table.setdefault(row["run"], [math.nan] * (repeats + 1))
        entry[row.get("perturbation") or 0] = _number(row.get(metric))
    runs = sorted(table)
    values = np.array([table[r] for r in runs], dtype=float).reshape(len(runs), repeats + 1)
    return runs, values


def _relative_spread(values: np.ndarray) -> np.ndarray:
    """Per row: (max - min) / max|x| (0 where every value is 0)."""
    spread = values.max(axis=1) - values.min(axis=1)
    scale = np.abs(values).max(axis=1)
    out = np.zeros(values.shape[0])
    np.divide(spread, scale, out=out, where=scale > 0)
    return out


def network_spreads(rows: Sequence[dict], variant: str, metric: str,
                    repeats: int) -> tuple[list[int], np.ndarray]:
    """(runs, relative spreads) of the networks whose reruns all have a finite value."""
    runs, values = rerun_table(rows, variant, metric, repeats)
    finite = np.all(np.isfinite(values), axis=1)
    return [r for r, ok in zip(runs, finite) if ok], _relative_spread(values[finite])


def _quantile(x: np.ndarray, q: float) -> float | None:
    return float(np.quantile(x, q)) if x.size else None


def spread_statistics(rows: Sequence[dict], variants: Sequence[str], metrics: Sequence[str],
                      repeats: int) -> dict[str, dict[str, Any]]:
    """Per variant: per metric the spread of its reruns over the networks, per flag the
    share of networks whose flag differs between reruns.

    For a metric: ``networks`` (all reruns finite), ``nonfinite`` (networks left out),
    ``identical`` (share whose reruns agree to the bit), ``relative`` (median, q90 and max
    over the networks of ``(max - min) / max|x|`` over the reruns), ``above_1pct`` and
    ``above_10pct`` (share of networks whose relative spread exceeds 1 % / 10 %),
    ``population_range`` (q95 - q05 of the metric over the networks as drawn) and
    ``relative_to_population`` (median and q90 of ``(max - min) / population_range``: how
    far round-off moves a network compared with how much networks differ).
    """
    out: dict[str, dict[str, Any]] = {}
    for variant in variants:
        mine = [r for r in rows if r["variant"] == variant]
        entry: dict[str, Any] = {"metrics": {}, "flags": {}}
        for metric in metrics:
            _, values = rerun_table(mine, variant, metric, repeats)
            finite = np.all(np.isfinite(values), axis=1)
            good = values[finite]
            if not good.size:
                continue
            rel = _relative_spread(good)
            width = good.max(axis=1) - good.min(axis=1)
            drawn = values[np.isfinite(values[:, 0]), 0]
            population = float(np.quantile(drawn, 0.95) - np.quantile(drawn, 0.05)) \
                if drawn.size else 0.0
            stats: dict[str, Any] = {
                "networks": int(good.shape[0]),
                "nonfinite": int(values.shape[0] - good.shape[0]),
                "identical": float(np.mean(width == 0)),
                "relative": {"median": _quantile(rel, 0.5), "q90": _quantile(rel, 0.9),
                             "max": float(rel.max())},
                "population_range": population,
                "relative_to_population": None,
            }
            stats.update({k: float(np.mean(rel > t)) for k, t in _THRESHOLDS.items()})
            if population > 0:
                scaled = width / population
                stats["relative_to_population"] = {"median": _quantile(scaled, 0.5),
                                                   "q90": _quantile(scaled, 0.9)}
            entry["metrics"][metric] = stats
        for flag in FLAGS:
            _, values = rerun_table(mine, variant, flag, repeats)
            known = np.all(np.isfinite(values), axis=1)
            if not np.any(known):
                continue
            good = values[known]
            entry["flags"][flag] = {"networks": int(good.shape[0]),
                                    "flipped": float(np.mean(good.max(axis=1)
                                                             != good.min(axis=1)))}
        out[variant] = entry
    return out


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper–Pearson) two-sided interval of a binomial share k / n."""
    from scipy.stats import beta

    if n == 0:
        return 0.0, 1.0
    tail = (1.0 - level) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(tail, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - tail, k + 1, n - k))
    return lo, hi


def sign_test(lower: int, higher: int) -> float:
    """Two-sided exact sign test of ``lower`` against ``higher`` (ties left out): the
    probability under a fair coin of a split at least as uneven."""
    n = lower + higher
    if n == 0:
        return 1.0
    k = min(lower, higher)
    tail = sum(math.comb(n, i) for i in range(k + 1))
    return float(min(Fraction(1), Fraction(2 * tail, 2 ** n)))


def _key(*parts: str) -> int:
    text = "\0".join(parts)
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


def _median_ratio(a: np.ndarray, b: np.ndarray, seed: int,
                  key: int) -> dict[str, Any]:
    """Median over the networks of a / b (b > 0), with a 95 % bootstrap interval."""
    positive = b > 0
    if not np.any(positive):
        return {"networks": 0, "median": None, "ci95": None}
    ratio = a[positive] / b[positive]
    rng = np.random.default_rng([seed, key])
    picks = rng.integers(0, ratio.size, size=(BOOTSTRAP_RESAMPLES, ratio.size))
    medians = np.median(ratio[picks], axis=1)
    return {"networks": int(ratio.size), "median": float(np.median(ratio)),
            "ci95": [float(np.quantile(medians, 0.025)), float(np.quantile(medians, 0.975))]}


def paired_verdicts(rows: Sequence[dict], pairs: Sequence[tuple[str, str]],
                    metrics: Sequence[str], repeats: int, seed: int) -> list[dict[str, Any]]:
    """Network by network, A against B on every metric, counting only verdicts that hold
    under every rerun (or under the median of the reruns).

    Per pair and metric (networks where both variants have finite values in every rerun):

    - ``networks``;
    - ``drawn``: ``a_lower`` / ``a_higher`` — networks where A < B / A > B as drawn (rerun
      0: what a study without ``perturb:`` counts);
    - ``all``: ``a_lower`` / ``a_higher`` — A < B / A > B in **every** rerun; ``mixed`` —
      neither (ties included);
    - ``median``: ``a_lower`` / ``a_higher`` / ``tied`` — by the sign of the median over the
      reruns of A - B;
    - ``flipped``: networks where A - B changes sign (or is 0 in some but not all) between
      reruns;
    - ``a_lower_fraction``: ``all.a_lower / networks`` with ``ci95``, its exact 95 %
      Clopper–Pearson interval; ``a_lower_fraction_per_rerun``: the smallest and largest
      share of networks with A < B in a single rerun;
    - ``sign_test_p``: two-sided exact sign test of ``all.a_lower`` against
      ``all.a_higher`` (mixed networks left out);
    - ``median_ratio``: the median over the networks of ``median(A) / median(B)`` (medians
      over the reruns; networks with ``median(B) > 0``), ``ci95`` a bootstrap interval over
      the networks (:data:`BOOTSTRAP_RESAMPLES` resamples, seeded by the study seed, the
      pair and the metric: reproducible).
    """
    out = []
    for a_name, b_name in pairs:
        entry: dict[str, Any] = {"a": a_name, "b": b_name, "metrics": {}}
        for metric in metrics:
            runs_a, a = rerun_table(rows, a_name, metric, repeats)
            runs_b, b = rerun_table(rows, b_name, metric, repeats)
            if runs_a != runs_b:
                continue
            keep = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
            a, b = a[keep], b[keep]
            n = int(a.shape[0])
            if n == 0:
                continue
            d = a - b
            lower_all = int(np.sum(np.all(d < 0, axis=1)))
            higher_all = int(np.sum(np.all(d > 0, axis=1)))
            med = np.median(d, axis=1)
            signs = np.sign(d)
            flipped = int(np.sum(signs.max(axis=1) != signs.min(axis=1)))
            per_rerun = np.mean(d < 0, axis=0)
            lo, hi = clopper_pearson(lower_all, n)
            entry["metrics"][metric] = {
                "networks": n,
                "drawn": {"a_lower": int(np.sum(d[:, 0] < 0)),
                          "a_higher": int(np.sum(d[:, 0] > 0))},
                "all": {"a_lower": lower_all, "a_higher": higher_all,
                        "mixed": n - lower_all - higher_all},
                "median": {"a_lower": int(np.sum(med < 0)), "a_higher": int(np.sum(med > 0)),
                           "tied": int(np.sum(med == 0))},
                "flipped": flipped,
                "a_lower_fraction": lower_all / n,
                "ci95": [lo, hi],
                "a_lower_fraction_per_rerun": [float(per_rerun.min()), float(per_rerun.max())],
                "sign_test_p": sign_test(lower_all, higher_all),
                "median_ratio": _median_ratio(np.median(a, axis=1), np.median(b, axis=1), seed,
                                              _key(a_name, b_name, metric)),
            }
        out.append(entry)
    return out
