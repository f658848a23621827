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
- :mod:`.loop` — the per-step loop as named stages: nodes, the core's hub step (the one
  :class:`~tcopc_ros.core.hub_core.HubCore` runs), statistics, trajectories (compiled);
- :mod:`.prepare` — scenario → records → results (Python);
- :mod:`.memory` — malloc kept from handing a run's freed memory back (page faults).

A controller option is added to the core's step (:mod:`tcopc_ros.core.step`), which this
engine, the reference engine and the ROS hub node all run; a node model to the loop.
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
from .memory import keep_freed_memory
from .prepare import KernelRun, execute, prepare_inputs

keep_freed_memory()

__all__ = ["simulate_compiled", "summarize_compiled", "stats_compiled", "is_compiled",
           "cache_dir", "warm_up", "announce_compile", "run_totals"]


def simulate_compiled(scenario: Scenario,
                      progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run ``scenario`` with the compiled kernel, keeping every trajectory.

    The reference engine's trajectories (:func:`~tcopc_ros.sim.simulator.simulate`), bit
    for bit. ``progress(step, total)`` is called before and after the run (a 20 s run takes
    milliseconds).
    """
    if progress is not None:
        progress(0, scenario.steps)
    with single_threaded_blas():
        inputs = prepare_inputs(scenario)
    result = execute(inputs, record=True)
    n, hub = result.steps, result.hub_state
    if progress is not None:
        progress(n, scenario.steps)
    trajectories = result.trajectories._asdict()
    if not scenario.true_energy_apart:  # None: the true energy is the observed one
        trajectories["true_energy"] = None
    return SimResult(
        scenario=scenario, time=np.arange(n) * scenario.dt,
        operator_force=inputs.run.operator_force[:n].copy(), **trajectories,
        diverged=bool(result.totals.diverged[0]), stale_dropped=inputs.stale_until(n),
        forces_sent=result.node_forces[:n], fault_counts=inputs.fault_counts_until(n),
        saturated_steps=int(hub.saturated_steps[0]) if scenario.saturating else None,
        tank_vented=float(hub.tank_vented[0]) if scenario.controller.tanked else None)


#: The totals a run of no steps reports as 0 (``stats_from_result``'s extremes of nothing).
_ZERO_WHEN_EMPTY = ("min_energy", "final_energy", "hub_energy_max", "injected_energy",
                    "speed_peak", "speed_final", "settling_time", "peak_force_modification",
                    "true_min_energy", "node_energy_final", "node_energy_min",
                    "node_power_peak", "channel_energy_min")


def run_totals(result: KernelRun) -> dict[str, Any]:
    """The loop's statistics by name (:class:`~.loop.Totals` and the hub's counters)."""
    hub = result.hub_state
    out: dict[str, Any] = {name: (value[0].item() if value.shape == (1,) else value)
                           for name, value in zip(result.totals._fields, result.totals)}
    out.update(dissipated=hub.dissipated.copy(), rejected_forces=int(hub.rejected_forces[0]),
               rejected_operator=int(hub.rejected_operator[0]),
               saturated_steps=int(hub.saturated_steps[0]),
               tank_vented=float(hub.tank_vented[0]))
    if result.steps == 0:
        out.update({name: 0.0 * out[name] for name in _ZERO_WHEN_EMPTY})
    return out


def stats_compiled(scenario: Scenario) -> RunStats:
    """The :class:`RunStats` of a run, accumulated by the kernel (no trajectories kept)."""
    with single_threaded_blas():
        inputs = prepare_inputs(scenario)
    result = execute(inputs, record=False)
    s = run_totals(result)
    stale = inputs.stale_until(result.steps)
    return RunStats(
        **{name: s[name] for name in _STATS_BY_NAME}, steps=result.steps,
        diverged=bool(s["diverged"]), braked_steps=int(s["braked_steps"]),
        stale_dropped=int(sum(stale)), stale_lines=stale,
        settling_time=None if math.isnan(s["settling_time"]) else s["settling_time"],
        final_position=result.position, fault_counts=inputs.fault_counts_until(result.steps),
        true_min_energy=s["true_min_energy"] if scenario.true_energy_apart else None,
        saturated_steps=s["saturated_steps"] if scenario.saturating else None,
        tank_vented=s["tank_vented"] if scenario.controller.tanked else None)


#: RunStats fields the kernel's totals give as they are.
_STATS_BY_NAME = ("min_energy", "final_energy", "hub_energy_max", "injected_energy",
                  "speed_peak", "speed_final", "dissipated", "peak_force_modification",
                  "sum_sq_modification", "sum_sq_received", "sum_sq_sync", "sum_sq_transparency",
                  "sum_sq_exerted", "node_energy_final", "node_energy_min", "node_power_peak",
                  "channel_energy_min")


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
              f"update of its source; ~1-2 min, then cached in {cache_dir()})",
              file=sys.stderr, flush=True)


def warm_up() -> None:
    """Compile (or load from the cache) every specialization the engines use: the kernel's
    loop and :class:`~tcopc_ros.core.hub_core.HubCore`'s compiled step."""
    from ...scenario import load_scenario
    from ..simulator import build_network

    scenario = load_scenario("paper-impulse").with_overrides(duration=0.01)
    simulate_compiled(scenario)
    stats_compiled(scenario)
    build_network(scenario)
