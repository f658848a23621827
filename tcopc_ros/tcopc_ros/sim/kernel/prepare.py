"""From a scenario to the kernel's arrays, and from the kernel's arrays to results.

Everything here is plain Python and NumPy around the compiled
:func:`~.loop.network_loop`: the core objects a scenario describes (the
implicit-Euler hub, the controller configuration, the nodes' discrete models,
the delay profiles, the operator input) are turned into flat arrays once per
run, and the loop's outputs into a :class:`~tcopc_ros.sim.simulator.SimResult`
or a :class:`~tcopc_ros.sim.summary.RunStats`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ...core.controller import ControllerConfig
from ...core.delay import SinusoidDelay
from ...core.hub import ImplicitEulerHub
from ...core.ports import wave_node_denominator
from ...core.remote import RemoteNode
from ...core.robust import error_box
from ...core.sensing import VelocitySensing
from ...scenario import Scenario
from ..faults import COUNT_KEYS, LineFaults
from ..simulator import hub_sensing
from .loop import (
    KIND_NONE,
    KIND_TCOPC,
    KIND_TDPA,
    KIND_TDPN,
    KIND_WAVE,
    NODE_STAT_NAMES,
    STAT_NAMES,
    network_loop,
)
from .schedule import schedule_from_release

__all__ = ["KernelInputs", "prepare", "hub_arrays", "link_schedules", "execute",
           "reaching_states", "stat_dict"]

_KINDS = {"none": KIND_NONE, "tcopc": KIND_TCOPC, "tdpa": KIND_TDPA, "tdpn": KIND_TDPN,
          "wave": KIND_WAVE}


class _Empty(dict):
    """``network_loop``'s "no given forces", one (0, 0, dof) array per dof."""

    def __missing__(self, dof: int) -> np.ndarray:
        self[dof] = np.zeros((0, 0, dof))
        return self[dof]


_NO_FORCES = _Empty()


@dataclass
class KernelInputs:
    """One run's arrays for :func:`~.loop.network_loop` (see its parameters)."""

    dt: float
    hub_params: np.ndarray
    flags: np.ndarray
    link_params: np.ndarray
    q: np.ndarray
    f_op: np.ndarray
    fwd: np.ndarray
    bwd: np.ndarray
    force_n: np.ndarray
    force_a: np.ndarray
    force_b: np.ndarray
    force_c: np.ndarray
    force_d: np.ndarray
    follow_n: np.ndarray
    follow_a: np.ndarray
    follow_b: np.ndarray
    follow_c: np.ndarray
    follow_d: np.ndarray
    dof: int
    speed_limit: float
    stale: list[int]
    #: release times of every line (forward links, then backward links) and its poll order
    releases: list[tuple[np.ndarray, bool]]
    #: the injected faults' verdicts per line (:class:`~tcopc_ros.sim.faults.LineFaults`)
    faults: LineFaults | None = None
    #: the velocity measurement's noise per step, (N, dof) m/s ((0, dof): exact sensing)
    sense_noise: np.ndarray | None = None

    def fault_counts_until(self, steps: int) -> dict[str, list[int]]:
        """Injected-fault counts per line over the first ``steps`` steps (see ``stale_until``)."""
        if self.faults is None:
            return {key: [0] * len(self.releases) for key in COUNT_KEYS}
        return self.faults.counts_until(steps)

    def stale_until(self, steps: int) -> list[int]:
        """Stale counts of the lines over the first ``steps`` steps (a run cut at divergence
        drops only what its polls saw, as the reference engine's delay lines count)."""
        if steps >= self.f_op.shape[0]:
            return list(self.stale)
        return [schedule_from_release(release[:steps], self.dt, first)[1]
                for release, first in self.releases]


def link_schedules(scenario: Scenario, faults: LineFaults | None = None
                   ) -> tuple[np.ndarray, np.ndarray, list[int], list]:
    """Release schedules of every link: ``(forward (M, N), backward (M, N), stale counts,
    release times)``.

    ``forward[i, n]`` is the hub step whose output node ``i`` holds at step ``n`` (it
    reads before the hub sends), ``backward[i, n]`` the node step whose force the hub
    holds at step ``n`` (−1: nothing yet); see :mod:`.schedule`. Stale counts: forward
    links, then backward links; the release times ``[(times (N,), receiver first), ...]``
    in the same order. The sinusoidal profiles' ``sin(ω t)`` is computed once per ω (the
    paper's links share one). Injected faults (``nodes[i].faults``) change the release
    times (lost: never); ``faults`` (default: a fresh one) keeps their verdicts.
    """
    faults = faults if faults is not None else LineFaults(scenario)
    total, dt = scenario.steps, scenario.dt
    m = len(scenario.nodes)
    send = np.arange(total) * dt
    sines: dict[float, np.ndarray] = {}

    def delays(profile) -> np.ndarray:
        if isinstance(profile, SinusoidDelay):
            if profile.omega not in sines:
                sines[profile.omega] = np.sin(profile.omega * send)
            return profile.delays_from_sine(sines[profile.omega])
        return profile.delays(send)

    fwd = np.empty((m, total), dtype=np.int64)
    bwd = np.empty((m, total), dtype=np.int64)
    stale_fwd, stale_bwd, rel_fwd, rel_bwd = [], [], [], []
    for i, spec in enumerate(scenario.nodes):
        delay = delays(spec.forward)
        release = send + delay
        if faults.active:
            release = faults.apply(i, send, delay, release)
        fwd[i], st = schedule_from_release(release, dt, True)
        stale_fwd.append(st)
        rel_fwd.append((release, True))
        delay = delays(spec.backward)
        release = send + delay
        if faults.active:
            release = faults.apply(m + i, send, delay, release)
        bwd[i], st = schedule_from_release(release, dt, False)
        stale_bwd.append(st)
        rel_bwd.append((release, False))
    return fwd, bwd, stale_fwd + stale_bwd, rel_fwd + rel_bwd


def reaching_states(a: np.ndarray, c_rows: np.ndarray) -> list[int]:
    """Indices of the states that reach the outputs ``c_rows`` (sorted).

    The smallest set holding the states the outputs read (a non-zero in ``c_rows``)
    and every state that drives a member (``a[r, j] ≠ 0`` for a member ``r``): a
    self-contained subsystem that computes those outputs exactly as the whole model.
    """
    members = set(np.nonzero(np.any(np.atleast_2d(c_rows) != 0.0, axis=0))[0].tolist())
    frontier = list(members)
    while frontier:
        r = frontier.pop()
        for j in np.nonzero(a[r])[0].tolist():
            if j not in members:
                members.add(j)
                frontier.append(j)
    return sorted(members)


def _node_arrays(scenario: Scenario) -> tuple[np.ndarray, ...]:
    """Every node's force and follower parts in the kernel's layout (see ``network_loop``).

    Memoized per process by the nodes' models and ΔT (a study's variants of a network,
    repeated runs): the arrays are shared, nothing writes to them. (Not flagged
    read-only: numba would compile the kernel a second time for read-only arrays.)
    """
    key = (tuple(spec.model for spec in scenario.nodes), float(scenario.dt))
    return _node_layout(*key)


@functools.lru_cache(maxsize=512)
def _node_layout(models_in: tuple, dt: float) -> tuple[np.ndarray, ...]:
    models = [RemoteNode(model, dt) for model in models_in]
    m = len(models)
    force = [reaching_states(node.a, node.c[0]) for node in models]
    follow = [reaching_states(node.a, node.c[1:]) for node in models]
    nf = max(1, max(len(idx) for idx in force))
    npf = max(1, max(len(idx) for idx in follow))
    force_a, force_b, force_c = np.zeros((m, nf, nf)), np.zeros((m, nf)), np.zeros((m, nf))
    follow_a, follow_b = np.zeros((m, npf, npf)), np.zeros((m, npf))
    follow_c = np.zeros((m, 2, npf))
    for i, node in enumerate(models):
        sel, k = force[i], len(force[i])
        force_a[i, :k, :k] = node.a[np.ix_(sel, sel)]
        force_b[i, :k] = node.b[sel]
        force_c[i, :k] = node.c[0, sel]
        sel, k = follow[i], len(follow[i])
        follow_a[i, :k, :k] = node.a[np.ix_(sel, sel)]
        follow_b[i, :k] = node.b[sel]
        follow_c[i, :, :k] = node.c[1:, sel]
    arrays = (np.array([len(i) for i in force], dtype=np.int64), force_a, force_b, force_c,
              np.array([node.d[0] for node in models]),
              np.array([len(i) for i in follow], dtype=np.int64), follow_a, follow_b, follow_c,
              np.ascontiguousarray(np.array([node.d[1:] for node in models])))
    return arrays   # shared by the runs that use these nodes: never written to


def hub_arrays(hub: ImplicitEulerHub, config: ControllerConfig,
               device: ImplicitEulerHub | None = None, device_xi: float | None = None,
               sensing: VelocitySensing | None = None, device_force_max: float = math.inf
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(hub_params, flags, link_params, q)`` of ``network_loop`` for a hub and controller
    (``device``, ``device_xi``, ``sensing``: the simulated hub under ``hub.model_error`` and
    its velocity sensor, ``device_force_max`` its force limit, as
    :class:`~tcopc_ros.core.hub_core.HubCore` takes them)."""
    model = hub.model
    split = config.bounded_split
    m = config.n_nodes
    dev = device if device is not None else hub
    dev_xi = float(device_xi) if device_xi is not None else config.xi
    hub_params = np.array([hub.feedthrough, model.mass / hub.dt, model.stiffness, model.mass,
                           config.xi, config.total_damping_max,
                           split.total_max if split is not None else math.inf,
                           config.tdpn_reserve, config.energy_reserve, config.reserve_power,
                           dev.feedthrough, dev.model.mass / hub.dt, dev.model.stiffness,
                           dev.model.mass, dev_xi,
                           *error_box(model.mass, model.damping, model.stiffness, hub.dt,
                                      config.model_error_bound).ravel(),
                           sensing.resolution if sensing is not None else 0.0,
                           config.tank_capacity, float(device_force_max)])
    flags = np.array([_KINDS[config.kind], config.solver == "exact", split is not None,
                      split is not None and split.diagonal, config.hub_index == "share",
                      device is not None and device is not hub, config.robust,
                      sensing is not None], dtype=np.int64)
    weights = np.asarray(config.weights, dtype=float)
    alpha_max = np.asarray(config.alpha_max, dtype=float)
    if split is not None:
        brake_gain = np.array(split.brake_shares, dtype=float)
        brake_alpha = np.where(np.isfinite(alpha_max), alpha_max, math.inf)
    else:
        brake_gain, brake_alpha = weights, np.full(m, math.inf)
    link_params = np.ascontiguousarray(np.stack([
        weights, alpha_max, brake_gain, brake_alpha,
        np.asarray(config.wave_impedance, dtype=float),
        np.asarray(config.force_max, dtype=float)]))
    return hub_params, flags, link_params, np.ascontiguousarray(config.q, dtype=float)


def prepare(scenario: Scenario) -> KernelInputs:
    """The kernel's arrays for ``scenario``."""
    dt, total = scenario.dt, scenario.steps
    device = ImplicitEulerHub(scenario.hub, dt)
    sensing = hub_sensing(scenario)
    if scenario.hub_believed is None:
        hub_params, flags, link_params, q = hub_arrays(
            device, scenario.controller, sensing=sensing,
            device_force_max=scenario.device_force_max)
    else:
        hub_params, flags, link_params, q = hub_arrays(
            ImplicitEulerHub(scenario.hub_believed, dt), scenario.controller, device,
            scenario.device_xi, sensing, scenario.device_force_max)
    faults = LineFaults(scenario)
    fwd, bwd, stale, releases = link_schedules(scenario, faults)
    nodes = _node_arrays(scenario)
    if scenario.controller.kind == "wave":
        for b, feedthrough in zip(link_params[4], nodes[4]):
            wave_node_denominator(float(b), float(feedthrough))
    f_op = np.ascontiguousarray(scenario.operator_input.forces(total, dt), dtype=float)
    return KernelInputs(float(dt), hub_params, flags, link_params, q, f_op, fwd, bwd,
                        *nodes, int(scenario.dof), float(scenario.speed_limit), stale,
                        releases, faults if faults.active else None,
                        np.ascontiguousarray(sensing.noise) if sensing is not None
                        else np.zeros((0, scenario.dof)))


def execute(inputs: KernelInputs, record: bool):
    """Run the compiled loop on prepared inputs; its raw outputs (see ``network_loop``)."""
    return network_loop(inputs.dt, inputs.hub_params, inputs.flags, inputs.link_params,
                        inputs.q, inputs.f_op, inputs.fwd, inputs.bwd, inputs.force_n,
                        inputs.force_a, inputs.force_b, inputs.force_c, inputs.force_d,
                        inputs.follow_n, inputs.follow_a, inputs.follow_b, inputs.follow_c,
                        inputs.follow_d, inputs.dof,
                        inputs.speed_limit, bool(record), _NO_FORCES[inputs.dof],
                        inputs.sense_noise)


def stat_dict(stats: np.ndarray, node_stats: np.ndarray) -> dict[str, object]:
    """The loop's statistics by name (``STAT_NAMES`` and ``NODE_STAT_NAMES``)."""
    out: dict[str, object] = dict(zip(STAT_NAMES, stats.tolist()))
    out.update(zip(NODE_STAT_NAMES, node_stats))
    return out
