"""PNG figures of recorded runs (matplotlib, Agg): the paper's five and the delays.

Every function takes a list of :class:`Series`. With one series the figure
has the offline figures' layout (one colour per node); with several (several
bags, or a recording and its simulation) the runs are overlaid, one colour
per run, one panel per node where nodes would otherwise share an axis.

- ``states.png``: hub velocity y (and, single run, each node's received
  command ``cmd_in`` on the hub's time base, or the simulated follower
  velocity) and hub position;
- ``energy.png``: closed-loop energy recomputed (and as reported by the hub,
  with the first mismatch marked), hub stored energy, operator work; power;
- ``forces.png``: each node's force as received and after the controller;
- ``alpha.png``: damping α per node (steps where the hub was held shaded);
- ``dissipation.png``: cumulative dissipated energy and each node's share
  (the weights w prescribed by Q as black markers);
- ``delays.png``: per link and direction, target and actual injected delay
  against send time (relay/log; the recorder-timestamp estimate in grey);
- ``energy_power.png``: each node's energy flow ``E_i`` against its power ``P_i``
  and time, one 3-D curve per node (and run), as ``tcopc_sim`` draws it.

Long series are reduced to a min/max envelope of at most ~6000 points per
line, so narrow spikes stay visible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..sim.figures import active_window, energy_power_figure  # noqa: E402
from ..sim.simulator import SimResult  # noqa: E402

__all__ = ["Series", "write_all", "FIGURES", "DELAY_FIGURE"]

FIGURES = ("states.png", "energy.png", "forces.png", "alpha.png", "dissipation.png",
           "energy_power.png")
DELAY_FIGURE = "delays.png"
_MAX_POINTS = 6000


@dataclass
class Series:
    """One run to draw.

    Attributes
    ----------
    label : str
    result : SimResult
        Trajectories (a recording's view or a simulation).
    weights : ndarray
        Distribution weights w of the run's Q.
    title : str
    energy_reported : ndarray or None
        The hub's reported energy (recordings), J.
    first_mismatch : float or None
        Time of the first energy mismatch, s.
    node_velocity : ndarray or None, shape (N, M, dof)
        Velocity at each node: received command (recordings) or follower (simulation).
    node_velocity_label : str
    delays : dict or None
        link → direction → :func:`.network.delay_samples` result.
    """

    label: str
    result: SimResult
    weights: np.ndarray
    title: str
    energy_reported: np.ndarray | None = None
    first_mismatch: float | None = None
    node_velocity: np.ndarray | None = None
    node_velocity_label: str = "command at node"
    delays: dict | None = field(default=None)

    @property
    def names(self) -> list[str]:
        return list(self.result.scenario.node_names)


def _decimate(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of ``v(t)`` with at most about ``_MAX_POINTS`` points."""
    n = t.size
    if n <= _MAX_POINTS:
        return t, v
    bucket = int(np.ceil(n / (_MAX_POINTS // 2)))
    pad = (-n) % bucket
    vv = np.concatenate([v, np.full(pad, np.nan)]).reshape(-1, bucket)
    hi = np.where(np.isnan(vv), -np.inf, vv).argmax(axis=1)
    lo = np.where(np.isnan(vv), np.inf, vv).argmin(axis=1)
    base = np.arange(vv.shape[0]) * bucket
    idx = np.unique(np.concatenate([base + lo, base + hi]))
    idx = idx[idx < n]
    return t[idx], v[idx]


def _line(ax, t, v, *args, **kwargs) -> None:
    v = np.where(np.isfinite(v), v, np.nan)
    ax.plot(*_decimate(t, v), *args, **kwargs)


def _t_end(series: list[Series]) -> float:
    ends = [active_window(s.result) for s in series if s.result.steps]
    return max(ends) if ends else 1.0


def _finish(axes, series: list[Series], fig) -> None:
    t_end = max(_t_end(series), max(s.result.scenario.dt for s in series))
    for ax in axes:
        ax.set_xlim(0.0, t_end)
    axes[-1].set_xlabel("time [s]")


def _title(series: list[Series]) -> str:
    if len(series) == 1:
        return series[0].title
    return " vs ".join(s.label for s in series)


def _shade_held(ax, s: Series) -> None:
    held = s.result.braked
    if np.any(held):
        ax.fill_between(s.result.time, 0, 1, where=held, color="0.88", step="mid",
                        transform=ax.get_xaxis_transform(), label="hub held (α = ∞)")


def _save(fig, path: Path) -> Path:
    # Fixed margins in inches instead of tight_layout (which renders every figure twice).
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.95 / w, right=1 - 0.15 / w, bottom=0.55 / h, top=1 - 0.45 / h,
                        hspace=0.3, wspace=0.28)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def fig_states(series: list[Series], path: Path) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    single = len(series) == 1
    for k, s in enumerate(series):
        r, color = s.result, "k" if single else f"C{k}"
        _line(axes[0], r.time, r.output[:, 0], color=color, lw=1.2,
              label="hub (y)" if single else f"{s.label}: hub y")
        _line(axes[1], r.time, r.hub_position[:, 0], color=color, lw=1.2,
              label="hub" if single else s.label)
        if single and s.node_velocity is not None:
            for i, name in enumerate(s.names):
                _line(axes[0], r.time, s.node_velocity[:, i, 0], color=f"C{i}", lw=0.8,
                      label=f"{name} ({s.node_velocity_label})")
    axes[0].set_ylabel("velocity [m/s]")
    axes[1].set_ylabel("position [m]")
    axes[0].legend(loc="upper right", fontsize=7)
    if not single:
        axes[1].legend(loc="upper right", fontsize=7)
    axes[0].set_title(_title(series), fontsize=9)
    _finish(axes, series, fig)
    return _save(fig, path)


def fig_energy(series: list[Series], path: Path) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    single = len(series) == 1
    for k, s in enumerate(series):
        r = s.result
        c = "C0" if single else f"C{k}"
        tag = "" if single else f"{s.label}: "
        _line(axes[0], r.time, r.energy, color=c, lw=1.2,
              label=f"{tag}closed-loop energy E (recomputed)")
        if s.energy_reported is not None:
            _line(axes[0], r.time, s.energy_reported, color="C3" if single else c, lw=0.9,
                  ls="--", label=f"{tag}E reported by the hub")
        if single:
            _line(axes[0], r.time, r.hub_energy, color="C1", lw=0.9, label="hub stored energy H")
            _line(axes[0], r.time, r.operator_work, color="C2", lw=0.9, ls=":",
                  label="operator work")
        if s.first_mismatch is not None:
            for ax in axes:
                ax.axvline(s.first_mismatch, color="C3", lw=0.8, ls="-.")
            axes[0].annotate("first mismatch", (s.first_mismatch, 0.95), color="C3", fontsize=7,
                             xycoords=("data", "axes fraction"))
        power = np.diff(r.energy, prepend=0.0) / r.scenario.dt
        _line(axes[1], r.time, power, color=c, lw=0.8, label=s.label)
    axes[0].axhline(0.0, color="k", lw=0.5)
    axes[0].set_ylabel("energy [J]")
    axes[0].legend(loc="best", fontsize=7)
    axes[1].set_ylabel("power dE/dt [W]")
    if not single:
        axes[1].legend(loc="upper right", fontsize=7)
    axes[0].set_title(_title(series), fontsize=9)
    _finish(axes, series, fig)
    return _save(fig, path)


def fig_forces(series: list[Series], path: Path) -> Path:
    names = series[0].names
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names) + 1), sharex=True,
                             squeeze=False)
    single = len(series) == 1
    for k, s in enumerate(series):
        r = s.result
        for i, name in enumerate(names):
            ax = axes[i, 0]
            if single:
                _line(ax, r.time, r.forces_received[:, i, 0], color="C7", lw=0.9,
                      label="received u")
                _line(ax, r.time, r.forces_modified[:, i, 0], color="C3", lw=0.8,
                      label="after controller u'")
            else:
                _line(ax, r.time, r.forces_received[:, i, 0], color=f"C{k}", lw=0.9,
                      label=f"{s.label}: u")
                _line(ax, r.time, r.forces_modified[:, i, 0], color=f"C{k}", lw=0.7, ls="--",
                      label=f"{s.label}: u'")
            ax.set_ylabel(f"{name} [N]")
    axes[0, 0].legend(loc="upper right", fontsize=7)
    axes[0, 0].set_title(_title(series), fontsize=9)
    _finish(list(axes[:, 0]), series, fig)
    return _save(fig, path)


def fig_alpha(series: list[Series], path: Path) -> Path:
    names = series[0].names
    single = len(series) == 1
    if single:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        axes = [ax]
        s = series[0]
        for i, name in enumerate(names):
            _line(ax, s.result.time, s.result.alpha[:, i], color=f"C{i}", lw=0.8, label=name)
        _shade_held(ax, s)
    else:
        fig, grid = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names) + 1), sharex=True,
                                 squeeze=False)
        axes = list(grid[:, 0])
        for k, s in enumerate(series):
            for i, name in enumerate(names):
                _line(axes[i], s.result.time, s.result.alpha[:, i], color=f"C{k}", lw=0.8,
                      label=s.label)
                axes[i].set_ylabel(f"α {name}")
    finite = [s.result.alpha[np.isfinite(s.result.alpha)] for s in series]
    top = max((float(f.max()) for f in finite if f.size), default=0.0)
    for ax in axes:
        if top > 0:
            ax.set_yscale("symlog", linthresh=1.0)
            decades = max(1, int(np.ceil(np.log10(max(top, 10.0)))))
            step = max(1, int(np.ceil(decades / 6)))
            ax.set_yticks([0.0] + [10.0 ** k for k in range(0, decades + 1, step)])
    axes[0].set_ylabel("α [N·s/m]" if single else axes[0].get_ylabel())
    axes[0].legend(loc="upper right", fontsize=7)
    axes[0].set_title(_title(series), fontsize=9)
    _finish(axes, series, fig)
    return _save(fig, path)


def fig_dissipation(series: list[Series], path: Path) -> Path:
    names = series[0].names
    single = len(series) == 1
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    width = 0.8 / len(series)
    for k, s in enumerate(series):
        r = s.result
        if single:
            for i, name in enumerate(names):
                _line(axes[0], r.time, r.dissipated[:, i], color=f"C{i}", lw=1.0, label=name)
        else:
            _line(axes[0], r.time, r.dissipated.sum(axis=1), color=f"C{k}", lw=1.0,
                  label=f"{s.label} (total)")
        final = r.dissipated[-1] if r.steps else np.zeros(len(names))
        total = float(np.sum(final))
        shares = final / total if total > 0 else np.zeros_like(final)
        x = np.arange(len(names)) + (k - (len(series) - 1) / 2) * width
        colors = [f"C{i}" for i in range(len(names))] if single else f"C{k}"
        axes[1].bar(x, shares, width=width * 0.95, color=colors,
                    label=None if single else s.label)
        axes[1].plot(x, s.weights, "k_", ms=12, mew=2,
                     label="w from Q" if k == 0 else None)
        for xi, sh in zip(x, shares):
            axes[1].text(xi, min(sh + 0.03, 0.95), f"{sh:.3g}", ha="center", fontsize=7)
    axes[0].set_ylabel("dissipated energy [J]")
    axes[0].legend(loc="upper left", fontsize=7)
    _finish([axes[0]], series, fig)
    axes[1].set_xticks(np.arange(len(names)), names)
    axes[1].set_ylim(0, 1)
    axes[1].set_ylabel("share of dissipation")
    axes[1].legend(loc="upper right", fontsize=7)
    fig.suptitle(_title(series), fontsize=9)
    return _save(fig, path)


def fig_delays(series: list[Series], path: Path) -> Path | None:
    def has_data(s: Series) -> bool:
        return any(d.get("relay") is not None or d.get("topics") is not None
                   for link in (s.delays or {}).values() for d in link.values())

    with_delays = [s for s in series if has_data(s)]
    if not with_delays:
        return None
    names = with_delays[0].names
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 2.3 * len(names) + 1), sharex=True,
                             squeeze=False)
    single = len(with_delays) == 1
    for k, s in enumerate(with_delays):
        for i, name in enumerate(names):
            for j, direction in enumerate(("forward", "backward")):
                ax = axes[i, j]
                d = (s.delays.get(name) or {}).get(direction) or {}
                if d.get("topics") is not None and single:
                    t, _target, actual = d["topics"]
                    _line(ax, t, actual * 1e3, color="0.7", lw=0, marker=".", ms=1,
                          label="actual (recorder timestamps)")
                if d.get("relay") is not None:
                    t, target, actual = d["relay"]
                    _line(ax, t, actual * 1e3, color="C0" if single else f"C{k}", lw=0,
                          marker=".", ms=1.5,
                          label="actual (relay/log)" if single else f"{s.label}: actual")
                    if k == 0:
                        _line(ax, t, target * 1e3, color="k", lw=0.9, label="target")
                ax.set_title(f"{name} {direction}", fontsize=8)
                if j == 0:
                    ax.set_ylabel("delay [ms]")
    for ax in axes[-1]:
        ax.set_xlabel("send time [s]")
    if axes[0, 0].get_legend_handles_labels()[0]:
        axes[0, 0].legend(loc="upper right", fontsize=7, markerscale=6)
    fig.suptitle(_title(with_delays), fontsize=9)
    return _save(fig, path)


def fig_energy_power(series: list[Series], path: Path) -> Path:
    """``energy_power.png``: the offline figure's 3-D curves (node, or run: node)."""
    single = len(series) == 1
    runs = [(s.result, s.names if single else [f"{s.label}: {n}" for n in s.names])
            for s in series]
    fig = energy_power_figure(runs, _title(series), _t_end(series))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_all(series: list[Series], out_dir: Path, delays: bool = True) -> list[Path]:
    """Write the paper figures (and ``delays.png``) into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [fig_states(series, out_dir / "states.png"),
             fig_energy(series, out_dir / "energy.png"),
             fig_forces(series, out_dir / "forces.png"),
             fig_alpha(series, out_dir / "alpha.png"),
             fig_dissipation(series, out_dir / "dissipation.png")]
    paths.append(fig_energy_power(series, out_dir / "energy_power.png"))
    if delays:
        p = fig_delays(series, out_dir / DELAY_FIGURE)
        if p is not None:
            paths.append(p)
    return paths
