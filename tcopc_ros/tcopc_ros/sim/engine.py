"""Simulation engines: ``reference`` (object by object) and ``fast`` (same core, batched).

The fast engine runs exactly the same hub kernel (:meth:`HubCore.step_raw`)
step by step, but

- computes every delay line's release schedule up front
  (:func:`~tcopc_ros.core.delay.release_schedule`, the vectorized twin of
  :class:`~tcopc_ros.core.delay.DelayLine`), and
- advances the remote nodes (linear, time-invariant) in blocks with lifted
  state-space matrices.

This is valid because a node's output at step ``j`` depends on hub outputs at
least one forward lag earlier, so the hub can run a whole round-trip lag
``K`` ahead of what the nodes have been computed for. The two engines agree
to round-off (the parity tests check ``rtol = 1e-9``).
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from contextlib import contextmanager
from itertools import chain

import numpy as np

from ..core.delay import release_schedule
from ..core.hub import ImplicitEulerHub
from ..core.hub_core import HubCore
from ..core.remote import RemoteNode
from ..scenario import Scenario
from .simulator import SimResult, simulate

__all__ = ["run", "simulate_fast", "LiftedNode"]

_MAX_BLOCK = 256


class LiftedNode:
    """A :class:`RemoteNode`'s discrete model evaluated over blocks of inputs.

    Parameters
    ----------
    node : RemoteNode
        Supplies the discrete matrices (``a``, ``b``, ``c``, ``d``) and the state.
    block : int
        Largest block length.
    """

    def __init__(self, node: RemoteNode, block: int) -> None:
        a, b, c, d = node.a, node.b, node.c, node.d
        nx = a.shape[0]
        self.block = block
        self.state = node.state.copy()
        powers = [np.eye(nx)]
        for _ in range(block):
            powers.append(a @ powers[-1])
        self.a_pow = np.array(powers)                                  # (block+1, nx, nx)
        self.obs = np.einsum("on,knm->kom", c, self.a_pow[:block])     # C A^k
        self.ctrl = np.einsum("knm,m->kn", self.a_pow[:block], b)      # A^k B
        markov = np.zeros((block, c.shape[0]))
        markov[0] = d
        markov[1:] = np.einsum("on,kn->ko", c, self.ctrl[:block - 1])  # C A^(k-1) B
        lag = np.arange(block)[:, None] - np.arange(block)[None, :]
        self.toeplitz = np.where((lag >= 0)[..., None], markov[np.clip(lag, 0, None)], 0.0)

    def run(self, inputs: np.ndarray) -> np.ndarray:
        """Apply ``inputs`` (L, dof); return outputs (L, 3, dof) = [force, v_f, x_f]."""
        out = np.empty((inputs.shape[0], self.obs.shape[1], inputs.shape[1]))
        for start in range(0, inputs.shape[0], self.block):
            u = inputs[start:start + self.block]
            n = u.shape[0]
            x0 = self.state
            out[start:start + n] = (np.einsum("kon,nd->kod", self.obs[:n], x0)
                                    + np.einsum("kmo,md->kod", self.toeplitz[:n, :n], u))
            self.state = self.a_pow[n] @ x0 + np.einsum("mn,md->nd", self.ctrl[:n][::-1], u)
        return out


def _stack(rows, shape: tuple[int, ...]) -> np.ndarray:
    """Flatten an iterable of equal-length float lists into an array of ``shape``.

    ``np.fromiter`` over the chained rows is 3–5x faster than ``np.array`` on nested lists.
    """
    count = int(np.prod(shape))
    return np.fromiter(chain.from_iterable(rows), dtype=float, count=count).reshape(shape)


@contextmanager
def _gc_paused():
    """Pause the cyclic garbage collector (restored on exit, also on error).

    The step loop allocates ~10 small containers per step and no reference
    cycles; generation-0 collections over the growing record list were the
    largest single cost of the loop (~40 % of the run).
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def simulate_fast(scenario: Scenario,
                  progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run a scenario with the fast engine; same result as :func:`simulate`."""
    with _gc_paused():
        return _simulate_fast(scenario, progress)


def _simulate_fast(scenario: Scenario,
                   progress: Callable[[int, int], None] | None) -> SimResult:
    dt, dof, total = scenario.dt, scenario.dof, scenario.steps
    m = len(scenario.nodes)
    hub = HubCore(ImplicitEulerHub(scenario.hub, dt), scenario.controller, dof)
    fwd, bwd, stale = [], [], []
    for spec in scenario.nodes:
        idx, st = release_schedule(spec.forward, total, dt, receiver_first=True)
        fwd.append(idx)
        stale.append(st)
    for spec in scenario.nodes:
        idx, st = release_schedule(spec.backward, total, dt, receiver_first=False)
        bwd.append(idx)
        stale.append(st)
    steps_idx = np.arange(total)
    lags = []
    for i in range(m):
        lf = steps_idx - fwd[i]
        lb = steps_idx - bwd[i]
        lag_f = int(lf[fwd[i] >= 0].min()) if np.any(fwd[i] >= 0) else total
        lag_b = int(lb[bwd[i] >= 0].min()) if np.any(bwd[i] >= 0) else total
        lags.append(lag_f + lag_b)
    block = max(1, min(min(lags), _MAX_BLOCK, total))
    lifted = [LiftedNode(RemoteNode(spec.model, dt, dof), block) for spec in scenario.nodes]
    node_out = np.zeros((m, total, 3, dof))
    node_done = [0] * m
    outputs = np.zeros((total, dof))
    f_op = scenario.operator_input.forces(total, dt).tolist()

    records: list[tuple] = []
    record = records.append
    limit2 = scenario.speed_limit ** 2
    diverged = False
    n_done = 0
    stride = max(1, total // 50)
    zero_row = [0.0] * dof
    step_raw = hub.step_raw
    op_rows = [[f] * dof for f in f_op]
    for n0 in range(0, total, block):
        n1 = min(total, n0 + block)
        for i in range(m):
            # Every node sample whose command is already known (sent before n0).
            stop = int(np.searchsorted(fwd[i], n0, side="left"))
            start = node_done[i]
            if stop > start:
                idx = fwd[i][start:stop]
                u = np.where((idx >= 0)[:, None], outputs[np.maximum(idx, 0)], 0.0)
                node_out[i, start:stop] = lifted[i].run(u)
                node_done[i] = stop
        per_link = []
        for i in range(m):
            idx = bwd[i][n0:n1]
            block_rows = node_out[i, np.maximum(idx, 0), 0, :].tolist()
            if idx[0] < 0:
                block_rows = [r if k >= 0 else zero_row for r, k in zip(block_rows, idx.tolist())]
            per_link.append(block_rows)
        for op_row, rows in zip(op_rows[n0:n1], zip(*per_link)):
            raw = step_raw(op_row, rows)
            record((raw, raw[1][:], hub._x, hub._v, hub.operator_work, hub._dissipated[:]))
        block_y = np.array([r[0][0] for r in records[n0:n1]]).reshape(n1 - n0, dof)
        outputs[n0:n1] = block_y
        # Divergence: checked per block, the run is cut at the first bad step.
        with np.errstate(all="ignore"):
            bad = ~(np.sum(block_y * block_y, axis=1) <= limit2) | ~np.isfinite(
                np.array([r[0][5] for r in records[n0:n1]]))
        if np.any(bad):
            n_done = n0 + int(np.argmax(bad)) + 1
            diverged = True
            break
        n_done = n1
        if progress is not None and (n0 // block) % max(1, stride // block) == 0:
            progress(n1, total)
    # Remaining node samples (for the follower-state plots).
    for i in range(m):
        start, stop = node_done[i], n_done
        if stop > start:
            idx = fwd[i][start:stop]
            u = np.where((idx >= 0)[:, None], outputs[np.maximum(idx, 0)], 0.0)
            node_out[i, start:stop] = lifted[i].run(u)
    if progress is not None:
        progress(n_done, total)

    del records[n_done:]
    raws, rec_recv, rec_x, rec_v, rec_w, rec_diss = zip(*records) if records else ((),) * 6
    rec_y, _, rec_gain, rec_dir, rec_alpha, rec_e, rec_eu, rec_brake = (
        zip(*raws) if raws else ((),) * 8)
    with np.errstate(all="ignore"):
        x = _stack(rec_x, (n_done, dof))
        y = _stack(rec_y, (n_done, dof))
        v = _stack(rec_v, (n_done, dof))
        model = scenario.hub
        hub_energy = 0.5 * model.mass * np.sum(v * v, axis=1) + 0.5 * model.stiffness * np.sum(
            x * x, axis=1)
        received = _stack((r for rows in rec_recv for r in rows), (n_done, m, dof))
        modified = received + (_stack(rec_gain, (n_done, m, 1))
                               * _stack(rec_dir, (n_done, 1, dof)))
    return SimResult(
        scenario=scenario, time=np.arange(n_done) * dt,
        operator_force=np.repeat(np.asarray(f_op[:n_done])[:, None], dof, axis=1),
        output=y, hub_position=x,
        forces_received=received, forces_modified=modified,
        alpha=_stack(rec_alpha, (n_done, m)), energy=np.array(rec_e),
        energy_uncontrolled=np.array(rec_eu), hub_energy=hub_energy,
        operator_work=np.array(rec_w), dissipated=_stack(rec_diss, (n_done, m)),
        follower_velocity=np.moveaxis(node_out[:, :n_done, 1, :], 0, 1),
        follower_position=np.moveaxis(node_out[:, :n_done, 2, :], 0, 1),
        braked=np.array(rec_brake, dtype=bool), diverged=diverged, stale_dropped=stale)


def run(scenario: Scenario, engine: str = "fast",
        progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run ``scenario`` with the named engine (``"fast"`` or ``"reference"``)."""
    if engine == "fast":
        return simulate_fast(scenario, progress)
    if engine == "reference":
        return simulate(scenario, progress)
    raise ValueError(f"engine: expected 'fast' or 'reference', got {engine!r}")
