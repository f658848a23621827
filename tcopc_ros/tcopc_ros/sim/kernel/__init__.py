"""The compiled offline engine: one numba kernel for every offline run.

``tcopc_sim``, ``tcopc_study``, the paper reproduction and every other offline
run go through :func:`simulate_compiled` (trajectories, a
:class:`~tcopc_ros.sim.simulator.SimResult`) or :func:`summarize_compiled`
(summaries only, no trajectories kept). The reference engine
(:func:`~tcopc_ros.sim.simulator.simulate`, the core objects stepped in
Python) is the readable, independent check: parity tests hold the two
together to 1e-9.

Layout:

- :mod:`.cache` — the on-disk cache of the compiled code, keyed by its source;
- :mod:`.schedule` — the delay lines' release schedules (compiled);
- :mod:`.loop` — the per-step loop: nodes, hub, observer, controllers, metrics
  (compiled; the damping solves are core's own functions, compiled);
- :mod:`.prepare` — scenario → arrays → results (Python);
- :mod:`.memory` — malloc kept from handing a run's freed memory back (page faults).

A controller or node model added to the project is added to the loop (and to
the core, which the reference engine and the ROS hub node run).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ...scenario import Scenario
from ..blas import single_threaded_blas
from ..simulator import SimResult
from ..summary import RunStats, summary_from_stats
from .cache import cache_dir, is_compiled
from .loop import STAT_NAMES
from .memory import keep_freed_memory
from .prepare import execute, prepare, stat_dict

keep_freed_memory()

#: Index of each scalar statistic in the kernel's vector.
STAT_INDEX = {name: i for i, name in enumerate(STAT_NAMES)}

__all__ = ["simulate_compiled", "summarize_compiled", "stats_compiled", "is_compiled",
           "cache_dir", "warm_up", "announce_compile"]


def simulate_compiled(scenario: Scenario,
                      progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run ``scenario`` with the compiled kernel, keeping every trajectory.

    Same result as :func:`~tcopc_ros.sim.simulator.simulate` to round-off.
    ``progress(step, total)`` is called before and after the run (a 20 s run takes
    milliseconds).
    """
    total, dt, dof = scenario.steps, scenario.dt, scenario.dof
    if progress is not None:
        progress(0, total)
    with single_threaded_blas():
        inputs = prepare(scenario)
    stats, _, _, traj = execute(inputs, record=True)
    n_done = int(stats[0])
    (y, x, _v, received, modified, alpha, energy, energy_unc, hub_energy, operator_work,
     dissipated, follower_v, follower_x, braked, sent, command, true_energy) = traj
    if progress is not None:
        progress(n_done, total)
    return SimResult(
        scenario=scenario, time=np.arange(n_done) * dt,
        operator_force=np.repeat(inputs.f_op[:n_done, None], dof, axis=1),
        output=y, hub_position=x, forces_received=received, forces_modified=modified,
        alpha=alpha, energy=energy, energy_uncontrolled=energy_unc, hub_energy=hub_energy,
        operator_work=operator_work, dissipated=dissipated, follower_velocity=follower_v,
        follower_position=follower_x, braked=braked, diverged=bool(stats[1]),
        stale_dropped=inputs.stale_until(n_done), forces_sent=sent, node_command=command,
        fault_counts=inputs.fault_counts_until(n_done),
        true_energy=true_energy if scenario.true_energy_apart else None,
        saturated_steps=int(stats[STAT_INDEX["saturated_steps"]]) if scenario.saturating
        else None,
        tank_vented=float(stats[STAT_INDEX["tank_vented"]]) if scenario.controller.tanked
        else None)


def stats_compiled(scenario: Scenario) -> RunStats:
    """The :class:`RunStats` of a run, accumulated by the kernel (no trajectories kept)."""
    with single_threaded_blas():
        inputs = prepare(scenario)
    stats, node_stats, position, _ = execute(inputs, record=False)
    s = stat_dict(stats, node_stats)
    settling = s["settling_time"]
    stale = inputs.stale_until(int(s["steps"]))
    return RunStats(
        steps=int(s["steps"]), diverged=bool(s["diverged"]),
        stale_dropped=int(sum(stale)), min_energy=s["min_energy"],
        final_energy=s["final_energy"], hub_energy_max=s["hub_energy_max"],
        injected_energy=s["injected_energy"], speed_peak=s["speed_peak"],
        speed_final=s["speed_final"],
        settling_time=None if math.isnan(settling) else settling,
        final_position=position, dissipated=s["dissipated"].copy(),
        peak_force_modification=s["peak_force_modification"],
        braked_steps=int(s["braked_steps"]), sum_sq_modification=s["sum_sq_modification"].copy(),
        sum_sq_received=s["sum_sq_received"].copy(), sum_sq_sync=s["sum_sq_sync"].copy(),
        sum_sq_transparency=s["sum_sq_transparency"], sum_sq_exerted=s["sum_sq_exerted"],
        node_energy_final=s["node_energy_final"].copy(),
        node_energy_min=s["node_energy_min"].copy(),
        node_power_peak=s["node_power_peak"].copy(),
        channel_energy_min=s["channel_energy_min"].copy(), stale_lines=stale,
        fault_counts=inputs.fault_counts_until(int(s["steps"])),
        true_min_energy=s["true_min_energy"] if scenario.true_energy_apart else None,
        saturated_steps=int(s["saturated_steps"]) if scenario.saturating else None,
        tank_vented=s["tank_vented"] if scenario.controller.tanked else None)


def summarize_compiled(scenarios: Sequence[Scenario],
                       progress: Callable[[int, int], None] | None = None
                       ) -> list[dict[str, Any]]:
    """The ``summary.json`` dict of every scenario, in order (what ``tcopc_sim`` writes).

    ``progress(done, total)`` counts runs.
    """
    out = []
    for done, scenario in enumerate(scenarios):
        out.append(summary_from_stats(scenario, stats_compiled(scenario)))
        if progress is not None:
            progress(done + 1, len(scenarios))
    return out


def announce_compile(prog: str) -> None:
    """Tell the user (stderr) when the next run will compile the kernel instead of loading it."""
    if not is_compiled():
        print(f"{prog}: compiling the simulation kernel (first run after an install or an "
              f"update of its source; ~30-60 s, then cached in {cache_dir()})",
              file=sys.stderr, flush=True)


def warm_up() -> None:
    """Compile (or load from the cache) every specialization the engine uses."""
    from ...scenario import load_scenario

    scenario = load_scenario("paper-impulse").with_overrides(duration=0.01)
    simulate_compiled(scenario)
    stats_compiled(scenario)
