"""Run summaries: the figures of merit written to ``summary.json``.

The same keys are produced for an offline run (``tcopc_sim``) and, later, for
a recorded network run, so the two compare field by field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .simulator import SimResult

__all__ = ["summarize", "write_json", "json_safe", "energy_tolerance"]


def energy_tolerance(injected_energy: float) -> float:
    """Round-off tolerance of the energy invariants, J: ``1e-9·max(1 J, injected)``."""
    return 1e-9 * max(1.0, abs(injected_energy) if math.isfinite(injected_energy) else 1.0)


def summarize(result: SimResult) -> dict[str, Any]:
    """Figures of merit of one run.

    Keys
    ----
    scenario, controller, solver, dt (s), steps, nodes, q, weights
    diverged : bool
        True when the hub speed exceeded the scenario's ``speed_limit`` or a
        signal became non-finite (the run is then stopped at that step).
    min_energy : float
        Minimum over all steps of the closed-loop observed energy, J.
    hub_energy_max, injected_energy : float
        Peak stored hub energy and work done on the hub by the operator, J.
    hub_speed_peak, hub_speed_final : float
        max |y| over the run and over its last 10 %, m/s.
    dissipated_energy, dissipation_share : list of float
        Per node, J and fraction (the shares sum to 1 when anything was dissipated).
    peak_force_modification : float
        max over steps and nodes of ``|u'_i − u_i|``, N.
    passive : bool
        ``min_energy >= -energy_tolerance``: the observed closed loop stayed passive.
    uncompensated_deficit : float
        ``max(0, -min_energy)``, J: energy the controller could not compensate
        (non-zero when a damping bound binds, or without a stabilizer).
    braked_steps : int
        Steps at which the controller held the hub (infinite damping).
    settling_time : float or None
        First time after which |y| stays below 1 % of its peak, s (None if never).
    final_position : list of float
        Hub position at the end, m.
    """
    sc = result.scenario
    speed = np.linalg.norm(result.output, axis=1) if result.steps else np.zeros(0)
    tail = speed[int(0.9 * speed.size):] if speed.size else speed
    dissipated = result.dissipated[-1] if result.steps else np.zeros(len(sc.nodes))
    total = float(np.sum(dissipated))
    share = (dissipated / total).tolist() if total > 0 else [0.0] * len(dissipated)
    modification = result.forces_modified - result.forces_received
    modification = np.where(np.isfinite(modification), modification, np.nan)
    injected = float(np.max(result.operator_work)) if result.steps else 0.0
    min_energy = float(np.min(result.energy)) if result.steps else 0.0
    return {
        "scenario": sc.name,
        "controller": sc.controller.kind,
        "solver": sc.controller.solver,
        "dt": sc.dt,
        "steps": int(result.steps),
        "steps_planned": int(sc.steps),
        "nodes": sc.node_names,
        "q": sc.controller.q.tolist(),
        "weights": sc.controller.weights.tolist(),
        "xi": sc.xi,
        "diverged": bool(result.diverged),
        "divergence_criterion": f"|y| > {sc.speed_limit:g} m/s or a non-finite signal",
        "min_energy": min_energy,
        "passive": bool(min_energy >= -energy_tolerance(injected)),
        "uncompensated_deficit": max(0.0, -min_energy),
        "final_energy": float(result.energy[-1]) if result.steps else 0.0,
        "hub_energy_max": float(np.max(result.hub_energy)) if result.steps else 0.0,
        "injected_energy": injected,
        "energy_tolerance": energy_tolerance(injected),
        "hub_speed_peak": float(np.max(speed)) if speed.size else 0.0,
        "hub_speed_final": float(np.max(tail)) if tail.size else 0.0,
        "final_position": result.hub_position[-1].tolist() if result.steps else [0.0] * sc.dof,
        "dissipated_energy": [float(x) for x in dissipated],
        "dissipated_total": total,
        "dissipation_share": share,
        "peak_force_modification": float(np.nanmax(np.abs(modification))) if result.steps else 0.0,
        "braked_steps": int(np.sum(result.braked)),
        "settling_time": _settling_time(result.time, speed),
        "stale_samples_dropped": int(sum(result.stale_dropped)),
    }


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
