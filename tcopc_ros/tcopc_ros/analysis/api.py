"""The analysis of recorded runs end to end: :func:`analyze` (what ``tcopc_analyze`` runs).

Exit codes: 0 the report was written, every invariant holds and the run is
complete; 1 the report was written and an invariant failed; 2 bad input (missing,
corrupt, empty or truncated-beyond-recovery bag, missing topic, unusable output
folder, a scenario ``--compare-sim`` cannot rebuild): one line on stderr, nothing
written; 3 the report was written and every invariant holds on what was recorded,
but the run is incomplete (:mod:`.completion`: fewer steps than planned, stopped
early, or no final hub status). 1 wins over 3.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import ConfigError
from ..wire.bag.reader import BagError, read_bag
from .accounting import Recomputed, recompute
from .completion import completion
from .faults import fault_report
from .invariants import Check, check_all
from .network import network_metrics
from .recording import Recording, full_scenario, reconstruct, run_label
from .report import markdown_multi, markdown_single, multi_report, run_report, write_report

__all__ = ["analyze", "analyze_recordings", "load_recordings", "RunAnalysis", "EXIT_OK",
           "EXIT_INVARIANT", "EXIT_BAD_INPUT", "EXIT_INCOMPLETE", "PROG"]

PROG = "tcopc_analyze"
EXIT_OK, EXIT_INVARIANT, EXIT_BAD_INPUT, EXIT_INCOMPLETE = 0, 1, 2, 3


@dataclass
class RunAnalysis:
    """Everything computed for one run (the report is ``report``)."""

    rec: Recording
    rc: Recomputed
    checks: list[Check]
    report: dict
    out_dir: Path
    series: object = None
    extra: dict = field(default_factory=dict)

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.status == "fail"]

    @property
    def complete(self) -> bool:
        return bool(self.report["complete"])


def _unique_labels(paths: list[Path]) -> list[str]:
    labels, seen = [], {}
    for p in paths:
        base = run_label(p)
        seen[base] = seen.get(base, 0) + 1
        labels.append(base if seen[base] == 1 else f"{base}-{seen[base]}")
    return labels


def load_recordings(bags: list[str | Path], recover: bool = True) -> list[Recording]:
    """Read and reconstruct every bag (BagError on the first bad one)."""
    paths = [Path(b) for b in bags]
    labels = _unique_labels(paths)
    out = []
    for p, label in zip(paths, labels):
        raw = read_bag(p, recover=recover)
        out.append(reconstruct(raw, p, label))
    return out


def _node_velocity(rec: Recording) -> np.ndarray | None:
    streams = [rec.stream(name, "cmd_in") for name in rec.names]
    if any(s is None for s in streams):
        return None
    return np.stack([rec.on_hub_steps(s) for s in streams], axis=1)


def _title(rec: Recording) -> str:
    q = rec.q
    q_text = np.array2string(np.diag(q) if np.allclose(q, np.diag(np.diag(q))) else q,
                             precision=4)
    return (f"{rec.label}: {rec.info.get('scenario_name', '')} — {rec.controller}/{rec.solver}, "
            f"Q={q_text} (recorded)")


def export_trajectories(rec: Recording, result, out_dir: Path, fmt: str) -> Path:
    """Write a recording's time series (the ``tcopc_sim --trajectories`` columns) to
    ``out_dir/trajectories.<fmt>``; a recording adds ``wall_time`` and ``energy_reported``."""
    from ..sim.trajectories import FORMATS, trajectory_columns, write_trajectories

    columns = trajectory_columns(result, {"wall_time": rec.wall,
                                          "energy_reported": rec.state["energy"][:, 0]})
    return write_trajectories(columns, out_dir / f"trajectories{FORMATS[fmt]}", fmt)


def _analyze_one(rec: Recording, out_dir: Path, compare_sim: bool, figures: bool,
                 export: str | None = None, reference: Recording | None = None) -> RunAnalysis:
    from ..sim.summary import summarize
    from .runsummary import as_sim_result, with_channel

    rc = recompute(rec)
    checks = check_all(rec, rc)
    result = as_sim_result(rec, rc)
    summary = with_channel(summarize(result), rec)
    samples: dict = {}
    network = network_metrics(rec, samples)
    faults = fault_report(rec)
    energy_check = next(c for c in checks if c.name == "energy_matches_report")
    compare = None
    series = None
    fig_paths: list[str] = []
    out_dir.mkdir(parents=True, exist_ok=True)
    if figures or compare_sim or reference is not None:
        from .figures import Series

        series = Series(rec.label, result, rec.weights, _title(rec),
                        energy_reported=rec.state["energy"][:, 0],
                        first_mismatch=energy_check.first_time,
                        node_velocity=_node_velocity(rec),
                        node_velocity_label="command received (cmd_in)", delays=samples)
    if figures:
        from .figures import write_all

        fig_paths = [p.name for p in write_all([series], out_dir)]
    if compare_sim or reference is not None:
        compare = _compare(rec, result, summary, series, out_dir, figures, reference)
    report = run_report(rec, rc, summary, network, checks, fig_paths, compare, faults,
                        completion(rec))
    if export == "foxglove":
        from .viewer_export import VIEWER_FILE, write_viewer_mcap

        report["viewer"] = write_viewer_mcap(rec, result, samples, out_dir / VIEWER_FILE).name
    elif export:
        report["trajectories"] = export_trajectories(rec, result, out_dir, export).name
    return RunAnalysis(rec, rc, checks, report, out_dir, series)


def _compare(rec, result, summary, series, out_dir: Path, figures: bool,
             reference: Recording | None = None) -> dict:
    """The ``compare_sim`` section: the run against a fresh offline simulation of its
    scenario, or (``reference``) against another recorded run, e.g. its offline bag."""
    from ..sim.summary import summarize
    from .compare import compare_signals, compare_summaries, simulate_like
    from .runsummary import as_sim_result, with_channel

    start = time.perf_counter()
    if reference is None:
        sim = simulate_like(rec)
        ref = {"kind": "simulation"}
        label, title = "simulation", f"{rec.label} (offline simulation)"
        velocity, velocity_label = sim.follower_velocity, "follower velocity"
    else:
        sim = as_sim_result(reference, recompute(reference))
        ref = {"kind": "bag", "label": reference.label, "path": str(reference.source)}
        label, title = reference.label, f"{reference.label} (recorded)"
        velocity, velocity_label = _node_velocity(reference), "command received (cmd_in)"
    sim_summary = summarize(sim) if reference is None else \
        with_channel(summarize(sim), reference)
    out = {"reference": ref, "summary": compare_summaries(summary, sim_summary),
           "signals": compare_signals(result, sim), "sim_summary": sim_summary,
           "sim_wall_time_s": time.perf_counter() - start, "figures": []}
    if figures:
        from .figures import Series, write_all

        sim_series = Series(label, sim, rec.weights, title, node_velocity=velocity,
                            node_velocity_label=velocity_label)
        recorded = Series(f"{rec.label} (recorded)", series.result, series.weights, series.title,
                          energy_reported=None, node_velocity=series.node_velocity)
        sub = out_dir / "compare_sim"
        out["figures"] = [f"compare_sim/{p.name}"
                          for p in write_all([recorded, sim_series], sub, delays=False)]
    return out


def analyze_recordings(recordings: list[Recording], out: Path, compare_sim: bool = False,
                       figures: bool = True, export: str | None = None,
                       reference: Recording | None = None,
                       ) -> tuple[int, list[RunAnalysis], dict]:
    """Analyze loaded recordings into ``out``; return (exit code, per-run results, report)."""
    from .figures import write_all

    single = len(recordings) == 1
    runs = []
    for rec in recordings:
        run_dir = out if single else out / "runs" / rec.label
        runs.append(_analyze_one(rec, run_dir, compare_sim, figures, export, reference))
    if single:
        report = runs[0].report
        write_report(out, report, markdown_single(report))
    else:
        for r in runs:
            write_report(r.out_dir, r.report, markdown_single(r.report))
        overlay = []
        if figures:
            overlay = [p.name for p in write_all([r.series for r in runs], out)]
        dirs = [str(r.out_dir.relative_to(out)) for r in runs]
        report = multi_report([r.report for r in runs], dirs, overlay)
        write_report(out, report, markdown_multi(report))
    code = EXIT_INVARIANT if any(r.failed for r in runs) else \
        EXIT_INCOMPLETE if not all(r.complete for r in runs) else EXIT_OK
    return code, runs, report


def _line(run: RunAnalysis, out: Path) -> str:
    r = run.report
    acc, net = r["accounting"], r["network"]
    loss = net["loss_fraction"]
    p99 = [e["relay_log"]["error_p99"] for link in net["delays"].values()
           for e in link.values() if e.get("relay_log") and e["relay_log"]["samples"]]
    verdict = ("invariants hold" if not run.failed else
               "FAILED " + ", ".join(c.name for c in run.failed))
    if not run.complete:
        verdict = f"INCOMPLETE run ({r['completion']['summary']}); {verdict} on the recorded steps"
    return (f"{PROG}: {run.rec.label}: {r['steps']} steps {r['controller']}/{r['solver']}: "
            f"{verdict}; |E recomputed - reported| max {acc['energy_max_abs_diff']:.3g} J, "
            f"min energy {acc['recomputed_min_energy']:.3g} J, network loss "
            + ("-" if loss is None else f"{100 * loss:.2f} %")
            + (f", delay error p99 {1e3 * max(p99):.2f} ms" if p99 else "")
            + f"; faults: {r['faults']['summary']}"
            + f" -> {out / 'report.json'}")


def analyze(bags: list[str | Path], out: str | Path, compare_sim: bool = False, *,
            figures: bool = True, recover: bool = True, quiet: bool = False,
            export: str | None = None, compare_bag: str | Path | None = None,
            stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """Analyze recorded bags into ``out`` (``report.json``, ``report.md``, figures).

    Parameters
    ----------
    bags : list of path
        Bag folders, run folders (holding ``bag/``) or ``.mcap``/``.db3`` files.
    out : path
        Output folder (created if missing).
    compare_sim : bool
        Also run the offline simulator on each bag's scenario and compare.
    figures : bool
        Write the PNG figures.
    recover : bool
        Read what is there in a cut MCAP file (False: exit 2 instead).
    quiet : bool
        No summary line on stdout (errors and failures still go to stderr).
    compare_bag : path, optional
        Compare each run with this recorded run instead of a fresh simulation (e.g. the
        offline bag ``tcopc_sim --bag`` wrote for the same scenario); excludes ``compare_sim``.
    export : {"parquet", "csv", "foxglove"}, optional
        Also write each run's time series (``trajectories.parquet``/``.csv``, the
        columns of ``tcopc_sim --trajectories``), or (``foxglove``) its viewer channels,
        one message per hub step, to ``viewer.mcap`` (:mod:`.viewer_export`).

    Returns
    -------
    int
        0 written, every invariant holds and the run is complete; 1 an invariant
        failed; 2 bad input; 3 every invariant holds but a run is incomplete.
    """
    from ..console import make_output_dir

    stdout = stdout or sys.stdout
    stderr = stderr or sys.stderr

    def error(text: str) -> int:
        stderr.write(f"{PROG}: error: {' '.join(str(text).split())}\n")
        return EXIT_BAD_INPUT

    if not bags:
        return error("no bag given")
    if compare_sim and compare_bag is not None:
        return error("--compare-sim and --compare-bag: give one reference, not both")
    try:
        recordings = load_recordings(list(bags), recover=recover)
    except BagError as exc:
        return error(str(exc))
    reference = None
    if compare_bag is not None:
        try:
            reference = reconstruct(read_bag(compare_bag, recover=recover), compare_bag)
        except BagError as exc:
            return error(f"--compare-bag: {exc}")
        for rec in recordings:
            if rec.names != reference.names or rec.dof != reference.dof:
                return error(f"--compare-bag: {rec.source} has the nodes {rec.names} (dof "
                             f"{rec.dof}), {compare_bag} has {reference.names} (dof "
                             f"{reference.dof})")
    if compare_sim:
        for rec in recordings:
            try:
                full_scenario(rec)
            except ConfigError as exc:
                return error(f"--compare-sim: {rec.source}: cannot rebuild the scenario ({exc})")
    try:
        out_dir = make_output_dir(out)
    except ConfigError as exc:
        return error(str(exc))
    for rec in recordings:
        for w in rec.raw.warnings:
            stderr.write(f"{PROG}: warning: {rec.label}: {w}\n")
    code, runs, _report = analyze_recordings(recordings, out_dir, compare_sim, figures, export,
                                             reference)
    for run in runs:
        for c in run.failed:
            stderr.write(f"{PROG}: {run.rec.label}: invariant {c.name} FAILED: {c.detail}\n")
        if not quiet:
            stdout.write(_line(run, run.out_dir) + "\n")
    if not quiet and len(runs) > 1:
        stdout.write(f"{PROG}: {len(runs)} runs -> {out_dir / 'report.json'}\n")
    stdout.flush()
    return code
