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
  the run by filtering the commands each node read.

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
from .nodes import NodeModel, force_states
from .simulator import SimResult, simulate

__all__ = ["run", "simulate_fast", "link_schedules", "single_threaded_blas"]

def _stack(rows, shape: tuple[int, ...]) -> np.ndarray:
    """Flatten an iterable of equal-length float lists into an array of ``shape``.

    ``np.fromiter`` over the chained rows is 3–5x faster than ``np.array`` on nested lists.
    """
    count = int(np.prod(shape))
    return np.fromiter(chain.from_iterable(rows), dtype=float, count=count).reshape(shape)


_BLAS = None


@contextmanager
def single_threaded_blas():
    """Limit BLAS to one thread inside (restored on exit).

    The simulators' matrices are tiny (a node model, a 3x3 Q): with OpenBLAS'
    threads each product wakes a thread pool, which on a busy machine costs
    milliseconds of spinning per call (measured: building a node 2.9 ms of CPU with
    one thread, 9 ms with two). threadpoolctl's controller is built once per process.
    """
    global _BLAS
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - pinned in requirements.txt
        yield
        return
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    with _BLAS.limit(limits=1, user_api="blas"):
        yield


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
    with _gc_paused(), single_threaded_blas():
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
    records: list[tuple] = []         # HubCore.step_raw's tuple per step
    record, emit = records.append, outputs.append
    zero_row = [0.0] * dof
    limit2 = scenario.speed_limit ** 2
    diverged = False
    stride = max(1, total // 50)
    step_raw = hub.step_raw
    steppers = [[model.force_stepper() for _ in range(dof)] for model in models]
    # one DOF: the stepper itself; several: one stepper per DOF, row by row
    node_step = [s[0] if dof == 1 else (lambda u, s=s: [st(x) for st, x in zip(s, u)])
                 for s in steppers]
    links = list(zip(fwd_l, bwd_l, sent, node_step))
    exact = scenario.controller.solver == "exact"
    velocities: list[list[float]] = []   # the hub's velocity after each step (explicit only)
    keep_velocity = velocities.append
    n_done = total
    for n in range(total):
        rows = []
        for f_idx, b_idx, history, step in links:
            j = f_idx[n]
            command = outputs[j] if j >= 0 else zero_row
            row = [step(command[0])] if dof == 1 else step(command)
            history.append(row)
            k = b_idx[n]
            rows.append(history[k] if k >= 0 else zero_row)
        raw = step_raw(op_rows[n], rows)
        record(raw)
        y = raw[0]
        emit(y)
        if not exact:
            keep_velocity(hub._v)
        # Divergence: the run is cut at the first bad step (that step included).
        if not sum(map(mul, y, y)) <= limit2 or not isfinite(raw[5]):
            diverged = True
            n_done = n + 1
            break
        if progress is not None and n % stride == 0:
            progress(n, total)
    if progress is not None:
        progress(n_done, total)

    rec_y, _, rec_gain, rec_dir, rec_alpha, rec_e, rec_eu, rec_brake = (
        zip(*records) if records else ((),) * 8)
    with np.errstate(all="ignore"):
        y = _stack(rec_y, (n_done, dof))
        v = y if exact else _stack(velocities, (n_done, dof))   # exact: the output is v
        # the hub's running sums, step by step: x += ΔT·v, W += ΔT·f_opᵀv
        x = np.cumsum(dt * v, axis=0)
        operator_force = np.repeat(np.asarray(f_op[:n_done])[:, None], dof, axis=1)
        operator_work = np.cumsum(dt * row_dot(operator_force, v))
        model = scenario.hub
        hub_energy = 0.5 * model.mass * row_dot(v, v) + 0.5 * model.stiffness * row_dot(x, x)
        forces_sent = np.stack([_stack(h[:n_done], (n_done, dof)) for h in sent], axis=1)
        received = _held(forces_sent, [b[:n_done] for b in bwd])
        gain = _stack(rec_gain, (n_done, m))
        direction = _stack(rec_dir, (n_done, dof))
        modified = received + gain[:, :, None] * direction[:, None, :]
        # the hub's running sum, Σ ΔT·gain_i·(directionᵀy), step by step
        dissipated = np.cumsum(dt * (gain * row_dot(direction, y)[:, None]), axis=0)
        follower = _followers(models, fwd, y, n_done)
    return SimResult(
        scenario=scenario, time=np.arange(n_done) * dt, operator_force=operator_force,
        output=y, hub_position=x,
        forces_received=received, forces_modified=modified,
        alpha=_stack(rec_alpha, (n_done, m)), energy=np.array(rec_e),
        energy_uncontrolled=np.array(rec_eu), hub_energy=hub_energy,
        operator_work=operator_work, dissipated=dissipated,
        follower_velocity=follower[:, :, 0, :], follower_position=follower[:, :, 1, :],
        braked=np.array(rec_brake, dtype=bool), diverged=diverged, stale_dropped=stale,
        forces_sent=forces_sent)


def _held(sent: np.ndarray, backward: list[np.ndarray]) -> np.ndarray:
    """The rows the hub held at each step, (N, M, dof): the newest released sample per link,
    its previous row kept where a sample is not finite (as :class:`HubCore` does)."""
    n, m, dof = sent.shape
    out = np.zeros_like(sent)
    steps = np.arange(n)
    for i, idx in enumerate(backward):
        rows = np.where((idx >= 0)[:, None], sent[np.maximum(idx, 0), i], 0.0)
        valid = np.isfinite(row_dot(rows, np.ones_like(rows)))
        last = np.maximum.accumulate(np.where(valid, steps, -1))
        out[:, i] = np.where((last >= 0)[:, None], rows[np.maximum(last, 0)], 0.0)
    return out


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
    """Every follower's velocity and position for the commands it read, (N, M, 2, dof).

    They do not feed back, so they are filtered after the run (the discrete transfer
    functions of the states that reach them, by ``scipy.signal.lfilter``).
    """
    from scipy.signal import lfilter, ss2tf

    dof = y.shape[1]
    out = np.zeros((n_done, len(models), 2, dof))
    for i, model in enumerate(models):
        idx = fwd[i][:n_done]
        commands = np.where((idx >= 0)[:, None], y[np.maximum(idx, 0)], 0.0)
        for k, row in enumerate((1, 2)):
            sel = force_states(model.a, model.c[row])
            if not sel:
                out[:, i, k] = model.d[row] * commands
                continue
            num, den = ss2tf(model.a[np.ix_(sel, sel)], model.b[sel][:, None],
                             model.c[row, sel][None, :], [[model.d[row]]])
            out[:, i, k] = lfilter(num[0], den, commands, axis=0)
    return out


def run(scenario: Scenario, engine: str = "fast",
        progress: Callable[[int, int], None] | None = None) -> SimResult:
    """Run ``scenario`` with the named engine (``"fast"`` or ``"reference"``)."""
    if engine == "fast":
        return simulate_fast(scenario, progress)
    if engine == "reference":
        return simulate(scenario, progress)
    raise ValueError(f"engine: expected 'fast' or 'reference', got {engine!r}")
