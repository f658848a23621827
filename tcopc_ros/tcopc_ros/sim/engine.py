"""Simulation engines: ``reference`` (object by object) and ``fast`` (same core, leaner).

The fast engine runs exactly the same hub kernel (:meth:`HubCore.step_raw`)
step by step, but

- computes every delay line's release schedule up front
  (:func:`~tcopc_ros.core.delay.release_schedule`, the vectorized twin of
  :class:`~tcopc_ros.core.delay.DelayLine`),
- steps only the node states that reach the force on plain floats
  (:class:`~.nodes.NodeModel`; the batch engine repeats these operations bit for
  bit on arrays), and
- computes the followers' velocity and position, which do not feed back, after
  the run in blocks with lifted state-space matrices (:class:`LiftedNode`).

The two engines agree to round-off (the parity tests check ``1e-9`` of each
signal's scale).
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from contextlib import contextmanager
from itertools import chain
from math import isfinite
from operator import mul

import numpy as np

from ..core.delay import release_schedule
from ..core.hub import ImplicitEulerHub
from ..core.hub_core import HubCore
from ..core.remote import RemoteNode
from ..scenario import Scenario
from .metrics import row_dot
from .nodes import NodeModel
from .simulator import SimResult, simulate

__all__ = ["run", "simulate_fast", "LiftedNode", "link_schedules"]

_MAX_BLOCK = 256


class LiftedNode:
    """A :class:`RemoteNode`'s discrete model evaluated over blocks of inputs.

    Parameters
    ----------
    node : RemoteNode or NodeModel
        Supplies the discrete matrices (``a``, ``b``, ``c``, ``d``); the state starts at zero.
    block : int
        Largest block length.
    dof : int
        Degrees of freedom (independent copies of the model).
    """

    def __init__(self, node: RemoteNode | NodeModel, block: int, dof: int = 1) -> None:
        a, b, c, d = node.a, node.b, node.c, node.d
        nx = a.shape[0]
        self.block = block
        self.state = np.zeros((nx, dof))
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
    fwd, bwd, stale = link_schedules(scenario)
    models = [NodeModel(RemoteNode(spec.model, dt, dof)) for spec in scenario.nodes]
    fwd_l = [f.tolist() for f in fwd]
    bwd_l = [b.tolist() for b in bwd]
    f_op = scenario.operator_input.forces(total, dt).tolist()
    op_rows = [[f] * dof for f in f_op]

    # Per node: its force rows as sent, step by step (the hub reads them delayed).
    sent: list[list[list[float]]] = [[] for _ in range(m)]
    outputs: list[list[float]] = []    # y per step: what the nodes read, delayed
    records: list[tuple] = []
    record, emit = records.append, outputs.append
    zero_row = [0.0] * dof
    limit2 = scenario.speed_limit ** 2
    diverged = False
    stride = max(1, total // 50)
    step_raw = hub.step_raw
    links = list(zip(fwd_l, bwd_l, sent, ([model.force_stepper() for _ in range(dof)]
                                          for model in models)))
    n_done = 0
    for n in range(total):
        rows = []
        for f_idx, b_idx, history, steppers in links:
            j = f_idx[n]
            command = outputs[j] if j >= 0 else zero_row
            if dof == 1:
                row = [steppers[0](command[0])]
            else:
                row = [st(u) for st, u in zip(steppers, command)]
            history.append(row)
            k = b_idx[n]
            rows.append(history[k] if k >= 0 else zero_row)
        raw = step_raw(op_rows[n], rows)
        record((raw, raw[1][:], hub._x, hub._v, hub.operator_work, hub._dissipated[:]))
        y = raw[0]
        emit(y)
        n_done = n + 1
        # Divergence: the run is cut at the first bad step (that step included).
        if not sum(map(mul, y, y)) <= limit2 or not isfinite(raw[5]):
            diverged = True
            break
        if progress is not None and n % stride == 0:
            progress(n, total)
    if progress is not None:
        progress(n_done, total)

    raws, rec_recv, rec_x, rec_v, rec_w, rec_diss = zip(*records) if records else ((),) * 6
    rec_y, _, rec_gain, rec_dir, rec_alpha, rec_e, rec_eu, rec_brake = (
        zip(*raws) if raws else ((),) * 8)
    with np.errstate(all="ignore"):
        x = _stack(rec_x, (n_done, dof))
        y = _stack(rec_y, (n_done, dof))
        v = _stack(rec_v, (n_done, dof))
        model = scenario.hub
        hub_energy = 0.5 * model.mass * row_dot(v, v) + 0.5 * model.stiffness * row_dot(x, x)
        received = _stack((r for rows in rec_recv for r in rows), (n_done, m, dof))
        modified = received + (_stack(rec_gain, (n_done, m, 1))
                               * _stack(rec_dir, (n_done, 1, dof)))
        forces_sent = np.stack([_stack(h[:n_done], (n_done, dof)) for h in sent], axis=1)
        follower = _followers(models, fwd, y, n_done)
    return SimResult(
        scenario=scenario, time=np.arange(n_done) * dt,
        operator_force=np.repeat(np.asarray(f_op[:n_done])[:, None], dof, axis=1),
        output=y, hub_position=x,
        forces_received=received, forces_modified=modified,
        alpha=_stack(rec_alpha, (n_done, m)), energy=np.array(rec_e),
        energy_uncontrolled=np.array(rec_eu), hub_energy=hub_energy,
        operator_work=np.array(rec_w), dissipated=_stack(rec_diss, (n_done, m)),
        follower_velocity=follower[:, :, 1, :], follower_position=follower[:, :, 2, :],
        braked=np.array(rec_brake, dtype=bool), diverged=diverged, stale_dropped=stale,
        forces_sent=forces_sent)


def link_schedules(scenario: Scenario) -> tuple[list[np.ndarray], list[np.ndarray], list[int]]:
    """Release schedules of every link: ``(forward, backward, stale counts)``.

    ``forward[i][n]`` is the hub step whose output node ``i`` holds at step ``n``
    (it reads before the hub sends), ``backward[i][n]`` the node step whose force
    the hub holds at step ``n`` (−1: nothing yet); see
    :func:`~tcopc_ros.core.delay.release_schedule`. Stale counts: forward links, then
    backward links.
    """
    total, dt = scenario.steps, scenario.dt
    fwd, bwd, stale = [], [], []
    for spec in scenario.nodes:
        idx, st = release_schedule(spec.forward, total, dt, receiver_first=True)
        fwd.append(idx)
        stale.append(st)
    for spec in scenario.nodes:
        idx, st = release_schedule(spec.backward, total, dt, receiver_first=False)
        bwd.append(idx)
        stale.append(st)
    return fwd, bwd, stale


def _followers(models: list[NodeModel], fwd: list[np.ndarray], y: np.ndarray,
               n_done: int) -> np.ndarray:
    """Every node's outputs ``[F, v_f, x_f]`` for the commands it read, (N, M, 3, dof).

    The followers do not feed back, so their states are computed after the run, in
    blocks (:class:`LiftedNode`); only ``v_f`` and ``x_f`` are used.
    """
    dof = y.shape[1]
    out = np.zeros((n_done, len(models), 3, dof))
    block = max(1, min(_MAX_BLOCK, n_done))
    for i, model in enumerate(models):
        idx = fwd[i][:n_done]
        commands = np.where((idx >= 0)[:, None], y[np.maximum(idx, 0)], 0.0)
        out[:, i] = LiftedNode(model, block, dof).run(commands)
    return out


def run(scenario: Scenario, engine: str = "fast",
        progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run ``scenario`` with the named engine (``"fast"`` or ``"reference"``)."""
    if engine == "fast":
        return simulate_fast(scenario, progress)
    if engine == "reference":
        return simulate(scenario, progress)
    raise ValueError(f"engine: expected 'fast' or 'reference', got {engine!r}")
