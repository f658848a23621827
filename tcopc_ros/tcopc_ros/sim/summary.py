"""Run summaries: the figures of merit written to ``summary.json``.

The same keys are produced for an offline run (``tcopc_sim``) and, later, for
a recorded network run, so the two compare field by field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from .faults import fault_summary
from .simulator import SimResult

__all__ = ["summarize", "write_json", "json_safe", "energy_tolerance", "RunStats",
           "stats_from_result", "summary_from_stats", "SYNC_KEYS", "TRANSPARENCY_KEYS"]

#: Summary keys of the synchronization metrics (null when follower positions are unknown).
SYNC_KEYS = ("sync_error_rms", "sync_error_worst", "sync_error_worst_node")
#: Summary keys of the transparency metrics (null when the nodes' sent forces are unknown).
TRANSPARENCY_KEYS = ("transparency_error_rms", "transparency_error_relative")


def energy_tolerance(injected_energy: float) -> float:
    """Round-off tolerance of the energy invariants, J: ``1e-9·max(1 J, injected)``."""
    return 1e-9 * max(1.0, abs(injected_energy) if math.isfinite(injected_energy) else 1.0)


@dataclass
class RunStats:
    """What a summary is computed from: extremes, finals and running sums of one run.

    :func:`stats_from_result` reduces a run's trajectories to it; the compiled kernel
    accumulates it step by step without storing trajectories. Units: J, m/s, m, N.

    Attributes
    ----------
    steps : int
        Steps run (up to and including the step at which divergence was detected).
    diverged : bool
    stale_dropped : int
        Samples dropped by the newest-wins delay policy, all links and directions.
    min_energy, final_energy : float
        Of the closed-loop observed energy, J.
    hub_energy_max, injected_energy : float
        Peak stored hub energy; peak cumulative operator work, J.
    speed_peak, speed_final : float
        ``max |y|`` over the run and over its last 10 % of steps, m/s.
    settling_time : float or None
        See :func:`summarize`.
    final_position : ndarray, shape (dof,)
    dissipated : ndarray, shape (M,)
        Cumulative dissipated energy per node at the end, J.
    peak_force_modification : float
        ``max |u'_i − u_i|`` over finite entries, N (NaN if none is finite).
    braked_steps : int
    sum_sq_modification, sum_sq_received : ndarray, shape (M,)
        ``Σ_n |u'_i − u_i|²`` and ``Σ_n |u_i|²``, N².
    sum_sq_sync : ndarray, shape (M,), or None
        ``Σ_n |x − x_i|²``, m² (None: follower positions unknown).
    sum_sq_transparency, sum_sq_exerted : float or None
        ``Σ_n |Σu'_i − Σf_i|²`` and ``Σ_n |Σf_i|²``, N² (None: sent forces unknown).
    node_energy_final, node_energy_min, node_power_peak : ndarray, shape (M,)
        See :mod:`.metrics`, J, J, W.
    channel_energy_min : ndarray, shape (M,), or None
        :func:`.metrics.channel_energy_min`, J (None: the nodes' commands unknown).
    stale_lines : list of int or None
        Stale samples per line (forward lines, then backward lines); None: unknown.
    fault_counts : dict or None
        Injected-fault counts per line, same order (:mod:`.faults`); None: unknown.
    true_min_energy : float or None
        ``hub.model_error`` or velocity sensing: the minimum of the closed-loop energy
        counted with the simulated hub's own index and true velocity, J (None: the observed
        one is the true one).
    """

    steps: int
    diverged: bool
    stale_dropped: int
    min_energy: float
    final_energy: float
    hub_energy_max: float
    injected_energy: float
    speed_peak: float
    speed_final: float
    settling_time: float | None
    final_position: np.ndarray
    dissipated: np.ndarray
    peak_force_modification: float
    braked_steps: int
    sum_sq_modification: np.ndarray
    sum_sq_received: np.ndarray
    sum_sq_sync: np.ndarray | None
    sum_sq_transparency: float | None
    sum_sq_exerted: float | None
    node_energy_final: np.ndarray
    node_energy_min: np.ndarray
    node_power_peak: np.ndarray
    channel_energy_min: np.ndarray | None = None
    stale_lines: list[int] | None = None
    fault_counts: dict[str, list[int]] | None = None
    true_min_energy: float | None = None
    saturated_steps: int | None = None
    tank_vented: float | None = None


def hub_speed(output: np.ndarray) -> np.ndarray:
    """``|y[n]|`` (Euclidean norm over the DOF, summed left to right), m/s."""
    return np.sqrt(metrics.row_dot(output, output))


def stats_from_result(result: SimResult) -> RunStats:
    """Reduce a run's trajectories to :class:`RunStats`."""
    sc = result.scenario
    n, m = result.steps, len(sc.node_names)
    speed = hub_speed(result.output) if n else np.zeros(0)
    tail = speed[int(0.9 * speed.size):]
    modification = result.forces_modified - result.forces_received
    finite_mod = np.where(np.isfinite(modification), modification, np.nan)
    with np.errstate(all="ignore"):
        peak_mod = float(np.nanmax(np.abs(finite_mod))) if n and np.any(
            np.isfinite(finite_mod)) else (math.nan if n else 0.0)
        sum_sq_sync = None
        if "sync_error_rms" not in result.unavailable:
            sum_sq_sync = metrics.square_sums(result.hub_position[:, None, :]
                                              - result.follower_position)
        sum_sq_transp = sum_sq_exerted = None
        if result.forces_sent is not None and "transparency_error_rms" not in \
                result.unavailable:
            felt = metrics.node_sum(result.forces_modified) if n else np.zeros((0, sc.dof))
            exerted = metrics.node_sum(result.forces_sent) if n else np.zeros((0, sc.dof))
            sum_sq_transp = float(metrics.square_sums(felt - exerted))
            sum_sq_exerted = float(metrics.square_sums(exerted))
        power = metrics.node_power(result.forces_modified, result.output) if n else \
            np.zeros((0, m))
        e_final, e_min, p_peak = metrics.energy_flow_stats(power, sc.dt)
        channel = None
        if result.node_command is not None and result.forces_sent is not None:
            channel = metrics.channel_energy_min(result.forces_modified, result.output,
                                                 result.forces_sent, result.node_command, sc.dt)
    return RunStats(
        steps=n, diverged=bool(result.diverged), stale_dropped=int(sum(result.stale_dropped)),
        min_energy=float(np.min(result.energy)) if n else 0.0,
        final_energy=float(result.energy[-1]) if n else 0.0,
        hub_energy_max=float(np.max(result.hub_energy)) if n else 0.0,
        injected_energy=float(np.max(result.operator_work)) if n else 0.0,
        speed_peak=float(np.max(speed)) if n else 0.0,
        speed_final=float(np.max(tail)) if tail.size else 0.0,
        settling_time=_settling_time(result.time, speed),
        final_position=result.hub_position[-1] if n else np.zeros(sc.dof),
        dissipated=result.dissipated[-1] if n else np.zeros(m),
        peak_force_modification=peak_mod, braked_steps=int(np.sum(result.braked)),
        sum_sq_modification=metrics.square_sums(modification) if n else np.zeros(m),
        sum_sq_received=metrics.square_sums(result.forces_received) if n else np.zeros(m),
        sum_sq_sync=sum_sq_sync, sum_sq_transparency=sum_sq_transp,
        sum_sq_exerted=sum_sq_exerted, node_energy_final=e_final, node_energy_min=e_min,
        node_power_peak=p_peak, channel_energy_min=channel,
        stale_lines=list(result.stale_dropped), fault_counts=result.fault_counts,
        true_min_energy=float(np.min(result.true_energy))
        if result.true_energy is not None and n else None,
        saturated_steps=result.saturated_steps, tank_vented=result.tank_vented)


def summarize(result: SimResult) -> dict[str, Any]:
    """Figures of merit of one run (``summary.json``; every key is defined in docs/cli.md).

    Keys
    ----
    scenario, controller, solver, bound_policy, dt (s), steps, nodes, q, weights
    diverged : bool
        True when the hub speed exceeded the scenario's ``speed_limit`` or a
        signal became non-finite (the run is then stopped at that step).
    min_energy : float
        Minimum over all steps of the closed-loop observed energy, J.
    true_min_energy : float
        The same counted with the simulated hub's own passivity index and true velocity, J:
        under ``hub.model_error`` the observer credits the index of the model it believes,
        under velocity sensing it counts the measured velocity; otherwise equal to
        ``min_energy``. ``passive`` and the deficit use this one.
    hub_energy_max, injected_energy : float
        Peak stored hub energy and work done on the hub by the operator, J.
    hub_speed_peak, hub_speed_final : float
        max |y| over the run and over its last 10 %, m/s.
    dissipated_energy, dissipation_share : list of float
        Per node, J and fraction (the shares sum to 1 when anything was dissipated).
    peak_force_modification : float
        max over steps and nodes of ``|u'_i − u_i|``, N.
    passive : bool
        ``true_min_energy >= -energy_tolerance``: the closed loop stayed passive.
    uncompensated_deficit : float
        ``max(0, -true_min_energy)``, J: energy the controller could not compensate
        (non-zero when a damping bound or force limit binds, or without a stabilizer).
    deficit_relative : float or None
        ``uncompensated_deficit`` over the operator's work ``injected_energy`` (0 for a
        ``passive`` run, None when the operator did no positive work).
    braked_steps, braked_fraction : int, float
        Steps at which the controller held the hub (infinite damping), and their share.
    settling_time : float or None
        First time after which |y| stays below 1 % of its peak, s (None if never).
    final_position : list of float
        Hub position at the end, m.
    force_distortion, sync_error_rms, sync_error_worst, sync_error_worst_node,
    samples_lost_injected : int or None
        Samples the injected faults dropped (loss model and silence windows), all lines.
    fault_counts : dict
        ``injected``, ``seed`` and per direction the per-node ``lost_injected``,
        ``silenced`` and ``stale`` counts (see :func:`.faults.fault_summary`).
    transparency_error_rms, transparency_error_relative, node_energy_final,
    node_energy_min, node_power_peak, metrics_unavailable
        See :mod:`.metrics` and docs/cli.md.
    channel_energy_min, channel_passive : list of float, bool
        Per link, the least energy stored in the channel between the hub's and the
        node's port, J (:func:`.metrics.channel_energy_min`), and whether every channel
        stayed passive (≥ −energy_tolerance): the ``tdpn`` and ``wave`` statement.
        See :mod:`.metrics` and docs/cli.md.
    """
    return summary_from_stats(result.scenario, stats_from_result(result), result.unavailable)


def summary_from_stats(sc, stats: RunStats, unavailable: dict[str, str] | None = None
                       ) -> dict[str, Any]:
    """The ``summary.json`` dict of a run from its :class:`RunStats`.

    ``sc`` is the run's :class:`~tcopc_ros.scenario.Scenario` (or a view with the
    same attributes); ``unavailable`` maps summary keys that cannot be computed to
    the reason (they are written as null and listed under ``metrics_unavailable``).
    """
    unavailable = dict(unavailable or {})
    names = list(sc.node_names)
    n = stats.steps
    dissipated = np.asarray(stats.dissipated, dtype=float)
    total = float(np.sum(dissipated))
    share = (dissipated / total).tolist() if total > 0 else [0.0] * len(dissipated)
    injected = stats.injected_energy
    min_energy = stats.min_energy
    # the verdict is the true network's: with the simulated hub's own index and velocity
    least = min_energy if stats.true_min_energy is None else stats.true_min_energy
    out = {
        "scenario": sc.name,
        "controller": sc.controller.kind,
        "solver": sc.controller.solver,
        "bound_policy": getattr(sc.controller, "bound_policy", "carry"),
        "dt": sc.dt,
        "steps": int(n),
        "steps_planned": int(sc.steps),
        "nodes": names,
        "q": sc.controller.q.tolist(),
        "weights": sc.controller.weights.tolist(),
        "xi": sc.xi,
        "diverged": bool(stats.diverged),
        "divergence_criterion": f"|y| > {sc.speed_limit:g} m/s or a non-finite signal",
        "min_energy": min_energy,
        "true_min_energy": least,
        "passive": bool(least >= -energy_tolerance(injected)),
        "uncompensated_deficit": max(0.0, -least),
        # round-off (a passive run) is no deficit
        "deficit_relative": (0.0 if least >= -energy_tolerance(injected)
                             else -least / injected) if injected > 0.0 else None,
        "final_energy": stats.final_energy,
        "hub_energy_max": stats.hub_energy_max,
        "injected_energy": injected,
        "energy_tolerance": energy_tolerance(injected),
        "hub_speed_peak": stats.speed_peak,
        "hub_speed_final": stats.speed_final,
        "final_position": [float(v) for v in stats.final_position],
        "dissipated_energy": [float(x) for x in dissipated],
        "dissipated_total": total,
        "dissipation_share": share,
        "peak_force_modification": stats.peak_force_modification,
        "braked_steps": int(stats.braked_steps),
        "braked_fraction": metrics.braked_fraction(stats.braked_steps, n),
        # hub.force_max / controller.tank_capacity (None: not set, or a network recording)
        "device_saturated_fraction": None if stats.saturated_steps is None
        else metrics.braked_fraction(stats.saturated_steps, n),
        "tank_vented": stats.tank_vented,
        "settling_time": stats.settling_time,
        "stale_samples_dropped": int(stats.stale_dropped),
        **fault_summary(sc, stats.stale_lines, stats.fault_counts),
        "force_distortion": metrics.force_distortion_from_sums(
            stats.sum_sq_modification, stats.sum_sq_received).tolist(),
        "node_energy_final": [float(x) for x in stats.node_energy_final],
        "node_energy_min": [float(x) for x in stats.node_energy_min],
        "node_power_peak": [float(x) for x in stats.node_power_peak],
    }
    if stats.channel_energy_min is None:
        unavailable.setdefault("channel_energy_min", "the nodes' commands unknown")
        out["channel_energy_min"] = None
        out["channel_passive"] = None
    else:
        channel = [float(x) for x in stats.channel_energy_min]
        out["channel_energy_min"] = channel
        # passive with respect to the storage the controller may start with (tdpn's reserve
        # at both ends of each channel)
        storage = 2.0 * float(getattr(sc.controller, "tdpn_reserve", 0.0)) \
            if sc.controller.kind == "tdpn" else 0.0
        out["channel_passive"] = bool(min(channel, default=0.0)
                                      >= -(storage + energy_tolerance(injected)))
    if stats.sum_sq_sync is None:
        unavailable.setdefault("sync_error_rms", "follower positions unknown")
    if stats.sum_sq_transparency is None:
        unavailable.setdefault("transparency_error_rms", "the nodes' sent forces unknown")
    if "sync_error_rms" in unavailable:
        out.update(dict.fromkeys(SYNC_KEYS))
        for key in SYNC_KEYS[1:]:
            unavailable.setdefault(key, unavailable["sync_error_rms"])
    else:
        sync = metrics.rms_from_sum(stats.sum_sq_sync, n)
        worst = int(np.argmax(sync)) if sync.size and np.all(np.isfinite(sync)) else None
        out["sync_error_rms"] = sync.tolist()
        out["sync_error_worst"] = float(sync[worst]) if worst is not None else math.nan
        out["sync_error_worst_node"] = names[worst] if worst is not None else None
    if "transparency_error_rms" in unavailable:
        out.update(dict.fromkeys(TRANSPARENCY_KEYS))
        unavailable.setdefault("transparency_error_relative",
                               unavailable["transparency_error_rms"])
    else:
        err = float(metrics.rms_from_sum(stats.sum_sq_transparency, n))
        out["transparency_error_rms"] = err
        out["transparency_error_relative"] = float(metrics.ratio_or_nan(
            err, metrics.rms_from_sum(stats.sum_sq_exerted, n)))
    out["metrics_unavailable"] = dict(sorted(unavailable.items()))
    return out


def json_safe(value: Any) -> Any:
    """Replace non-finite floats by ``None`` recursively (valid JSON, never NaN/Infinity)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as strict JSON (non-finite numbers become null)."""
    text = json.dumps(json_safe(data), indent=2, allow_nan=False)
    path.write_text(text + "\n", encoding="utf-8")


def _settling_time(time: np.ndarray, speed: np.ndarray) -> float | None:
    """First time after which ``speed`` stays at or below 1 % of its peak (None: never)."""
    if speed.size == 0 or not np.all(np.isfinite(speed)):
        return None
    peak = float(np.max(speed))
    if peak == 0.0:
        return 0.0
    above = np.nonzero(speed > 0.01 * peak)[0]
    if above[-1] == speed.size - 1:
        return None
    return float(time[above[-1] + 1])
