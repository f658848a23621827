"""The paper's figures as PNG files (matplotlib, Agg backend).

- ``states.png``: hub velocity/position and each follower's velocity/position;
- ``energy.png``: closed-loop observed energy and power, hub stored energy and
  operator work;
- ``forces.png``: each node's force as received and after the controller;
- ``alpha.png``: damping per node (steps where the hub was held are shaded);
- ``dissipation.png``: cumulative dissipated energy per node and final shares;
- ``energy_power.png``: each node's energy flow ``E_i`` against its power ``P_i`` and
  time, one 3-D curve per node (the paper's impulse figure, panels b and d).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import metrics  # noqa: E402
from .simulator import SimResult  # noqa: E402

__all__ = ["write_figures", "FIGURES", "energy_power_figure"]

FIGURES = ("states.png", "energy.png", "forces.png", "alpha.png", "dissipation.png",
           "energy_power.png")


def _title(result: SimResult) -> str:
    c = result.scenario.controller
    q = np.diag(c.q) if np.allclose(c.q, np.diag(np.diag(c.q))) else c.q
    q_text = np.array2string(np.asarray(q), precision=4)
    return (f"{result.scenario.name} — {c.kind}/{c.solver}, Q={q_text}"
            + (" — DIVERGED" if result.diverged else ""))


def _shade_braked(ax, result: SimResult) -> None:
    if not np.any(result.braked):
        return
    ax.fill_between(result.time, 0, 1, where=result.braked, color="0.85", step="mid",
                    transform=ax.get_xaxis_transform(), label="hub held (α = ∞)")


def active_window(result: SimResult) -> float:
    """End of the interesting part of a run, s: the whole run unless it settles early.

    A run has settled at ``t`` when, after ``t``, neither the hub output nor any
    received force changes by more than 1e-6 of its peak. The figures show up to
    1.5 times that instant (at least 1 s).
    """
    if result.steps < 2:
        return float(result.time[-1]) if result.steps else 1.0
    with np.errstate(invalid="ignore"):
        signals = [result.output.reshape(result.steps, -1),
                   result.forces_received.reshape(result.steps, -1)]
        moving = np.zeros(result.steps - 1, dtype=bool)
        for sig in signals:
            change = np.abs(np.diff(sig, axis=0)).max(axis=1)
            peak = np.nanmax(np.abs(sig)) if np.any(np.isfinite(sig)) else 0.0
            moving |= ~(change <= 1e-6 * max(peak, 1e-12))
    if not np.any(moving):
        return 1.0
    last = float(result.time[np.nonzero(moving)[0][-1] + 1])
    return float(min(result.time[-1], max(1.0, 1.5 * last)))


def write_figures(result: SimResult, out_dir: Path) -> list[Path]:
    """Write the five figures of a run into ``out_dir``; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t = result.time
    names = result.scenario.node_names
    paths = []
    t_end = active_window(result)
    zoom = t_end < 0.999 * float(t[-1]) if t.size else False
    suffix = f" (nothing changes after t = {t_end / 1.5:.2f} s)" if zoom else ""

    def finish(axes_list, fig):
        for ax in axes_list:
            ax.set_xlim(0.0, t_end if zoom else float(t[-1]) if t.size else 1.0)
        axes_list[-1].set_xlabel("time [s]" + suffix)
        return fig

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axes[0].plot(t, result.output[:, 0], "k", lw=1.2, label="hub (y)")
    axes[1].plot(t, result.hub_position[:, 0], "k", lw=1.2, label="hub")
    for i, name in enumerate(names):
        axes[0].plot(t, result.follower_velocity[:, i, 0], lw=0.8, label=name)
        axes[1].plot(t, result.follower_position[:, i, 0], lw=0.8, label=name)
    axes[0].set_ylabel("velocity [m/s]")
    axes[1].set_ylabel("position [m]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(_title(result), fontsize=9)
    paths.append(_save(finish(list(axes), fig), out_dir / "states.png"))

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axes[0].plot(t, result.energy, "C0", lw=1.2, label="closed-loop observed energy E")
    axes[0].plot(t, result.hub_energy, "C1", lw=0.9, label="hub stored energy H")
    axes[0].plot(t, result.operator_work, "C2--", lw=0.9, label="operator work")
    axes[0].axhline(0.0, color="k", lw=0.5)
    axes[0].set_ylabel("energy [J]")
    axes[0].legend(loc="best", fontsize=8)
    power = np.diff(result.energy, prepend=0.0) / result.scenario.dt
    axes[1].plot(t, power, "C0", lw=0.8)
    axes[1].set_ylabel("power dE/dt [W]")
    axes[1].set_xlabel("time [s]")
    axes[0].set_title(_title(result), fontsize=9)
    paths.append(_save(finish(list(axes), fig), out_dir / "energy.png"))

    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names) + 1), sharex=True,
                             squeeze=False)
    for i, name in enumerate(names):
        ax = axes[i, 0]
        ax.plot(t, result.forces_received[:, i, 0], "C7", lw=0.9, label="received u")
        ax.plot(t, result.forces_modified[:, i, 0], "C3", lw=0.8, label="after controller u'")
        ax.set_ylabel(f"{name} [N]")
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].set_title(_title(result), fontsize=9)
    paths.append(_save(finish(list(axes[:, 0]), fig), out_dir / "forces.png"))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    finite = np.where(np.isfinite(result.alpha), result.alpha, np.nan)
    for i, name in enumerate(names):
        ax.plot(t, finite[:, i], lw=0.8, label=name)
    _shade_braked(ax, result)
    if np.nanmax(finite, initial=0.0) > 0:
        ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylabel("α [N·s/m]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(_title(result), fontsize=9)
    paths.append(_save(finish([ax], fig), out_dir / "alpha.png"))

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [3, 1]})
    for i, name in enumerate(names):
        axes[0].plot(t, result.dissipated[:, i], lw=1.0, label=name)
    axes[0].set_ylabel("dissipated energy [J]")
    axes[0].set_xlabel("time [s]")
    axes[0].legend(loc="upper left", fontsize=8)
    finish([axes[0]], fig)
    final = result.dissipated[-1] if result.steps else np.zeros(len(names))
    total = float(final.sum())
    shares = final / total if total > 0 else np.zeros_like(final)
    axes[1].bar(names, shares, color=[f"C{i}" for i in range(len(names))])
    axes[1].set_ylim(0, 1)
    axes[1].set_ylabel("share of dissipation")
    for i, s in enumerate(shares):
        axes[1].text(i, min(s + 0.03, 0.95), f"{s:.4g}", ha="center", fontsize=8)
    fig.suptitle(_title(result), fontsize=9)
    paths.append(_save(fig, out_dir / "dissipation.png"))
    paths.append(_save(energy_power_figure([(result, names)], _title(result),
                                           t_end if zoom else None), out_dir / "energy_power.png"))
    return paths


def energy_power_figure(runs, title: str, t_end: float | None = None, max_points: int = 4000):
    """Energy flow against power and time per node: one 3-D curve per node (and run).

    ``E_i[n] = Σ ΔT·u'_iᵀy`` and ``P_i = u'_iᵀy`` (:mod:`.metrics`), the paper's
    impulse-response panels. ``runs`` is a list of ``(SimResult, labels)``, one label
    per node; several runs share the axes. Time beyond ``t_end`` (s) is left out;
    long runs are thinned to ``max_points`` samples per curve.
    """
    fig = plt.figure(figsize=(9, 6.5))
    ax = fig.add_subplot(projection="3d")
    color = 0
    for result, labels in runs:
        if not result.steps:
            continue
        with np.errstate(all="ignore"):
            power = metrics.node_power(result.forces_modified, result.output)
            energy = metrics.node_energy(power, result.scenario.dt)
        t = result.time
        keep = slice(None) if t_end is None else t <= t_end
        t, power, energy = t[keep], power[keep], energy[keep]
        step = max(1, int(np.ceil(t.size / max_points)))
        for i, label in enumerate(labels):
            p = np.where(np.isfinite(power[::step, i]), power[::step, i], np.nan)
            e = np.where(np.isfinite(energy[::step, i]), energy[::step, i], np.nan)
            ax.plot(t[::step], p, e, lw=0.9, color=f"C{color}", label=label)
            color += 1
    ax.set_xlabel("time [s]")
    ax.set_ylabel("power P_i = u'_i·y [W]")
    ax.set_zlabel("energy E_i [J]")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=9)
    return fig


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
