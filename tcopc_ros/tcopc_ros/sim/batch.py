"""Batch engine: many runs of one structure stepped together, vectorized over the runs.

:func:`run_batch` takes scenarios that share their structure (node count M,
DOF, ΔT and number of steps; :func:`structure_key`) and returns, in order, the
``summary.json`` dict of each — the dict ``tcopc_sim`` writes for that
scenario, to the last bit for every quantity that feeds back and to round-off
for the followers' positions (``test_sim_batch.py``). Everything else may differ
from run to run: hub model, ξ, Q, bounds, delays, impedances, operator input and
divergence limit; runs with different controllers or node-model orders are
stepped in separate sub-batches (:func:`~.batch_hub.kernel_key`).

How: per run, the same pieces as the fast engine (:mod:`.engine`) — the links'
release schedules, the nodes' discrete models (:class:`~.nodes.NodeModel` from
:class:`~tcopc_ros.core.remote.RemoteNode`) and the operator's forces — are
prepared up front; then every step advances all runs with NumPy: node force
states (the fast engine's recursion, term by term), the hub
(:class:`~.batch_hub.HubBatch`, the twin of the core's hub step), the followers,
and the running sums of :class:`~.summary.RunStats`. No trajectory is kept: the
delay lines are ring buffers as long as the longest lag. A run that diverges is
summarized at that step and dropped from the batch.

Memory per sub-batch of K runs and N steps: about ``N·K·(8 + 4·M)`` bytes
(operator forces and release schedules); :func:`run_batch` cuts batches into
sub-batches of at most ``max_batch`` runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..core.hub import ImplicitEulerHub
from ..core.remote import RemoteNode
from ..errors import ConfigError
from ..scenario import Scenario
from . import metrics
from .batch_hub import HubBatch, kernel_key
from .engine import link_schedules
from .metrics import row_dot
from .nodes import NodeModel, force_states
from .summary import RunStats, summary_from_stats

__all__ = ["run_batch", "structure_key", "group_by_structure", "DEFAULT_MAX_BATCH"]

#: Largest number of runs stepped together (memory ~ N·K·(8 + 4M) bytes).
DEFAULT_MAX_BATCH = 256


def structure_key(scenario: Scenario) -> tuple[int, int, float, int]:
    """``(M, dof, dt, steps)``: what the runs of one batch must share."""
    return (len(scenario.nodes), int(scenario.dof), float(scenario.dt), int(scenario.steps))


def group_by_structure(scenarios: Sequence[Scenario]) -> list[list[int]]:
    """Indices of ``scenarios`` grouped by :func:`structure_key`, groups in order of first use."""
    groups: dict[tuple, list[int]] = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(structure_key(sc), []).append(i)
    return list(groups.values())


def run_batch(scenarios: Sequence[Scenario],
              progress: Callable[[int, int], None] | None = None,
              max_batch: int = DEFAULT_MAX_BATCH) -> list[dict[str, Any]]:
    """Summaries of runs of one structure, stepped together.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Validated scenarios with one :func:`structure_key` (use
        :func:`group_by_structure` to split a mixed list).
    progress : callable, optional
        ``progress(done, total)`` in run-steps (``total = len(scenarios)·steps``),
        called about every 2 % of each sub-batch and at the end.
    max_batch : int
        Largest number of runs stepped together.

    Returns
    -------
    list of dict
        One ``summary.json`` dict per scenario, in order (the keys of
        :func:`~.summary.summarize`).

    Raises
    ------
    ConfigError
        If the scenarios do not share one structure.
    """
    if not scenarios:
        return []
    keys = sorted({structure_key(sc) for sc in scenarios})
    if len(keys) > 1:
        raise ConfigError("scenarios", "runs of one structure (nodes, dof, dt, steps) per batch",
                          f"{len(keys)} structures, e.g. {keys[0]} and {keys[1]}")
    steps = keys[0][3]
    models = [[NodeModel(RemoteNode(spec.model, sc.dt, sc.dof)) for spec in sc.nodes]
              for sc in scenarios]
    sub: dict[tuple, list[int]] = {}
    for i, sc in enumerate(scenarios):
        key = (kernel_key(sc.controller), tuple(mod.nf for mod in models[i]))
        sub.setdefault(key, []).append(i)
    out: list[dict[str, Any] | None] = [None] * len(scenarios)
    total = len(scenarios) * steps
    size = max(1, int(max_batch))
    done = 0
    for members in sub.values():
        for start in range(0, len(members), size):
            chunk = members[start:start + size]
            runs = len(chunk)

            def report(step: int, offset=done, runs=runs) -> None:
                if progress is not None:
                    progress(offset + step * runs, total)

            batch = _Batch([scenarios[i] for i in chunk], [models[i] for i in chunk])
            for i, summary in zip(chunk, batch.run(report)):
                out[i] = summary
            done += len(chunk) * steps
    if progress is not None:
        progress(total, total)
    return out  # type: ignore[return-value]


class _LinearPart:
    """Linear state recursions of one part of every node (force or follower), over runs.

    ``X⁺ = A X + B u`` and ``out = C X + D u`` with the state index first, evaluated
    term by term in the order of :meth:`NodeModel.force_stepper`. Shapes: states
    ``(n, K, M, dof)``; coefficients ``(n[, n], K, M, 1)``.
    """

    def __init__(self, a, b, c, d, k: int, m: int, dof: int) -> None:
        self.a, self.b, self.c, self.d = a, b, c, d
        self.n = a.shape[0]
        self.x = np.zeros((self.n, k, m, dof))

    def select(self, keep) -> None:
        self.a, self.b, self.c, self.d = (self.a[:, :, keep], self.b[:, keep],
                                          self.c[:, keep], self.d[keep])
        self.x = self.x[:, keep]

    def step(self, u: np.ndarray) -> np.ndarray:
        """Output for the input ``u`` (K, M, dof), then advance the state."""
        x, a, b, c, n = self.x, self.a, self.b, self.c, self.n
        if n == 0:
            return self.d * u
        out = c[0] * x[0]
        for j in range(1, n):
            out = out + c[j] * x[j]
        out = out + self.d * u
        new = np.empty_like(x)
        for r in range(n):
            acc = a[r, 0] * x[0]
            for j in range(1, n):
                acc = acc + a[r, j] * x[j]
            new[r] = acc + b[r] * u
        self.x = new
        return out


def _part(models: list[list[NodeModel]], row: int, k: int, m: int, dof: int) -> _LinearPart:
    """The recursion of output ``row`` (0 force, 2 follower position) of every node and run.

    Row 0 uses each node's force states in their order (:class:`NodeModel`; all runs of
    a sub-batch have the same number per node, and a node with fewer than the largest
    number is padded with states that stay zero and are left out of its sums). Row 2
    (not fed back) uses the states that reach the follower position, zero-padded.
    """
    idx = [[mod.force_idx if row == 0 else force_states(mod.a, mod.c[row]) for mod in run]
           for run in models]
    n = max(len(i) for run in idx for i in run)
    a = np.zeros((n, n, k, m, 1))
    b = np.zeros((n, k, m, 1))
    c = np.zeros((n, k, m, 1))
    d = np.zeros((k, m, 1))
    for r, run in enumerate(models):
        for i, mod in enumerate(run):
            sel = idx[r][i]
            p = len(sel)
            a[:p, :p, r, i, 0] = mod.a[np.ix_(sel, sel)]
            b[:p, r, i, 0] = mod.b[sel]
            c[:p, r, i, 0] = mod.c[row, sel]
            d[r, i, 0] = mod.d[row]
    return _LinearPart(a, b, c, d, k, m, dof)


class _Batch:
    """One sub-batch: runs sharing structure, controller kernel and node-model orders."""

    def __init__(self, scenarios: list[Scenario], models: list[list[NodeModel]]) -> None:
        sc0 = scenarios[0]
        self.scenarios = scenarios
        k, m, dof = len(scenarios), len(sc0.nodes), sc0.dof
        self.k, self.m, self.dof = k, m, dof
        self.dt, self.total = sc0.dt, sc0.steps
        orders = {len(mod.force_idx) for run in models for mod in run}
        self.uniform = len(orders) == 1
        self.force = _part(models, 0, k, m, dof)
        self.per_node_force = None if self.uniform else [
            _part([[run[i]] for run in models], 0, k, 1, dof) for i in range(m)]
        self.follower = _part(models, 2, k, m, dof)
        self.hub = HubBatch([ImplicitEulerHub(sc.hub, sc.dt) for sc in scenarios],
                            [sc.controller for sc in scenarios], dof)
        total = self.total
        fwd, bwd, stale = zip(*(link_schedules(sc) for sc in scenarios))
        self.stale = np.array([sum(s) for s in stale])
        lag = 1
        steps = np.arange(total)
        for sched in (fwd, bwd):
            for run in sched:
                for idx in run:
                    valid = idx >= 0
                    if np.any(valid):
                        lag = max(lag, int(np.max(steps[valid] - idx[valid])))
        # ring of the last R outputs / forces (+ a zero slot R for "nothing arrived yet")
        self.ring = lag + 2
        dtype = np.int16 if self.ring < np.iinfo(np.int16).max else np.int32

        def slots(sched) -> np.ndarray:
            out = np.empty((total, k, m), dtype=dtype)
            for r, run in enumerate(sched):
                for i, idx in enumerate(run):
                    out[:, r, i] = np.where(idx >= 0, idx % self.ring, self.ring)
            return out

        self.slot_fwd, self.slot_bwd = slots(fwd), slots(bwd)
        self.f_op = np.empty((total, k))
        for r, sc in enumerate(scenarios):
            self.f_op[:, r] = sc.operator_input.forces(total, sc.dt)
        self.limit2 = np.array([sc.speed_limit ** 2 for sc in scenarios])
        self.tail_ring = max(1, total - int(0.9 * total))

    # ------------------------------------------------------------------ running
    def run(self, progress: Callable[[int], None]) -> list[dict[str, Any]]:
        k, m, dof, dt, total = self.k, self.m, self.dof, self.dt, self.total
        ring = self.ring
        y_ring = np.zeros((ring + 1, k, dof))
        f_ring = np.zeros((ring + 1, k, m, dof))
        acc = _Accumulators(k, m, dof, self.tail_ring)
        hub = self.hub
        active = np.arange(k)               # original index of each run still stepping
        cols = np.arange(k)[:, None]
        nodes = np.arange(m)[None, :]
        results: list[dict | None] = [None] * k
        stride = max(1, total // 50)
        for n in range(total):
            commands = y_ring[self.slot_fwd[n, active], cols]             # (K, M, dof)
            sent = self._node_forces(commands)
            f_ring[n % ring] = sent
            rows = f_ring[self.slot_bwd[n, active], cols, nodes]
            f_op = np.repeat(self.f_op[n, active][:, None], dof, axis=1)
            y, gain, direction, _alpha, braked = hub.step(f_op, rows)
            y_ring[n % ring] = y
            follower = self.follower.step(commands)
            acc.add(n, hub, y, gain, direction, braked, sent, follower, dt)
            with np.errstate(invalid="ignore"):
                bad = ~(row_dot(y, y) <= self.limit2[active]) | ~np.isfinite(hub.energy)
            if np.any(bad):
                for j in np.nonzero(bad)[0]:
                    results[active[j]] = self._summary(active[j], acc.stats(j, n + 1, hub,
                                                                             dt, True))
                keep = ~bad
                active, cols = active[keep], cols[:np.count_nonzero(keep)]
                y_ring, f_ring = y_ring[:, keep], f_ring[:, keep]
                hub.select(keep)
                acc.select(keep)
                for part in (self.force, self.follower, *(self.per_node_force or [])):
                    part.select(keep)
                if active.size == 0:
                    break
            if n % stride == 0:
                progress(n)
        for j, r in enumerate(active):
            results[r] = self._summary(r, acc.stats(j, total, hub, dt, False))
        progress(total)
        return results  # type: ignore[return-value]

    def _node_forces(self, commands: np.ndarray) -> np.ndarray:
        if self.uniform:
            return self.force.step(commands)
        return np.concatenate([part.step(commands[:, i:i + 1])
                               for i, part in enumerate(self.per_node_force)], axis=1)

    def _summary(self, r: int, stats: RunStats) -> dict[str, Any]:
        stats.stale_dropped = int(self.stale[r])
        return summary_from_stats(self.scenarios[r], stats)


class _Accumulators:
    """The running parts of :class:`RunStats` for every run (run axis first)."""

    _FIELDS = ("peak", "last_exceed", "min_energy", "hub_energy_max", "injected", "peak_mod",
               "sq_mod", "sq_recv", "sq_sync", "sq_transp", "sq_exerted", "node_energy",
               "node_energy_min", "node_power_peak", "braked")

    def __init__(self, k: int, m: int, dof: int, tail: int) -> None:
        self.peak = np.full(k, -np.inf)
        self.last_exceed = np.full(k, -1)
        self.min_energy = np.full(k, np.inf)
        self.hub_energy_max = np.full(k, -np.inf)
        self.injected = np.full(k, -np.inf)
        self.peak_mod = np.full(k, np.nan)
        self.sq_mod = np.zeros((k, m))
        self.sq_recv = np.zeros((k, m))
        self.sq_sync = np.zeros((k, m))
        self.sq_transp = np.zeros(k)
        self.sq_exerted = np.zeros(k)
        self.node_energy = np.zeros((k, m))
        self.node_energy_min = np.full((k, m), np.inf)
        self.node_power_peak = np.full((k, m), -np.inf)
        self.braked = np.zeros(k, dtype=np.int64)
        self.tail = tail
        self.speeds = np.zeros((tail, k))   # ring of the last ``tail`` speeds

    def select(self, keep) -> None:
        for name in self._FIELDS:
            setattr(self, name, getattr(self, name)[keep])
        self.speeds = self.speeds[:, keep]

    def add(self, n: int, hub: HubBatch, y, gain, direction, braked, sent, follower,
            dt: float) -> None:
        """Fold step ``n`` in (the same expressions as :func:`~.summary.stats_from_result`)."""
        with np.errstate(all="ignore"):
            speed = np.sqrt(row_dot(y, y))
            self.speeds[n % self.tail] = speed
            self.peak = np.maximum(self.peak, speed)
            self.last_exceed = np.where(speed > 0.01 * self.peak, n, self.last_exceed)
            self.min_energy = np.minimum(self.min_energy, hub.energy)
            hub_energy = 0.5 * hub.mass * row_dot(hub.v, hub.v) + 0.5 * hub.k * row_dot(
                hub.x, hub.x)
            self.hub_energy_max = np.maximum(self.hub_energy_max, hub_energy)
            self.injected = np.maximum(self.injected, hub.operator_work)
            held = hub.held
            modified = held + gain[:, :, None] * direction[:, None, :]
            modification = modified - held
            finite = np.where(np.isfinite(modification), np.abs(modification), np.nan)
            self.peak_mod = np.fmax(self.peak_mod, np.fmax.reduce(finite, axis=(1, 2)))
            self.sq_mod = self.sq_mod + row_dot(modification, modification)
            self.sq_recv = self.sq_recv + row_dot(held, held)
            lag = hub.x[:, None, :] - follower
            self.sq_sync = self.sq_sync + row_dot(lag, lag)
            exerted = metrics.node_sum(sent)
            error = metrics.node_sum(modified) - exerted
            self.sq_transp = self.sq_transp + row_dot(error, error)
            self.sq_exerted = self.sq_exerted + row_dot(exerted, exerted)
            power = row_dot(modified, y[:, None, :])
            self.node_energy = self.node_energy + dt * power
            self.node_energy_min = np.minimum(self.node_energy_min, self.node_energy)
            self.node_power_peak = np.maximum(self.node_power_peak, np.abs(power))
            self.braked = self.braked + braked

    def stats(self, j: int, steps: int, hub: HubBatch, dt: float, diverged: bool) -> RunStats:
        """:class:`RunStats` of run ``j`` after ``steps`` steps (``stale_dropped`` left 0)."""
        tail_steps = np.arange(int(0.9 * steps), steps)
        peak = float(self.peak[j])
        if not np.isfinite(peak):
            settling = None
        elif peak == 0.0:
            settling = 0.0
        elif self.last_exceed[j] == steps - 1:
            settling = None
        else:
            settling = float((int(self.last_exceed[j]) + 1) * dt)
        return RunStats(
            steps=steps, diverged=diverged, stale_dropped=0,
            min_energy=float(self.min_energy[j]), final_energy=float(hub.energy[j]),
            hub_energy_max=float(self.hub_energy_max[j]),
            injected_energy=float(self.injected[j]), speed_peak=peak,
            speed_final=float(np.max(self.speeds[tail_steps % self.tail, j])),
            settling_time=settling, final_position=hub.x[j].copy(),
            dissipated=hub.dissipated[j].copy(),
            peak_force_modification=float(self.peak_mod[j]),
            braked_steps=int(self.braked[j]), sum_sq_modification=self.sq_mod[j].copy(),
            sum_sq_received=self.sq_recv[j].copy(), sum_sq_sync=self.sq_sync[j].copy(),
            sum_sq_transparency=float(self.sq_transp[j]),
            sum_sq_exerted=float(self.sq_exerted[j]),
            node_energy_final=self.node_energy[j].copy(),
            node_energy_min=self.node_energy_min[j].copy(),
            node_power_peak=self.node_power_peak[j].copy())
