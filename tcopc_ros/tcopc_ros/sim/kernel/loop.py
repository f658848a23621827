"""The compiled offline loop: a whole network stepped in one numba function, stage by stage.

:func:`network_loop` runs, at every step ``n``, what the reference engine
(:func:`~tcopc_ros.sim.simulator.simulate`) does with the core objects:

1. :func:`step_nodes` — every node reads the command its forward line holds, steps the
   force part of its discrete model (:class:`~tcopc_ros.core.remote.RemoteNode`'s matrices
   restricted to the states that reach the force) and sends its reply (for tdpn/wave
   through its end of the channel, :mod:`tcopc_ros.core.ports`);
2. :func:`release_to_hub` — the message each backward line holds;
3. the hub step: :func:`~tcopc_ros.core.step.stages.hub_step`, the very function
   :class:`~tcopc_ros.core.hub_core.HubCore` runs;
4. :func:`accumulate` and :func:`record` — the statistics of
   :class:`~tcopc_ros.sim.summary.RunStats`, and the trajectories when asked.

The followers' own states (velocity loop, position) do not feed back: :func:`step_followers`
steps them after the run from the commands each node read. Every sum runs in the reference
engine's order. The loop's records are named tuples, passed to the stages by reference
(:mod:`tcopc_ros.core.step.byref`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import register_jitable

from ...core.device import advance_port, port_truth
from ...core.ports import energy_limited_scale, tdpn_node_scale
from ...core.step.byref import as_tuple, hold, keep_alive, ref
from ...core.step.records import KIND_TDPN, new_port_sample, new_state, new_work
from ...core.step.stages import hub_step, port_step, true_energy
from . import cache  # noqa: F401  (the compiled code's cache folder, before any jit)

__all__ = ["NodeModels", "RunInputs", "Totals", "Trajectories", "network_loop"]


class NodeModels(NamedTuple):
    """Every node's discrete model, split in the part that reaches its force and the
    follower's part (zero-padded to the largest node)."""

    force_states: np.ndarray    #: (M,) states that reach the force
    force_a: np.ndarray         #: (M, F, F)
    force_b: np.ndarray         #: (M, F)
    force_c: np.ndarray         #: (M, F)
    force_d: np.ndarray         #: (M,) the node's feedthrough, N·s/m
    follow_states: np.ndarray   #: (M,) states that reach the follower's velocity and position
    follow_a: np.ndarray        #: (M, P, P)
    follow_b: np.ndarray        #: (M, P)
    follow_c: np.ndarray        #: (M, 2, P) rows: velocity, position
    follow_d: np.ndarray        #: (M, 2)


class RunInputs(NamedTuple):
    """What drives a run: the operator, the delay lines' schedules, optionally the nodes."""

    operator_force: np.ndarray  #: (N, dof) N
    forward: np.ndarray         #: (M, N) the hub step whose message node i holds at n (−1)
    backward: np.ndarray        #: (M, N) the node step whose message the hub holds at n (−1)
    given: np.ndarray           #: (N, M, width) the nodes' messages, given instead of computed
                                #: (the parity tests); (0, M, width): computed
    speed_limit: float          #: divergence when |y| exceeds it, m/s
    record: bool                #: keep the trajectories


class Lines(NamedTuple):
    """What crossed the links, step by step (the delay lines read it back by index)."""

    hub_output: np.ndarray      #: (N, dof) y
    hub_position: np.ndarray    #: (N, dof) x (the sync error)
    hub_messages: np.ndarray    #: (N or 0, M, width) tdpn/wave: the hub's messages
    node_forces: np.ndarray     #: (N, M, dof) each node's force as it sent it
    node_messages: np.ndarray   #: (N or 0, M, width) tdpn/wave: the nodes' messages
    node_commands: np.ndarray   #: (N or 0, M, dof) tdpn/wave: what each node was commanded
    rows: np.ndarray            #: (M, width) this step's messages at the hub
    force_states: np.ndarray    #: (M, dof, F) the nodes' force states
    scratch: np.ndarray         #: (F,) the next force states
    node_in: np.ndarray         #: (M,) tdpn: energy in at the node port; wave: wave used
    node_out: np.ndarray        #: (M,) tdpn: energy out at the node port; wave: wave sent
    node_power: np.ndarray      #: (M,) each node's power this step, W
    free_force: np.ndarray      #: (dof,) a node's force without its feedthrough, N
    received: np.ndarray        #: (width,) the message a node holds
    command: np.ndarray         #: (dof,) the node's command, m/s
    wave: np.ndarray            #: (dof,) the node's reconstructed forward wave


class Totals(NamedTuple):
    """The run's statistics, named as :class:`~tcopc_ros.sim.summary.RunStats` names them
    (one-element arrays are scalars; (M,) arrays per node), and their scratch."""

    steps: np.ndarray
    diverged: np.ndarray
    min_energy: np.ndarray
    final_energy: np.ndarray
    hub_energy_max: np.ndarray
    injected_energy: np.ndarray
    speed_peak: np.ndarray
    speed_final: np.ndarray
    settling_time: np.ndarray
    peak_force_modification: np.ndarray
    braked_steps: np.ndarray
    sum_sq_transparency: np.ndarray
    sum_sq_exerted: np.ndarray
    true_min_energy: np.ndarray
    sum_sq_modification: np.ndarray
    sum_sq_received: np.ndarray
    sum_sq_sync: np.ndarray
    node_energy_final: np.ndarray       #: J, ΔT Σ u'_iᵀy
    node_energy_min: np.ndarray
    node_power_peak: np.ndarray
    channel_energy: np.ndarray          #: J, the link's energy (hub port − node port)
    channel_energy_min: np.ndarray
    speeds: np.ndarray                  #: (N,) |y| per step
    last_exceed: np.ndarray             #: [n] the last step above 1 % of the peak speed
    all_finite: np.ndarray              #: [bool]
    felt: np.ndarray                    #: (dof,) scratch: Σu'_i
    exerted: np.ndarray                 #: (dof,) scratch: Σf_i


class Trajectories(NamedTuple):
    """Every signal per step, named as :class:`~tcopc_ros.sim.simulator.SimResult` names
    them (first axis: step; length 0 unless recorded)."""

    output: np.ndarray
    hub_position: np.ndarray
    forces_received: np.ndarray
    forces_modified: np.ndarray
    alpha: np.ndarray
    energy: np.ndarray
    energy_uncontrolled: np.ndarray
    hub_energy: np.ndarray
    operator_work: np.ndarray
    dissipated: np.ndarray
    follower_velocity: np.ndarray
    follower_position: np.ndarray
    braked: np.ndarray
    node_command: np.ndarray
    true_energy: np.ndarray


@register_jitable(forceinline=True)
def _min_nan(current: float, value: float) -> float:
    """``np.minimum``'s running minimum: NaN, once seen, stays."""
    if current != current or value != value:
        return math.nan
    return value if value < current else current


@register_jitable(forceinline=True)
def _max_nan(current: float, value: float) -> float:
    """``np.maximum``'s running maximum: NaN, once seen, stays."""
    if current != current or value != value:
        return math.nan
    return value if value > current else current


@register_jitable
def new_lines(p, models, inputs) -> Lines:
    total, m, dof, width = inputs.operator_force.shape[0], p.weights.shape[0], p.dof, p.width
    ported = width != dof
    n_msg = total if ported else 0
    nf = models.force_a.shape[1]
    # written at every step before they are read (np.empty: no memset)
    return Lines(np.empty((total, dof)), np.empty((total, dof)), np.empty((n_msg, m, width)),
                 np.empty((total, m, dof)), np.empty((n_msg, m, width)),
                 np.empty((n_msg, m, dof)), np.zeros((m, width)), np.zeros((m, dof, nf)),
                 np.zeros(nf), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(dof),
                 np.zeros(width), np.zeros(dof), np.zeros(dof))


@register_jitable
def new_totals(m: int, dof: int, total: int) -> Totals:
    def one(value):
        return np.full(1, value)
    return Totals(one(0.0), np.zeros(1, dtype=np.bool_), one(np.inf), one(0.0), one(-np.inf),
                  one(-np.inf), one(-np.inf), one(0.0), one(0.0), one(np.nan), one(0.0),
                  one(0.0), one(0.0), one(np.inf), np.zeros(m), np.zeros(m), np.zeros(m),
                  np.zeros(m), np.full(m, np.inf), np.full(m, -np.inf), np.zeros(m),
                  np.full(m, np.inf), np.empty(total), np.full(1, -1, dtype=np.int64),
                  np.ones(1, dtype=np.bool_), np.zeros(dof), np.zeros(dof))


@register_jitable
def new_trajectories(m: int, dof: int, rec: int) -> Trajectories:
    return Trajectories(np.empty((rec, dof)), np.empty((rec, dof)), np.empty((rec, m, dof)),
                        np.empty((rec, m, dof)), np.empty((rec, m)), np.empty(rec),
                        np.empty(rec), np.empty(rec), np.empty(rec), np.empty((rec, m)),
                        np.empty((rec, m, dof)), np.empty((rec, m, dof)),
                        np.empty(rec, dtype=np.bool_), np.empty((rec, m, dof)), np.empty(rec))


@register_jitable(forceinline=True)
def _advance_node(lines, models, i: int, k: int, u: float) -> None:
    """Node ``i``'s force part, DOF ``k``: ``x ← A·x + B·u``."""
    states, new, a, b = lines.force_states, lines.scratch, models.force_a, models.force_b
    nf = models.force_states[i]
    for r in range(nf):
        acc = 0.0
        for j in range(nf):
            acc = acc + a[i, r, j] * states[i, k, j]
        new[r] = acc + b[i, r] * u
    for r in range(nf):
        states[i, k, r] = new[r]


@register_jitable(forceinline=True)
def _free_force(lines, models, i: int, k: int) -> float:
    """Node ``i``'s force on DOF ``k`` before its feedthrough: ``C·x``, N."""
    acc = 0.0
    for j in range(models.force_states[i]):
        acc = acc + models.force_c[i, j] * lines.force_states[i, k, j]
    return acc


@register_jitable(forceinline=True)
def _plain_nodes(p, models, inputs, lines, n: int, t_cmd) -> None:
    """tcopc, tdpa, none: every node is commanded the output its forward line holds."""
    sent, record = lines.node_forces, inputs.record
    for i in range(p.weights.shape[0]):
        j = inputs.forward[i, n]
        power = 0.0
        for k in range(p.dof):
            u = lines.hub_output[j, k] if j >= 0 else 0.0
            sent[n, i, k] = _free_force(lines, models, i, k) + models.force_d[i] * u
            power = power + sent[n, i, k] * u
            if record:
                t_cmd[n, i, k] = u
            _advance_node(lines, models, i, k, u)
        lines.node_power[i] = power


@register_jitable(forceinline=True)
def _ported_nodes(p, models, inputs, lines, n: int, t_cmd) -> None:
    """tdpn, wave: every node runs its end of the channel between the message it holds and
    the force it sends (:mod:`tcopc_ros.core.ports`)."""
    dof, dt = p.dof, p.dt
    sent, free, received, command, wave = (lines.node_forces, lines.free_force, lines.received,
                                           lines.command, lines.wave)
    node_in, node_out, d = lines.node_in, lines.node_out, models.force_d
    for i in range(p.weights.shape[0]):
        j = inputs.forward[i, n]
        for k in range(dof):
            free[k] = _free_force(lines, models, i, k)
        for k in range(dof + 1):
            received[k] = lines.hub_messages[j, i, k] if j >= 0 else 0.0
        if p.kind == KIND_TDPN:
            p1 = 0.0
            p2 = 0.0
            for k in range(dof):
                p1 = p1 + free[k] * received[k]
                p2 = p2 + received[k] * received[k]
            lam = tdpn_node_scale(p1, d[i] * p2,
                                  ((received[dof] + p.tdpn_reserve) - node_out[i]) / dt)
            for k in range(dof):
                command[k] = lam * received[k]
        else:
            demand = 0.0
            for k in range(dof):
                demand = demand + received[k] * received[k]
            demand = 0.5 * dt * demand
            scale = energy_limited_scale(received[dof], node_in[i], demand)
            node_in[i] += scale * scale * demand
            for k in range(dof):
                wave[k] = scale * received[k]
                command[k] = (p.wave_root[i] * wave[k] - free[k]) / (p.wave_impedance[i] + d[i])
        power = 0.0
        for k in range(dof):
            u = command[k]
            sent[n, i, k] = free[k] + d[i] * u
            power = power + sent[n, i, k] * u
            lines.node_commands[n, i, k] = u
            if inputs.record:
                t_cmd[n, i, k] = u
            _advance_node(lines, models, i, k, u)
        lines.node_power[i] = power
        reply = lines.node_messages
        if p.kind == KIND_TDPN:
            if power > 0.0:
                node_out[i] += dt * power
            else:
                node_in[i] -= dt * power
            for k in range(dof):
                reply[n, i, k] = sent[n, i, k]
            reply[n, i, dof] = node_in[i]
        else:
            energy_out = 0.0
            for k in range(dof):
                reply[n, i, k] = p.wave_root[i] * command[k] - wave[k]
                energy_out = energy_out + reply[n, i, k] * reply[n, i, k]
            node_out[i] += 0.5 * dt * energy_out
            reply[n, i, dof] = node_out[i]


@register_jitable(forceinline=True)
def step_nodes(p, models, inputs, lines, n: int, t_cmd) -> None:
    """Stage 1: every node's reply at step ``n`` (given, or computed from its model)."""
    if inputs.given.shape[0] > 0:
        for i in range(p.weights.shape[0]):
            for k in range(p.dof):
                lines.node_forces[n, i, k] = inputs.given[n, i, k]
            if p.width != p.dof:
                for k in range(p.width):
                    lines.node_messages[n, i, k] = inputs.given[n, i, k]
            lines.node_power[i] = 0.0
    elif p.width == p.dof:
        _plain_nodes(p, models, inputs, lines, n, t_cmd)
    else:
        _ported_nodes(p, models, inputs, lines, n, t_cmd)


@register_jitable(forceinline=True)
def release_to_hub(p, inputs, lines, n: int) -> None:
    """Stage 2: the message each backward line holds at step ``n`` (zero before the first)."""
    rows = lines.rows
    for i in range(rows.shape[0]):
        j = inputs.backward[i, n]
        for k in range(p.width):
            if j < 0:
                rows[i, k] = 0.0
            elif p.width != p.dof:
                rows[i, k] = lines.node_messages[j, i, k]
            else:
                rows[i, k] = lines.node_forces[j, i, k]


@register_jitable(forceinline=True)
def keep_outputs(p, s, w, lines, n: int) -> None:
    """What the hub sent at step ``n`` (its forward lines read it back) and where it was."""
    for k in range(p.dof):
        lines.hub_output[n, k] = w.output[k]
        lines.hub_position[n, k] = s.position[k]
    if p.width != p.dof:
        for i in range(s.outgoing.shape[0]):
            for k in range(p.width):
                lines.hub_messages[n, i, k] = s.outgoing[i, k]


@register_jitable(forceinline=True)
def accumulate(p, s, w, lines, totals, n: int) -> float:
    """Stage 4: the statistics of step ``n``; returns ``|y|`` (m/s)."""
    dt, y, held, gain, direction = p.dt, w.output, s.forces, w.gain, w.direction
    felt, exerted, sent = totals.felt, totals.exerted, lines.node_forces
    speed = 0.0
    for k in range(p.dof):
        speed = speed + y[k] * y[k]
    speed = math.sqrt(speed)
    totals.speeds[n] = speed
    if not math.isfinite(speed):
        totals.all_finite[0] = False
    totals.speed_peak[0] = _max_nan(totals.speed_peak[0], speed)
    if speed > 0.01 * totals.speed_peak[0]:
        totals.last_exceed[0] = n
    energy = s.energy[0]
    totals.min_energy[0] = _min_nan(totals.min_energy[0], energy)
    totals.true_min_energy[0] = _min_nan(totals.true_min_energy[0], true_energy(s))
    totals.hub_energy_max[0] = _max_nan(totals.hub_energy_max[0], w.stored_energy[0])
    totals.injected_energy[0] = _max_nan(totals.injected_energy[0], s.operator_work[0])
    if w.braked[0]:
        totals.braked_steps[0] += 1
    for k in range(p.dof):
        felt[k] = 0.0
        exerted[k] = 0.0
    peak = totals.peak_force_modification[0]
    for i in range(gain.shape[0]):
        mod2 = 0.0
        recv2 = 0.0
        power = 0.0
        for k in range(p.dof):
            modified = held[i, k] + gain[i] * direction[k]
            change = modified - held[i, k]
            if math.isfinite(change):
                size = abs(change)
                if not size <= peak:   # np.nanmax: NaN means none yet
                    peak = size
            mod2 = mod2 + change * change
            recv2 = recv2 + held[i, k] * held[i, k]
            power = power + modified * y[k]
            felt[k] = felt[k] + modified
            exerted[k] = exerted[k] + sent[n, i, k]
        totals.sum_sq_modification[i] += mod2
        totals.sum_sq_received[i] += recv2
        channel = totals.channel_energy[i] + dt * (power - lines.node_power[i])
        totals.channel_energy[i] = channel
        totals.channel_energy_min[i] = _min_nan(totals.channel_energy_min[i], channel)
        totals.node_energy_final[i] = totals.node_energy_final[i] + dt * power
        totals.node_energy_min[i] = _min_nan(totals.node_energy_min[i],
                                             totals.node_energy_final[i])
        totals.node_power_peak[i] = _max_nan(totals.node_power_peak[i], abs(power))
    totals.peak_force_modification[0] = peak
    transp2 = 0.0
    exert2 = 0.0
    for k in range(p.dof):
        error = felt[k] - exerted[k]
        transp2 = transp2 + error * error
        exert2 = exert2 + exerted[k] * exerted[k]
    totals.sum_sq_transparency[0] += transp2
    totals.sum_sq_exerted[0] += exert2
    return speed


@register_jitable
def record(p, s, w, traj, n: int) -> None:
    """Stage 5: the trajectories of step ``n``."""
    for k in range(p.dof):
        traj.output[n, k] = w.output[k]
        traj.hub_position[n, k] = s.position[k]
    for i in range(s.forces.shape[0]):
        traj.alpha[n, i] = w.alpha[i]
        traj.dissipated[n, i] = s.dissipated[i]
        for k in range(p.dof):
            traj.forces_received[n, i, k] = s.forces[i, k]
            traj.forces_modified[n, i, k] = s.forces[i, k] + w.gain[i] * w.direction[k]
    traj.energy[n] = s.energy[0]
    traj.energy_uncontrolled[n] = w.energy_uncontrolled[0]
    traj.hub_energy[n] = w.stored_energy[0]
    traj.operator_work[n] = s.operator_work[0]
    traj.braked[n] = w.braked[0]
    traj.true_energy[n] = true_energy(s)


@register_jitable
def step_followers(p, models, inputs, lines, totals, traj, n_done: int) -> None:
    """After the run: every follower stepped from the commands its node read, with the
    synchronization error against the hub's position."""
    dof, record = p.dof, inputs.record
    n_follow = models.follow_a.shape[1]
    ported = p.width != p.dof
    commands, forward, hub_output = lines.node_commands, inputs.forward, lines.hub_output
    hub_position = lines.hub_position
    for i in range(p.weights.shape[0]):
        npf = models.follow_states[i]
        fa, fb, fc = models.follow_a[i], models.follow_b[i], models.follow_c[i]
        dv, dx = models.follow_d[i, 0], models.follow_d[i, 1]
        states, new = np.zeros(n_follow), np.zeros(n_follow)
        sync_total = 0.0
        for k in range(dof):
            states[:] = 0.0
            sync = 0.0
            for n in range(n_done):
                if ported:
                    u = commands[n, i, k]
                else:
                    j = forward[i, n]
                    u = hub_output[j, k] if j >= 0 else 0.0
                acc = 0.0
                for st in range(npf):
                    acc = acc + fc[1, st] * states[st]
                position = acc + dx * u
                lag = hub_position[n, k] - position
                sync = sync + lag * lag
                if record:
                    acc = 0.0
                    for st in range(npf):
                        acc = acc + fc[0, st] * states[st]
                    traj.follower_velocity[n, i, k] = acc + dv * u
                    traj.follower_position[n, i, k] = position
                for r in range(npf):
                    acc = 0.0
                    for st in range(npf):
                        acc = acc + fa[r, st] * states[st]
                    new[r] = acc + fb[r] * u
                for r in range(npf):
                    states[r] = new[r]
            # Σ_k Σ_n (x − x_i)²: for several DOF in another order than the reference's
            # Σ_n Σ_k (round-off apart)
            sync_total = sync_total + sync
        totals.sum_sq_sync[i] = sync_total


@register_jitable
def finish(p, s, totals, n_done: int) -> None:
    """The run's final figures (the definitions of ``summary.stats_from_result``)."""
    totals.steps[0] = n_done
    totals.final_energy[0] = s.energy[0]
    if n_done == 0:
        totals.true_min_energy[0] = 0.0
        return
    start = int(0.9 * n_done)
    tail_max = -np.inf
    for n in range(start, n_done):
        tail_max = _max_nan(tail_max, totals.speeds[n])
    totals.speed_final[0] = tail_max if start < n_done else 0.0
    last = totals.last_exceed[0]
    if not totals.all_finite[0]:
        settling = math.nan
    elif totals.speed_peak[0] == 0.0:
        settling = 0.0
    elif last == n_done - 1:
        settling = math.nan
    else:
        settling = (last + 1) * p.dt
    totals.settling_time[0] = settling


@register_jitable(forceinline=True)
def step_hub(p, s, w, run, links, n, device, device_state, port, sample) -> None:
    """Stage 3: the hub step — the core's own, with the device simulated inside, or at the
    device port with the device ticking at its own rate (:mod:`tcopc_ros.core.device`)."""
    if not p.device_port:
        hub_step(p, s, w, run.operator_force[n], links.rows)
        return
    advance_port(device, device_state, port, n, sample)
    port_step(p, s, w, sample, links.rows)
    for k in range(p.dof):
        port.commands[n, k] = s.command[k]
    port_truth(s, w, device, device_state)


@njit(cache=True, nogil=True, error_model="numpy")
def network_loop(params, models, inputs, device, device_state, port):
    """Step one network for ``len(inputs.operator_force)`` steps (or until it diverges).

    Parameters
    ----------
    params : HubParams
    models : NodeModels
    inputs : RunInputs
    device, device_state, port : DeviceParams, DeviceState, PortRun
        With ``params.device_port``: the device at the hub's port (otherwise unused).

    Returns
    -------
    totals : tuple
        The fields of :class:`Totals` (``steps``: the number of steps run).
    trajectories : tuple
        The fields of :class:`Trajectories`, valid up to ``totals.steps`` (length 0 unless
        ``inputs.record``).
    node_forces : ndarray, shape (N, M, dof)
        The force each node sent per step, N.
    hub : tuple
        The fields of the hub's final :class:`~tcopc_ros.core.step.records.HubState`.
    """
    total, m, dof = inputs.operator_force.shape[0], params.weights.shape[0], params.dof
    state, work, sample = new_state(params), new_work(params), new_port_sample(params)
    lines = new_lines(params, models, inputs)
    totals = new_totals(m, dof, total)
    traj = new_trajectories(m, dof, total if inputs.record else 0)
    held = (hold(params), hold(state), hold(work), hold(models), hold(inputs), hold(lines),
            hold(totals), hold(traj))
    p, s, w, nodes, run, links, sums, out = (ref(held[0]), ref(held[1]), ref(held[2]),
                                             ref(held[3]), ref(held[4]), ref(held[5]),
                                             ref(held[6]), ref(held[7]))
    held_port = (hold(device), hold(device_state), hold(port), hold(sample))
    dev, dev_s, prt, smp = (ref(held_port[0]), ref(held_port[1]), ref(held_port[2]),
                            ref(held_port[3]))
    n_done = total
    for n in range(total):
        step_nodes(p, nodes, run, links, n, out.node_command)
        release_to_hub(p, run, links, n)
        step_hub(p, s, w, run, links, n, dev, dev_s, prt, smp)
        keep_outputs(p, s, w, links, n)
        speed = accumulate(p, s, w, links, sums, n)
        if inputs.record:
            record(p, s, w, out, n)
        # divergence: the run is cut at the first bad step (that step included)
        if not (speed <= inputs.speed_limit) or not math.isfinite(state.energy[0]) or \
                not math.isfinite(work.stored_energy[0]):
            totals.diverged[0] = True
            n_done = n + 1
            break
    step_followers(p, nodes, run, links, sums, out, n_done)
    finish(p, s, sums, n_done)
    keep_alive((held, held_port))    # the references above point into the holders
    return as_tuple(totals), as_tuple(traj), lines.node_forces, as_tuple(state)
