"""``--compare-sim``: run the offline simulator on a recording's scenario and compare.

The scenario is rebuilt from the recording (:func:`.recording.full_scenario`:
the hub's controller, solver, Q, ξ and ΔT win) and run for as many steps as
were recorded with the compiled engine. The comparison has two parts:

- ``summary``: every numeric ``summary.json`` key, recorded vs simulated,
  with the difference (lists element by element);
- ``signals``: per trajectory (hub output y, position, energy, received
  forces, α where both are finite, dissipated energy) the largest and RMS
  difference and the largest as a fraction of the simulated peak.

The network is not the simulator: real delays, scheduling slips and the
relay's lateness make the trajectories differ; these numbers say by how much.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..sim.simulator import SimResult

__all__ = ["simulate_like", "compare_summaries", "compare_signals"]


def simulate_like(rec) -> SimResult:
    """Run the compiled simulator on the recording's scenario (raises ConfigError if unknown)."""
    from ..sim.engine import run
    from .recording import full_scenario

    return run(full_scenario(rec), engine="compiled")


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def compare_summaries(recorded: dict, sim: dict) -> dict:
    """Key-by-key differences of two summaries (numbers, booleans and number lists)."""
    out: dict = {}
    for key, a in recorded.items():
        if key not in sim:
            continue
        b = sim[key]
        if _numeric(a) and _numeric(b):
            diff = float(a) - float(b) if math.isfinite(a) and math.isfinite(b) else None
            out[key] = {"recorded": a, "sim": b, "diff": diff}
        elif isinstance(a, bool) or isinstance(b, bool):
            out[key] = {"recorded": a, "sim": b, "equal": a == b}
        elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and \
                all(_numeric(x) for x in a + b):
            out[key] = {"recorded": a, "sim": b,
                        "diff": [float(x) - float(y) for x, y in zip(a, b)]}
        elif a is None or b is None:
            out[key] = {"recorded": a, "sim": b}
    return out


def _signal_diff(a: np.ndarray, b: np.ndarray) -> dict:
    n = min(a.shape[0], b.shape[0])
    a, b = a[:n].reshape(n, -1), b[:n].reshape(n, -1)
    both = np.isfinite(a) & np.isfinite(b)
    if not np.any(both):
        return {"max_abs_diff": None, "rms_diff": None, "sim_peak": None, "relative": None,
                "samples": 0}
    d = np.abs(a[both] - b[both])
    peak = float(np.max(np.abs(b[both])))
    worst = float(d.max())
    return {"max_abs_diff": worst, "rms_diff": float(np.sqrt(np.mean(d * d))), "sim_peak": peak,
            "relative": worst / peak if peak > 0 else None, "samples": int(d.size)}


def compare_signals(rec_result: SimResult, sim: SimResult) -> dict:
    """Trajectory differences, recorded − simulated, over the common steps."""
    return {
        "output": _signal_diff(rec_result.output, sim.output),
        "position": _signal_diff(rec_result.hub_position, sim.hub_position),
        "energy": _signal_diff(rec_result.energy, sim.energy),
        "forces_received": _signal_diff(rec_result.forces_received, sim.forces_received),
        "alpha": _signal_diff(rec_result.alpha, sim.alpha),
        "dissipated": _signal_diff(rec_result.dissipated, sim.dissipated),
        "steps_compared": int(min(rec_result.steps, sim.steps)),
    }
