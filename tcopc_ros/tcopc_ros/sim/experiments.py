"""The paper's experiments offline: the cases, the comparison table, the overlays, the sweep.

Used by ``scripts/reproduce_paper.py`` (and so by ``./scripts/demo``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..scenario import Scenario, load_scenario, parse_scenario
from .engine import run
from .simulator import SimResult
from .summary import summarize

__all__ = ["Case", "PAPER_CASES", "Q_CASES", "run_case", "comparison_rows", "comparison_markdown",
           "sweep", "SWEEP_AXES", "write_q_overlay", "write_sweep_figure"]

#: The paper's three distribution cases (diagonals of Q).
Q_CASES = {"Q = I": [1.0, 1.0, 1.0], "Q = diag(1, 1e-4, 1)": [1.0, 1e-4, 1.0],
           "Q = diag(1, 1e4, 1)": [1.0, 1e4, 1.0]}


@dataclass(frozen=True)
class Case:
    """One run of the reproduction: a built-in scenario plus overrides."""

    slug: str
    scenario: str
    controller: str
    solver: str = "exact"
    q: tuple[float, ...] | None = None

    def build(self) -> Scenario:
        return load_scenario(self.scenario).with_overrides(
            controller=self.controller, solver=self.solver,
            q=list(self.q) if self.q is not None else None)


PAPER_CASES: tuple[Case, ...] = (
    Case("impulse-tcopc", "paper-impulse", "tcopc"),
    Case("impulse-none", "paper-impulse", "none"),
    Case("impulse-tcopc-explicit", "paper-impulse", "tcopc", "explicit"),
    Case("impulse-tdpa", "paper-impulse", "tdpa"),
    Case("impulse-tdpa-explicit", "paper-impulse", "tdpa", "explicit"),
    Case("sine-tcopc-q-identity", "paper-sine", "tcopc", q=(1.0, 1.0, 1.0)),
    Case("sine-tcopc-q-node2-low", "paper-sine", "tcopc", q=(1.0, 1e-4, 1.0)),
    Case("sine-tcopc-q-node2-high", "paper-sine", "tcopc", q=(1.0, 1e4, 1.0)),
    Case("sine-none", "paper-sine", "none"),
    Case("sine-tcopc-explicit", "paper-sine", "tcopc", "explicit"),
    Case("sine-tdpa", "paper-sine", "tdpa"),
    Case("sine-tdpa-explicit", "paper-sine", "tdpa", "explicit"),
)


def run_case(case: Case, out_dir: Path | None = None,
             progress: Callable[[int, int], None] | None = None,
             ) -> tuple[SimResult, dict[str, Any]]:
    """Run one case; with ``out_dir`` write its figures and ``summary.json`` there."""
    result = run(case.build(), progress=progress)
    summary = summarize(result)
    summary["case"] = case.slug
    if out_dir is not None:
        from .figures import write_figures
        from .summary import write_json

        out_dir.mkdir(parents=True, exist_ok=True)
        write_figures(result, out_dir)
        write_json(out_dir / "summary.json", summary)
    return result, summary


def comparison_rows(summaries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The side-by-side table: one row per case."""
    rows = []
    for s in summaries:
        shares = s["dissipation_share"]
        rows.append({
            "case": s["case"], "scenario": s["scenario"], "controller": s["controller"],
            "solver": s["solver"], "diverged": s["diverged"],
            "min_energy": s["min_energy"], "dissipated_total": s["dissipated_total"],
            "dissipation_share": shares,
            "peak_force_modification": s["peak_force_modification"],
            "hub_speed_final": s["hub_speed_final"], "final_position": s["final_position"][0],
            "held_fraction": s["braked_steps"] / max(1, s["steps"]),
            "steps": s["steps"], "steps_planned": s["steps_planned"],
        })
    return rows


def _fmt(value: float) -> str:
    if value is None or not np.isfinite(value):
        return "—"
    return f"{value:.3g}"


def comparison_markdown(rows: list[dict[str, Any]]) -> str:
    """Render :func:`comparison_rows` as a Markdown table."""
    head = ("| case | controller/solver | outcome | min E [J] | dissipated [J] | shares "
            "(node1, node2, node3) | peak force mod. [N] | final |y| [m/s] | final x [m] "
            "| hub held |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        outcome = (f"diverged at {r['steps'] / 1000:.2f} s" if r["diverged"] else "stable")
        shares = ", ".join(f"{x:.4g}" for x in r["dissipation_share"])
        lines.append(
            f"| {r['case']} | {r['controller']}/{r['solver']} | {outcome} "
            f"| {_fmt(r['min_energy'])} "
            f"| {_fmt(r['dissipated_total'])} | {shares} | {_fmt(r['peak_force_modification'])} "
            f"| {_fmt(r['hub_speed_final'])} | {_fmt(r['final_position'])} "
            f"| {100 * r['held_fraction']:.0f} % |")
    return head + "\n".join(lines) + "\n"


def write_q_overlay(results: dict[str, SimResult], path: Path) -> Path:
    """The three Q cases side by side: dissipated energy per node and the final shares."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(results), figsize=(4.2 * len(results), 6.5), squeeze=False)
    for col, (label, result) in enumerate(results.items()):
        names = result.scenario.node_names
        for i, name in enumerate(names):
            axes[0, col].plot(result.time, result.dissipated[:, i], lw=1.0, label=name)
        axes[0, col].set_title(label, fontsize=10)
        axes[0, col].set_xlabel("time [s]")
        final = result.dissipated[-1]
        shares = final / final.sum() if final.sum() > 0 else final
        expected = result.scenario.controller.weights
        x = np.arange(len(names))
        axes[1, col].bar(x - 0.2, shares, 0.4, label="measured", color="C0")
        axes[1, col].bar(x + 0.2, expected, 0.4, label="(Q⁻¹1)ᵢ/(1ᵀQ⁻¹1)", color="C1")
        axes[1, col].set_xticks(x, names)
        axes[1, col].set_ylim(0, 1.05)
        for i, sh in enumerate(shares):
            axes[1, col].text(i - 0.2, min(sh + 0.03, 0.97), f"{sh:.4g}", ha="center", fontsize=7)
    axes[0, 0].set_ylabel("dissipated energy [J]")
    axes[1, 0].set_ylabel("share of dissipation")
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    fig.suptitle("paper-sine, TCoPC (exact): dissipation split by Q", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------ sweep
#: The modelling choices the paper leaves open, and the values swept.
SWEEP_AXES: dict[str, tuple[float, ...]] = {
    "follower_bandwidth": (10.0, 30.0, 100.0, 300.0, 1000.0),   # rad/s
    "split": (0.1, 0.25, 0.5, 0.75, 0.9),                        # forward share of the round trip
    "dt": (0.0005, 0.001, 0.002, 0.004),                         # s
}
DEFAULTS = {"follower_bandwidth": 100.0, "split": 0.5, "dt": 0.001}


def _variant(base: str, axis: str, value: float) -> Scenario:
    raw = copy.deepcopy(load_scenario(base).source)
    if axis == "dt":
        raw["dt"] = value
    for node in raw["nodes"]:
        if axis == "follower_bandwidth":
            node["follower_bandwidth"] = value
        elif axis == "split":
            node["delay"]["split"] = value
    return parse_scenario(raw)


def sweep(bases: tuple[str, ...] = ("paper-impulse", "paper-sine"),
          axes: dict[str, tuple[float, ...]] | None = None,
          progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run TCoPC (exact, Q = I) and no stabilizer over each axis, the others at their defaults."""
    axes = SWEEP_AXES if axes is None else axes
    rows = []
    for base in bases:
        for axis, values in axes.items():
            for value in values:
                for controller in ("tcopc", "none"):
                    scenario = _variant(base, axis, value).with_overrides(controller=controller)
                    summary = summarize(run(scenario))
                    summary.update(base=base, axis=axis, value=value)
                    rows.append(summary)
                    if progress is not None:
                        progress(f"{base} {axis}={value:g} {controller}: "
                                 f"{'diverged' if summary['diverged'] else 'stable'}")
    return rows


def write_sweep_figure(rows: list[dict[str, Any]], path: Path) -> Path:
    """One column per swept choice; rows: settling, held hub, energy floor, divergence."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_names = list(dict.fromkeys(r["axis"] for r in rows))
    bases = list(dict.fromkeys(r["base"] for r in rows))
    fig, axes = plt.subplots(4, len(axes_names), figsize=(4.3 * len(axes_names), 10.5),
                             squeeze=False)
    labels = {"follower_bandwidth": "follower bandwidth ω_f [rad/s]",
              "split": "forward share of the round-trip delay", "dt": "sampling period ΔT [ms]"}
    scale = {"dt": 1000.0}
    for col, axis in enumerate(axes_names):
        k = scale.get(axis, 1.0)
        for b, base in enumerate(bases):
            sel = [r for r in rows if r["axis"] == axis and r["base"] == base]
            tc = [r for r in sel if r["controller"] == "tcopc"]
            no = [r for r in sel if r["controller"] == "none"]
            xs = [k * r["value"] for r in tc]
            settle = [r["settling_time"] if r["settling_time"] is not None else np.nan for r in tc]
            axes[0, col].plot(xs, settle, "o-", color=f"C{b}", label=base)
            held = [100.0 * r["braked_steps"] / max(1, r["steps"]) for r in tc]
            axes[1, col].plot(xs, held, "o-", color=f"C{b}", label=base)
            floor = [max(-r["min_energy"], 1e-18) for r in tc]
            axes[2, col].semilogy(xs, floor, "o-", color=f"C{b}", label=base)
            t_div = [r["steps"] * r["dt"] if r["diverged"] else np.nan for r in no]
            axes[3, col].plot([k * r["value"] for r in no], t_div, "s--", color=f"C{b}",
                              label=base)
        default = DEFAULTS.get(axis)
        for row in range(4):
            if axis == "follower_bandwidth":
                axes[row, col].set_xscale("log")
            if default is not None:
                axes[row, col].axvline(k * default, color="0.6", lw=0.8, ls=":")
        axes[3, col].set_xlabel(labels.get(axis, axis))
    axes[0, 0].set_ylabel("TCoPC: settling time [s]\n(|y| < 1 % of peak)")
    axes[1, 0].set_ylabel("TCoPC: steps with the hub held [%]")
    axes[2, 0].set_ylabel("TCoPC: max(−min E, 1e-18) [J]")
    axes[3, 0].set_ylabel("no stabilizer:\ntime to divergence [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Sensitivity to the choices the paper leaves open (dotted: defaults)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
