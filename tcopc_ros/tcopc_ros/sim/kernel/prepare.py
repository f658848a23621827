"""From a scenario to the kernel's records, and from the kernel's records to results.

Everything here is plain Python and NumPy around the compiled
:func:`~.loop.network_loop`: the hub's parameters come from the core's one builder
(:func:`~tcopc_ros.core.step.records.hub_params`), the nodes' discrete models, the delay
lines' schedules and the operator's forces are turned into the loop's records once per run.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ...core.delay import ConstantDelay, SinusoidDelay
from ...core.device import PortRun, device_params, new_device_state
from ...core.hub import HubModel, ImplicitEulerHub
from ...core.ports import wave_node_denominator
from ...core.remote import RemoteNode
from ...core.step import HubParams, HubState, hub_params
from ...scenario import Scenario
from ..device_port import port_run
from ..faults import COUNT_KEYS, LineFaults
from ..simulator import hub_sensing
from .loop import NodeModels, RunInputs, Totals, Trajectories, network_loop
from .schedule import schedule_from_release

__all__ = ["KernelInputs", "KernelRun", "prepare_inputs", "scenario_hub_params", "link_schedules",
           "execute", "reaching_states", "node_models", "hub_sequence"]


@dataclass
class KernelInputs:
    """One run's records for :func:`~.loop.network_loop`, and what the results need."""

    hub: HubParams
    models: NodeModels
    run: RunInputs
    #: the device at the hub's port, at rest (unused without ``device:``)
    device: tuple
    stale: list[int]
    #: release times of every line (forward links, then backward links) and its poll order
    releases: list[tuple[np.ndarray, bool]]
    #: the injected faults' verdicts per line (:class:`~tcopc_ros.sim.faults.LineFaults`)
    faults: LineFaults | None = None

    @property
    def dt(self) -> float:
        return self.hub.dt

    def fault_counts_until(self, steps: int) -> dict[str, list[int]]:
        """Injected-fault counts per line over the first ``steps`` steps (see ``stale_until``)."""
        if self.faults is None:
            return {key: [0] * len(self.releases) for key in COUNT_KEYS}
        return self.faults.counts_until(steps)

    def stale_until(self, steps: int) -> list[int]:
        """Stale counts of the lines over the first ``steps`` steps (a run cut at divergence
        drops only what its polls saw, as the reference engine's delay lines count)."""
        if steps >= self.run.operator_force.shape[0]:
            return list(self.stale)
        return [schedule_from_release(release[:steps], self.dt, first)[1]
                for release, first in self.releases]


@dataclass
class KernelRun:
    """What :func:`execute` gives: the loop's records, trajectories cut to the steps run."""

    steps: int
    totals: object          #: :class:`~.loop.Totals`
    trajectories: object    #: :class:`~.loop.Trajectories` (empty unless recorded)
    node_forces: np.ndarray  #: (N, M, dof) the force each node sent per step, N
    hub_state: object       #: the hub's final :class:`~tcopc_ros.core.step.records.HubState`

    @property
    def position(self) -> np.ndarray:
        """The hub's final position, m."""
        return self.hub_state.position.copy()


def link_schedules(scenario: Scenario, faults: LineFaults | None = None
                   ) -> tuple[np.ndarray, np.ndarray, list[int], list]:
    """Release schedules of every link: ``(forward (M, N), backward (M, N), stale counts,
    release times)``.

    ``forward[i, n]`` is the hub step whose output node ``i`` holds at step ``n`` (it
    reads before the hub sends), ``backward[i, n]`` the node step whose force the hub
    holds at step ``n`` (−1: nothing yet); see :mod:`.schedule`. Stale counts: forward
    links, then backward links; the release times ``[(times (N,), receiver first), ...]``
    in the same order. Injected faults (``nodes[i].faults``) change the release times
    (lost: never); ``faults`` (default: a fresh one) keeps their verdicts. A line without
    faults and with a constant or sinusoidal profile is memoized (a study's variants of a
    network, repeated runs).
    """
    faults = faults if faults is not None else LineFaults(scenario)
    total, dt = scenario.steps, scenario.dt
    m = len(scenario.nodes)
    fwd = np.empty((m, total), dtype=np.int64)
    bwd = np.empty((m, total), dtype=np.int64)
    stale, releases = [[], []], [[], []]
    for i, spec in enumerate(scenario.nodes):
        for direction, (profile, schedule) in enumerate(((spec.forward, fwd),
                                                         (spec.backward, bwd))):
            first = direction == 0      # a node reads before the hub sends in a step
            if faults.active or not isinstance(profile, (SinusoidDelay, ConstantDelay)):
                send = np.arange(total) * dt
                delay = profile.delays(send)
                release = send + delay
                if faults.active:
                    release = faults.apply(direction * m + i, send, delay, release)
                held, count = schedule_from_release(release, dt, first)
            else:
                held, count, release = _line_schedule(profile, float(dt), total, first)
            schedule[i] = held
            stale[direction].append(count)
            releases[direction].append((release, first))
    return fwd, bwd, stale[0] + stale[1], releases[0] + releases[1]


@functools.lru_cache(maxsize=64)
def _line_schedule(profile, dt: float, total: int, first: bool):
    """``(held, stale, release times)`` of one fault-free line (shared, never written)."""
    send = _send_times(dt, total)
    if isinstance(profile, SinusoidDelay):   # the paper's links share one ω: one sine
        delay = profile.delays_from_sine(_sine(profile.omega, dt, total))
    else:
        delay = profile.delays(send)
    release = send + delay
    held, count = schedule_from_release(release, dt, first)
    return held, count, release


@functools.lru_cache(maxsize=8)
def _send_times(dt: float, total: int) -> np.ndarray:
    return np.arange(total) * dt


@functools.lru_cache(maxsize=8)
def _sine(omega: float, dt: float, total: int) -> np.ndarray:
    return np.sin(omega * _send_times(dt, total))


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


def node_models(scenario: Scenario) -> NodeModels:
    """Every node's force and follower parts (memoized per process by the nodes' models and
    ΔT: the arrays are shared by the runs that use them, nothing writes to them)."""
    return _node_models(tuple(spec.model for spec in scenario.nodes), float(scenario.dt))


@functools.lru_cache(maxsize=512)
def _node_models(models_in: tuple, dt: float) -> NodeModels:
    nodes = [RemoteNode(model, dt) for model in models_in]
    m = len(nodes)
    force = [reaching_states(node.a, node.c[0]) for node in nodes]
    follow = [reaching_states(node.a, node.c[1:]) for node in nodes]
    nf = max(1, max(len(idx) for idx in force))
    npf = max(1, max(len(idx) for idx in follow))
    force_a, force_b, force_c = np.zeros((m, nf, nf)), np.zeros((m, nf)), np.zeros((m, nf))
    follow_a, follow_b = np.zeros((m, npf, npf)), np.zeros((m, npf))
    follow_c = np.zeros((m, 2, npf))
    for i, node in enumerate(nodes):
        sel, k = force[i], len(force[i])
        force_a[i, :k, :k] = node.a[np.ix_(sel, sel)]
        force_b[i, :k] = node.b[sel]
        force_c[i, :k] = node.c[0, sel]
        sel, k = follow[i], len(follow[i])
        follow_a[i, :k, :k] = node.a[np.ix_(sel, sel)]
        follow_b[i, :k] = node.b[sel]
        follow_c[i, :, :k] = node.c[1:, sel]
    return NodeModels(
        np.array([len(i) for i in force], dtype=np.int64), force_a, force_b, force_c,
        np.array([node.d[0] for node in nodes]), np.array([len(i) for i in follow],
                                                          dtype=np.int64),
        follow_a, follow_b, follow_c, np.ascontiguousarray(np.array([node.d[1:]
                                                                     for node in nodes])))


def scenario_hub_params(scenario: Scenario) -> HubParams:
    """The hub step's parameters of a scenario (the model the controller believes, the
    device that moves, its sensor and force limit), as the reference engine builds them."""
    dt, dof = scenario.dt, scenario.dof
    if scenario.device_port is not None:    # the device is outside: the hub believes a model
        interval = max(dt, scenario.device_port.dt)
        return hub_params(ImplicitEulerHub(scenario.hub_believed or scenario.hub, interval),
                          scenario.controller, dof, device_force_max=scenario.device_force_max,
                          device_port=True)
    device = ImplicitEulerHub(scenario.hub, dt)
    sensing = hub_sensing(scenario)
    if scenario.hub_believed is None:
        return hub_params(device, scenario.controller, dof, sensing=sensing,
                          device_force_max=scenario.device_force_max)
    return hub_params(ImplicitEulerHub(scenario.hub_believed, dt), scenario.controller, dof,
                      device, scenario.device_xi, sensing, scenario.device_force_max)


def prepare_inputs(scenario: Scenario) -> KernelInputs:
    """The kernel's records for ``scenario``."""
    dt, total, dof = scenario.dt, scenario.steps, scenario.dof
    hub = scenario_hub_params(scenario)
    faults = LineFaults(scenario)
    fwd, bwd, stale, releases = link_schedules(scenario, faults)
    models = node_models(scenario)
    if scenario.controller.kind == "wave":
        for b, feedthrough in zip(hub.wave_impedance, models.force_d):
            wave_node_denominator(float(b), float(feedthrough))
    f_op = scenario.operator_input.forces(total, dt)
    run = RunInputs(np.repeat(f_op[:, None], dof, axis=1),
                    fwd, bwd, _no_messages(len(scenario.nodes), hub.width),
                    float(scenario.speed_limit), False)
    device = port_run(scenario) if scenario.device_port is not None else no_port(dof)
    return KernelInputs(hub, models, run, device, stale, releases,
                        faults if faults.active else None)


def no_port(dof: int) -> tuple:
    """``network_loop``'s device arguments of a run without a device port (never read)."""
    params = device_params(HubModel(1.0, 0.0, 0.0), 1.0, dof)
    run = PortRun(np.zeros((0, dof)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
                  np.zeros((0, dof)), 1.0, 1.0, False, np.full(1, -1, dtype=np.int64),
                  np.full(1, -1, dtype=np.int64))
    return params, new_device_state(dof), run


@functools.lru_cache(maxsize=64)
def _no_messages(m: int, width: int) -> np.ndarray:
    """``RunInputs.given`` meaning "computed from the node models" (shared, never written)."""
    return np.zeros((0, m, width))


def execute(inputs: KernelInputs, record: bool) -> KernelRun:
    """Run the compiled loop on prepared records."""
    run = inputs.run._replace(record=bool(record))
    device, device_state, port = inputs.device
    if inputs.hub.device_port:      # a fresh device for every execution
        device_state = new_device_state(inputs.hub.dof)
        port = port._replace(commands=np.zeros_like(port.commands),
                             ticked=np.full(1, -1, dtype=np.int64),
                             seen=np.full(1, -1, dtype=np.int64))
    totals, traj, sent, hub = network_loop(inputs.hub, inputs.models, run, device,
                                           device_state, port)
    steps = int(totals[0][0])
    keep = steps if record else 0
    return KernelRun(steps, Totals(*totals), Trajectories(*(a[:keep] for a in traj)), sent,
                     HubState(*hub))


def hub_sequence(params: HubParams, f_op: np.ndarray, rows: np.ndarray) -> KernelRun:
    """The kernel's hub driven by given messages, without delay (the parity tests).

    Parameters
    ----------
    params : HubParams
    f_op : ndarray, shape (N, dof)
        The operator's force per step, N.
    rows : ndarray, shape (N, M, width)
        The messages as received per step (a row with a non-finite value: a lost sample).
    """
    total, m = rows.shape[0], rows.shape[1]
    one, none = np.ones(m, dtype=np.int64), np.zeros((m, 1, 1))
    models = NodeModels(one, none, np.zeros((m, 1)), np.zeros((m, 1)), np.zeros(m), one, none,
                        np.zeros((m, 1)), np.zeros((m, 2, 1)), np.zeros((m, 2)))
    run = RunInputs(np.ascontiguousarray(f_op, dtype=float),
                    np.full((m, total), -1, dtype=np.int64),
                    np.ascontiguousarray(np.broadcast_to(np.arange(total), (m, total))),
                    np.ascontiguousarray(rows, dtype=float), math.inf, True)
    totals, traj, sent, hub = network_loop(params, models, run, *no_port(params.dof))
    return KernelRun(int(totals[0][0]), Totals(*totals), Trajectories(*traj), sent,
                     HubState(*hub))
