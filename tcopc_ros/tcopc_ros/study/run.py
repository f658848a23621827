"""A whole study: draw the networks, run every variant on each, write the results.

Output folder:

- ``results.parquet``, ``results.csv`` — one row per run x variant (:mod:`.results`);
- ``study.json`` — the study, how it ran, per-variant fractions and quantiles;
- ``scenarios.jsonl`` — every sampled network (replay reads it);
- ``report.md`` and ``figures/*.png``.

Files are written only after every run finished.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError
from ..scenario import parse_scenario
from .execute import (
    DEFAULT_GROUP_SIZE,
    ENGINE,
    GroupResult,
    default_workers,
    make_groups,
    run_groups,
    stats_by_variant,
)
from .results import (
    build_rows,
    paired_metrics,
    paired_stability,
    variant_statistics,
    write_tables,
)
from .sampling import (
    Network,
    perturbed_scenario,
    sample_networks,
    value_columns,
    variant_scenario,
)
from .sensitivity import paired_verdicts, spread_statistics
from .spec import StudySpec

__all__ = ["run_study", "replay", "default_group_size", "check_variants", "STUDY_FORMAT"]

#: Version of the output folder's layout (study.json ``format``).
STUDY_FORMAT = 1


def default_group_size() -> int:
    """Runs per group (:data:`~.execute.DEFAULT_GROUP_SIZE`)."""
    return DEFAULT_GROUP_SIZE


def check_variants(spec: StudySpec, network: Network) -> None:
    """Validate the first network under every variant (and its first perturbed rerun) before
    anything runs (fast failure)."""
    for variant in spec.variants:
        where = f"variants.{variant.name}" if variant.overrides else "base with vary:"
        try:
            raw = variant_scenario(network.scenario, variant)
            parse_scenario(raw)
        except ConfigError as exc:
            raise ConfigError(f"{where} (run {network.run}): {exc.field}", exc.expected,
                              exc.actual) from None
        if not spec.repeats:
            continue
        try:
            raw = perturbed_scenario(raw, spec.perturb, spec.seed, network.run, 1)
        except ConfigError as exc:   # names perturb.paths[i]
            raise ConfigError(f"{exc.field} (run {network.run}, variant {variant.name})",
                              exc.expected, exc.actual) from None
        try:
            parse_scenario(raw)
        except ConfigError as exc:
            raise ConfigError(f"perturb (run {network.run}, variant {variant.name}, "
                              f"perturbation 1): {exc.field}", exc.expected,
                              exc.actual) from None


def _write_json(path: Path, data: Any) -> None:
    from ..sim.summary import json_safe

    path.write_text(json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n",
                    encoding="utf-8")


def run_study(spec: StudySpec, out: Path, workers: int | None = None,
              scheduler: str | None = None, group_size: int | None = None,
              on_runs: Callable[[int], None] | None = None,
              figures: bool = True) -> dict[str, Any]:
    """Run a study and write its output folder.

    Parameters
    ----------
    spec : StudySpec
    out : Path
        Existing, writable folder.
    workers : int, optional
        Local worker processes (default: every core). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler.
    group_size : int, optional
        Runs per group (default :func:`default_group_size`).
    on_runs : callable, optional
        Called with the number of runs each finished group completed (progress).
    figures : bool
        Draw ``report.md``'s figures (the report itself is always written).

    Returns
    -------
    dict
        The content of ``study.json``.
    """
    networks = sample_networks(spec)
    check_variants(spec, networks[0])
    repeats = spec.repeats
    tasks = [(n.run, v.name, perturbed_scenario(variant_scenario(n.scenario, v), spec.perturb,
                                                spec.seed, n.run, p) if p else
              variant_scenario(n.scenario, v), p)
             for n in networks for p in range(repeats + 1) for v in spec.variants]
    groups = make_groups(tasks, group_size or default_group_size())
    workers = workers or default_workers()

    def progress(result: GroupResult) -> None:
        if on_runs is not None:
            on_runs(len(result.summaries))

    start = time.perf_counter()
    results = run_groups(groups, workers=workers, scheduler=scheduler, on_group=progress)
    wall = time.perf_counter() - start
    engine = "+".join(sorted({r.engine for r in results})) or ENGINE
    summaries = {(run, variant, p): summary
                 for r in results for run, variant, summary, p in r.summaries}

    variants = [v.name for v in spec.variants]
    columns_in = value_columns(spec)
    rows = build_rows(networks, variants, summaries, columns_in, spec.max_nodes, repeats)
    columns = write_tables(rows, out)
    # the per-variant and network-by-network statistics are those of the networks as drawn
    # (rerun 0): the same numbers a study without perturb: reports
    drawn = [r for r in rows if not r.get("perturbation")] if repeats else rows
    with open(out / "scenarios.jsonl", "w", encoding="utf-8") as handle:
        for n in networks:
            handle.write(json.dumps({"run": n.run, "grid_point": n.grid_point,
                                     "replicate": n.replicate, "attempts": n.attempts,
                                     "active_nodes": n.active_nodes, "values": n.values,
                                     "scenario": n.scenario}) + "\n")
    per_variant = variant_statistics(drawn, variants, exclude=set(columns_in))
    for name, entry in stats_by_variant(results).items():
        per_variant[name]["compute_time_s"] = entry["compute_time_s"]
        per_variant[name]["runs_per_compute_s"] = (
            entry["runs"] / entry["compute_time_s"] if entry["compute_time_s"] > 0 else None)
    study = {
        "format": STUDY_FORMAT,
        "name": spec.name,
        "study": spec.source,
        "base_scenario": spec.base_public,
        "variants_order": variants,
        "variant_overrides": {v.name: {p.text: value for p, value in v.overrides}
                              for v in spec.variants},
        "networks": spec.total_runs,
        "rows": len(rows),
        "value_columns": columns_in,
        "columns": columns,
        "run": {"engine": engine, "groups": len(groups),
                "where": f"Dask scheduler {scheduler}" if scheduler else
                f"{min(workers, len(groups))} local worker process(es)",
                "wall_time_s": wall, "runs_per_s": len(rows) / wall if wall > 0 else None},
        "variants": per_variant,
        "paired": paired_stability(drawn, variants),
    }
    from .report import available_metrics, write_report

    shown = available_metrics(spec, columns)[0]
    if study["paired"]:
        study["paired"]["metrics"] = paired_metrics(drawn, variants, shown)
    if repeats:
        study["perturb"] = {"repeats": repeats, "relative": spec.perturb.relative,
                            "paths": [p.text for p in spec.perturb.paths]}
        study["sensitivity"] = spread_statistics(rows, variants, shown, repeats)
    if spec.verdict_pairs:
        study["paired_verdicts"] = paired_verdicts(rows, spec.verdict_pairs, shown, repeats,
                                                   spec.seed)
    write_report(out, spec, rows, study, columns, figures=figures)
    tmp = out / ".study.json.tmp"
    _write_json(tmp, study)
    os.replace(tmp, out / "study.json")
    return study


def replay(folder: Path, run: int, variant: str | None,
           perturbation: int = 0) -> tuple[dict, str]:
    """The concrete scenario mapping of one run of a finished study, and its YAML text.

    ``perturbation`` picks a perturbed rerun of a study with ``perturb:`` (0: the network
    as drawn); its perturbed numbers are written exactly (``repr`` round-trips).

    Raises
    ------
    ConfigError
        No study in ``folder``, an unknown run id, variant or perturbation.
    """
    try:
        study = json.loads((folder / "study.json").read_text(encoding="utf-8"))
        overrides = study["variant_overrides"]
        order = study["variants_order"]
    except (OSError, ValueError, KeyError):
        raise ConfigError("--replay", "a folder written by tcopc_study (with study.json)",
                          str(folder)) from None
    if variant is None:
        if len(order) > 1:
            raise ConfigError("--variant", "one of " + ", ".join(order) + " (the study has "
                              "several)", None)
        variant = order[0]
    if variant not in overrides:
        raise ConfigError("--variant", "one of " + ", ".join(order), variant)
    network = None
    try:
        with open(folder / "scenarios.jsonl", encoding="utf-8") as handle:
            for line in handle:
                entry = json.loads(line)
                if entry["run"] == run:
                    network = entry["scenario"]
                    break
    except (OSError, ValueError, KeyError):
        raise ConfigError("--replay", "a folder with a readable scenarios.jsonl",
                          str(folder)) from None
    if network is None:
        raise ConfigError("RUN_ID", f"a run id from 0 to {study.get('networks', 0) - 1}", run)
    from .paths import parse_path
    from .spec import Variant

    chosen = Variant(variant, tuple((parse_path(p, f"variants.{variant}.{p}"), v)
                                    for p, v in overrides[variant].items()))
    scenario = variant_scenario(network, chosen)
    if perturbation:
        from .spec import parse_perturb

        info = study.get("perturb") or {}
        repeats = info.get("repeats", 0)
        if not 0 <= perturbation <= repeats:
            raise ConfigError("--perturbation", f"a rerun from 0 to {repeats} (the study's "
                              "perturb.repeats)", perturbation)
        spec = parse_perturb(info, "study.json perturb")
        scenario = perturbed_scenario(scenario, spec, int(study["study"].get("seed", 0)), run,
                                      perturbation)
    parse_scenario(scenario)
    rerun = f", perturbed rerun {perturbation}" if perturbation else ""
    header = (f"# Run {run}, variant {variant}{rerun}, of study {study.get('name')} "
              f"(written by tcopc_study --replay).\n"
              f"# Run it: tcopc_sim --scenario THIS_FILE --out DIR\n")
    text = header + yaml.safe_dump(scenario, sort_keys=False, allow_unicode=True)
    return scenario, text
