"""The compiled offline loop: nodes, delay lines, hub, observer, controller and metrics.

One function, :func:`network_loop`, steps a whole network for a run (numba,
``nopython``, cached on disk, no GIL). Each step ``n`` does what the reference
engine (:func:`~tcopc_ros.sim.simulator.simulate`) does with the core objects:

1. every node reads the hub output its forward line holds (``fwd[i, n]``), steps
   the force part of its discrete model (:class:`~tcopc_ros.core.remote.RemoteNode`'s
   matrices restricted to the states that reach the force) and sends its force;
2. the hub reads the force each backward line holds (``bwd[i, n]``) and runs one
   step of :meth:`HubCore.step_raw <tcopc_ros.core.hub_core.HubCore.step_raw>`:
   the same operations in the same order, the damping solves being the very
   functions of :mod:`tcopc_ros.core.damping` and :mod:`tcopc_ros.core.weights`,
   compiled (:func:`_register_core`);
3. the figures of merit of :class:`~tcopc_ros.sim.summary.RunStats` are
   accumulated, and, when asked, the trajectories recorded.

The followers' own states (velocity loop, position) do not feed back; they are
stepped after the run from the commands each node read (4.), which keeps the
per-step loop short. Every sum runs in the order of the reference engine's.

Controllers and node models added to the project are added here (and to the
reference engine, which checks this one).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

from ...core import damping, ports, robust, sensing, weights
from . import cache  # noqa: F401  (sets numba's cache folder before any jit)

__all__ = ["KIND_NONE", "KIND_TCOPC", "KIND_TDPA", "KIND_TDPN", "KIND_WAVE", "network_loop",
           "hub_sequence", "STAT_NAMES", "NODE_STAT_NAMES"]

#: Controller kinds as the kernel numbers them.
KIND_NONE, KIND_TCOPC, KIND_TDPA, KIND_TDPN, KIND_WAVE = 0, 1, 2, 3, 4

#: Entries of the kernel's scalar statistics vector, in order.
STAT_NAMES = ("steps", "diverged", "min_energy", "final_energy", "hub_energy_max",
              "injected_energy", "speed_peak", "speed_final", "settling_time",
              "peak_force_modification", "braked_steps", "sum_sq_transparency",
              "sum_sq_exerted", "rejected_forces", "rejected_operator", "true_min_energy",
              "saturated_steps", "tank_vented")
#: Rows of the kernel's per-node statistics matrix, in order.
NODE_STAT_NAMES = ("dissipated", "sum_sq_modification", "sum_sq_received", "sum_sq_sync",
                   "node_energy_final", "node_energy_min", "node_power_peak",
                   "channel_energy_min")


def _register_core() -> None:
    """Make the core's scalar solves callable from compiled code (same source, compiled).

    ``register_jitable`` leaves each function as it is for Python callers and teaches
    numba to compile it where the kernel calls it. ``error_model="numpy"``: a division by
    zero gives IEEE inf/NaN instead of a check and an exception (the core's divisions are
    guarded; the checks cost ~20 % of a run).
    """
    for fn in (damping.energy_after, damping.solve_exact_total_damping,
               damping._best_effort_damping, damping.solve_explicit_total_damping,
               damping.solve_link_damping_exact, damping.link_needs, damping.link_feasible,
               damping.link_scale_exact, damping._bisect_link_scale, damping._total,
               weights.water_fill, weights.split_bounded, weights.active_set_split,
               weights._vertex_multiplier, weights._free_indices, weights._sub_matrix,
               weights._eqp_step, weights._polish, ports.tdpn_node_scale,
               ports.energy_limited_scale, damping.force_bound_total, damping.force_bound_link,
               damping.force_limited_links, damping.reserve_target,
               damping.solve_reserve_damping, robust.robust_energy_rate,
               robust.solve_robust_damping, robust.robust_hold_force, damping.as_hold,
               sensing.measure):
        register_jitable(error_model="numpy")(fn)


_register_core()

_BRAKE = damping.BRAKE
_solve_exact = damping.solve_exact_total_damping
_solve_explicit = damping.solve_explicit_total_damping
_solve_links = damping.solve_link_damping_exact
_force_total = damping.force_bound_total
_force_link = damping.force_bound_link
_force_links = damping.force_limited_links
_reserve_target = damping.reserve_target
_solve_reserve = damping.solve_reserve_damping
_solve_robust = robust.solve_robust_damping
_robust_hold = robust.robust_hold_force
_MARGIN = damping.FORCE_MARGIN
_measure = sensing.measure
_split_bounded = weights.split_bounded
_tdpn_scale = ports.tdpn_node_scale
_wave_scale = ports.energy_limited_scale


@register_jitable
def _min_nan(current: float, value: float) -> float:
    """``np.minimum``'s running minimum: NaN, once seen, stays."""
    if current != current or value != value:
        return math.nan
    return value if value < current else current


@register_jitable
def _max_nan(current: float, value: float) -> float:
    """``np.maximum``'s running maximum: NaN, once seen, stays."""
    if current != current or value != value:
        return math.nan
    return value if value > current else current


@register_jitable
def _split(alpha, c, w, alpha_max, total_max, diagonal, q, redistribute, clip) -> None:
    """α for the total damping ``c``: the bounded Q-optimal split (redistribute), else
    ``c·w``, each link clipped at its bound with ``clip`` (HubCore's explicit path)."""
    if redistribute:
        split = _split_bounded(c, w, alpha_max, total_max, diagonal, q)
        for i in range(alpha.shape[0]):
            alpha[i] = split[i]
    elif clip:
        for i in range(alpha.shape[0]):
            alpha[i] = min(c * w[i], alpha_max[i])
    else:
        for i in range(alpha.shape[0]):
            alpha[i] = c * w[i]


@register_jitable
def _advance(force_x, force_a, force_b, force_new, i, kd, nf, u) -> None:
    """Node ``i``'s force part, DOF ``kd``: ``x ← A·x + B·u`` (the states that reach the force)."""
    for r in range(nf):
        acc = 0.0
        for st in range(nf):
            acc = acc + force_a[i, r, st] * force_x[i, kd, st]
        force_new[r] = acc + force_b[i, r] * u
    for r in range(nf):
        force_x[i, kd, r] = force_new[r]


@register_jitable
def _dot(a, b) -> float:
    """``sum(map(mul, a, b))``: from 0, left to right."""
    out = 0.0
    for k in range(a.shape[0]):
        out = out + a[k] * b[k]
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def network_loop(dt, hub_params, flags, link_params, q, f_op, fwd, bwd, force_n, force_a,
                 force_b, force_c, force_d, follow_n, follow_a, follow_b, follow_c, follow_d,
                 dof, speed_limit, record, forces_given, sense_noise):
    """Step one network for ``len(f_op)`` steps (or until it diverges).

    Parameters
    ----------
    dt : float
        Step ΔT, s.
    hub_params : ndarray, shape (24,)
        ``d`` (m/(N·s)), ``m/ΔT`` (kg/s), ``k`` (N/m), ``m`` (kg), ``ξ`` (N·s/m), the
        total damping cap ``c_max`` and the redistribute cap ``Σα_max`` (N·s/m), the
        tdpn reserve ``E_0`` (J), tcopc's energy reserve ``E_r`` (J) and its rebuild
        power ``ρ`` (W); then the simulated hub's ``d``, ``m/ΔT``, ``k``, ``m`` and ``ξ``
        (``hub.model_error``: the first five are the model the controller believes); then
        the robust solve's error box (:func:`~tcopc_ros.core.robust.error_box`, row by row)
        and the velocity measurement's resolution (m/s, 0: none); then the energy tank's
        capacity ``E_max`` (J, ``inf``: none; tdpa's link ``i``: ``w_i·E_max``) and the
        largest force the device renders (``hub.force_max``, N, ``inf``: none).
    flags : ndarray of int64, shape (8,)
        Controller kind (``KIND_*``), exact solver (1) or explicit (0), bound policy
        redistribute (1) or carry (0), Q diagonal (1), tdpa's hub index shared (1), the
        simulated hub differs from the believed one (1), tcopc's robust solve (1), the
        velocity is measured with noise or to a resolution (1).
    link_params : ndarray, shape (6, M)
        Rows: weights ``w``, bounds ``α_max`` (N·s/m), shares and α of a held hub,
        wave impedances ``b`` (N·s/m), damping force limits ``force_max`` (N).
    q : ndarray, shape (M, M)
        Q (C-contiguous).
    f_op : ndarray, shape (N,)
        Operator force per step (every DOF), N.
    fwd, bwd : ndarray of int64, shape (M, N)
        Held sample index of every forward / backward line per step (−1: none yet).
    force_n, force_a, force_b, force_c, force_d : ndarray
        Every node's force part: the states that reach the force output (their
        count ``(M,)``; ``a`` ``(M, F, F)``, ``b`` ``(M, F)``, ``c`` ``(M, F)``, ``d``
        ``(M,)`` of the node's discrete model restricted to them, zero-padded).
    follow_n, follow_a, follow_b, follow_c, follow_d : ndarray
        The follower part likewise (the states that reach the follower's velocity
        and position; ``c`` ``(M, 2, P)`` and ``d`` ``(M, 2)`` for the two outputs).
        It does not feed back: it is stepped after the run, from the commands the
        node read.
    dof : int
    speed_limit : float
        Divergence when ``|y|`` exceeds it (or a signal is not finite), m/s.
    record : bool
        Record the trajectories (else the returned trajectory arrays are empty).
    forces_given : ndarray, shape (N, M, width) or (0, M, width)
        The nodes' messages (forces; for tdpn/wave with the energy element, width
        dof + 1), given instead of computed from the node models (the parity tests
        drive the hub with random signals this way); empty: computed.
    sense_noise : ndarray, shape (N, dof) or (0, dof)
        The velocity measurement's noise per step, m/s (:mod:`tcopc_ros.core.sensing`;
        used when ``flags[7]``).

    Returns
    -------
    stats : ndarray, shape (len(STAT_NAMES),)
    node_stats : ndarray, shape (len(NODE_STAT_NAMES), M)
    position : ndarray, shape (dof,)
        Final hub position, m.
    trajectories : tuple of ndarray
        ``y, x, v, received, modified, alpha, energy, energy_uncontrolled,
        hub_energy, operator_work, dissipated, follower_v, follower_x, braked,
        sent, command, true_energy`` (first axis: step; length 0 unless ``record``).

    For ``KIND_TDPN`` and ``KIND_WAVE`` the links carry messages of ``dof + 1`` values
    (the signal and an energy element) and every node runs its end of the channel
    (:mod:`tcopc_ros.core.ports`, the same functions compiled) between the message it
    reads and the force it computes; the hub runs the other end
    (:class:`~tcopc_ros.core.hub_core.HubCore`'s ``_decode``/``_encode``).
    """
    total = f_op.shape[0]
    m = fwd.shape[0]
    # the believed mass (hub_params[3]) is not needed: the stored energy is the device's
    d, m_over_dt, k_hub, _mass, xi, c_max, total_max = (
        hub_params[0], hub_params[1], hub_params[2], hub_params[3], hub_params[4],
        hub_params[5], hub_params[6])
    reserve = hub_params[7]
    energy_reserve, reserve_power = hub_params[8], hub_params[9]
    # hub.model_error: the hub that moves (HubCore's device)
    d_dev, m_over_dt_dev, k_dev, mass_dev, xi_dev = (
        hub_params[10], hub_params[11], hub_params[12], hub_params[13], hub_params[14])
    sensed = flags[7] == 1
    resolution = hub_params[21]
    tank = hub_params[22]
    tanked = tank < np.inf
    render_max = hub_params[23]
    asked = np.zeros(dof)       # the force the nodes and the controller ask of the device
    render_scale = 1.0          # hub.force_max: the device renders render_scale·asked
    observer_vented = 0.0       # tcopc's tank: what the observed energy lost (true energy)
    tank_vented = 0.0           # HubCore.tank_vented
    saturated_steps = 0         # HubCore.saturated_steps
    # HubCore's device apart from the controller's knowledge: a model error or a sensor
    device_apart = flags[5] == 1 or sensed or render_max < np.inf
    v_dev = np.zeros(dof)           # the device's true velocity (v: the controller's)
    measured = np.zeros(dof)
    true_y = np.zeros(dof)
    robust_solve = flags[6] == 1
    box = hub_params[15:21].copy().reshape(3, 2)
    drive = np.zeros(dof)
    op_vec = np.zeros(dof)          # the operator's force on every DOF
    hold_force = np.zeros(dof)      # the robust hold's total force on the hub
    hold_dir = np.zeros(dof)        # and the controller's part of it per unit share
    hold_gain = 1.0
    index_gap = 0.0
    true_min = np.inf
    kind, exact, redistribute, diagonal = flags[0], flags[1] == 1, flags[2] == 1, flags[3] == 1
    share_xi = flags[4] == 1
    w, alpha_max, brake_gain, brake_alpha = (link_params[0], link_params[1], link_params[2],
                                             link_params[3])
    wave_b = link_params[4]
    force_max = link_params[5]
    force_limited = False
    for i in range(m):
        if force_max[i] < np.inf:
            force_limited = True
    link_bounds = np.empty(m)
    link_hold = np.empty(m)     # tdpa/tdpn: the α a held hub reports per link
    given = forces_given.shape[0] > 0
    tdpn = kind == KIND_TDPN
    wave = kind == KIND_WAVE
    ported = tdpn or wave
    # a held hub: the links' shares of the holding force and the α reported
    if redistribute:
        hold_shares, hold_alpha = brake_gain, brake_alpha
    else:
        hold_shares, hold_alpha = w, np.full(m, np.inf)
    rec = total if record else 0

    # what the hub sent (y per step) and what every node sent (force per step); these and
    # the trajectories are written at every step before they are read (np.empty: no memset)
    ys = np.empty((total, dof))
    xs = np.empty((total, dof))      # the hub's position per step (the sync error)
    sent = np.empty((total, m, dof))
    # the ported kinds' messages (hub → node per link, node → hub) and the nodes' commands
    n_msg = total if ported else 0
    out_msg = np.empty((n_msg, m, dof + 1))
    back_msg = np.empty((n_msg, m, dof + 1))
    cmd = np.empty((n_msg, m, dof))
    t_cmd = np.empty((rec, m, dof))
    # trajectories
    t_y = np.empty((rec, dof))
    t_x = np.empty((rec, dof))
    t_v = np.empty((rec, dof))
    t_recv = np.empty((rec, m, dof))
    t_mod = np.empty((rec, m, dof))
    t_alpha = np.empty((rec, m))
    t_e = np.empty(rec)
    t_eu = np.empty(rec)
    t_he = np.empty(rec)
    t_w = np.empty(rec)
    t_diss = np.empty((rec, m))
    t_fv = np.empty((rec, m, dof))
    t_fx = np.empty((rec, m, dof))
    t_brake = np.empty(rec, dtype=np.bool_)
    t_te = np.empty(rec)

    # state
    x = np.zeros(dof)
    v = np.zeros(dof)
    energy = 0.0
    operator_work = 0.0
    rejected_forces = 0
    rejected_operator = 0
    link_energy = np.zeros(m)
    dissipated = np.zeros(m)
    held = np.zeros((m, dof))
    f_row = np.zeros(dof)
    f_sum, free, new_v = np.zeros(dof), np.zeros(dof), np.zeros(dof)
    link_e, link_g, tdpa_shares = np.zeros(m), np.zeros(m), np.zeros(m)
    force_x = np.zeros((m, dof, force_a.shape[1]))
    force_new = np.zeros(force_a.shape[1])
    y = np.zeros(dof)
    direction = np.zeros(dof)
    gain = np.zeros(m)
    alpha = np.zeros(m)
    zero_m = np.zeros(m)
    # the channel ends (tdpn: energy in / out at each port; wave: the energy each
    # reconstruction has output and each sender's cumulative wave energy)
    node_in, node_out, hub_in, hub_out = np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m)
    wave_root = np.sqrt(2.0 * wave_b)
    wave_den = wave_b + force_d
    held_msg = np.zeros((m, dof + 1))
    msg_row = np.zeros(dof + 1)
    recv_msg = np.zeros(dof + 1)
    free_force = np.zeros(dof)
    node_u = np.zeros(dof)
    node_wave = np.zeros(dof)
    wave_used = np.zeros((m, dof))
    node_power = np.zeros(m)
    channel = np.zeros(m)
    channel_min = np.full(m, np.inf)

    # statistics
    speeds = np.empty(total)
    min_energy = np.inf
    hub_energy_max = -np.inf
    injected = -np.inf
    speed_peak = -np.inf
    last_exceed = -1
    all_finite = True
    peak_mod = math.nan
    braked_steps = 0
    sq_transp = 0.0
    sq_exerted = 0.0
    sq_mod = np.zeros(m)
    sq_recv = np.zeros(m)
    node_energy = np.zeros(m)
    node_energy_min = np.full(m, np.inf)
    node_power_peak = np.full(m, -np.inf)
    felt = np.zeros(dof)
    exerted = np.zeros(dof)

    diverged = False
    n_done = total
    for n in range(total):
        # 1. the nodes: read the held command, step the force part, send the force
        if given:
            for i in range(m):
                for kd in range(dof):
                    sent[n, i, kd] = forces_given[n, i, kd]
                if ported:
                    for kd in range(dof + 1):
                        back_msg[n, i, kd] = forces_given[n, i, kd]
                node_power[i] = 0.0
        elif not ported:
            for i in range(m):
                j = fwd[i, n]
                nf = force_n[i]
                power = 0.0
                for kd in range(dof):
                    u = ys[j, kd] if j >= 0 else 0.0
                    acc = 0.0
                    for st in range(nf):
                        acc = acc + force_c[i, st] * force_x[i, kd, st]
                    sent[n, i, kd] = acc + force_d[i] * u
                    power = power + sent[n, i, kd] * u
                    if record:
                        t_cmd[n, i, kd] = u
                    _advance(force_x, force_a, force_b, force_new, i, kd, nf, u)
                node_power[i] = power
        else:
            # the node ends of the tdpn / wave channels (core.ports, compiled)
            for i in range(m):
                j = fwd[i, n]
                nf = force_n[i]
                for kd in range(dof):
                    acc = 0.0
                    for st in range(nf):
                        acc = acc + force_c[i, st] * force_x[i, kd, st]
                    free_force[kd] = acc
                for kd in range(dof + 1):
                    recv_msg[kd] = out_msg[j, i, kd] if j >= 0 else 0.0
                if tdpn:
                    p1 = 0.0
                    p2 = 0.0
                    for kd in range(dof):
                        p1 = p1 + free_force[kd] * recv_msg[kd]
                        p2 = p2 + recv_msg[kd] * recv_msg[kd]
                    lam = _tdpn_scale(p1, force_d[i] * p2,
                                      ((recv_msg[dof] + reserve) - node_out[i]) / dt)
                    for kd in range(dof):
                        node_u[kd] = lam * recv_msg[kd]
                else:
                    demand = 0.0
                    for kd in range(dof):
                        demand = demand + recv_msg[kd] * recv_msg[kd]
                    demand = 0.5 * dt * demand
                    scale = _wave_scale(recv_msg[dof], node_in[i], demand)
                    node_in[i] += scale * scale * demand
                    for kd in range(dof):
                        node_wave[kd] = scale * recv_msg[kd]
                        node_u[kd] = (wave_root[i] * node_wave[kd] - free_force[kd]) / wave_den[i]
                power = 0.0
                for kd in range(dof):
                    u = node_u[kd]
                    sent[n, i, kd] = free_force[kd] + force_d[i] * u
                    power = power + sent[n, i, kd] * u
                    cmd[n, i, kd] = u
                    if record:
                        t_cmd[n, i, kd] = u
                    _advance(force_x, force_a, force_b, force_new, i, kd, nf, u)
                node_power[i] = power
                if tdpn:
                    if power > 0.0:
                        node_out[i] += dt * power
                    else:
                        node_in[i] -= dt * power
                    for kd in range(dof):
                        back_msg[n, i, kd] = sent[n, i, kd]
                    back_msg[n, i, dof] = node_in[i]
                elif wave:
                    energy_out = 0.0
                    for kd in range(dof):
                        back_msg[n, i, kd] = wave_root[i] * node_u[kd] - node_wave[kd]
                        energy_out = energy_out + back_msg[n, i, kd] * back_msg[n, i, kd]
                    node_out[i] += 0.5 * dt * energy_out
                    back_msg[n, i, dof] = node_out[i]

        # 2. the hub: the force each backward line holds, then HubCore.step_raw's general
        #    path (the same operations in the same order)
        fo = f_op[n]
        fo_sum = 0.0
        for _ in range(dof):
            fo_sum = fo_sum + fo
        if not math.isfinite(fo_sum):
            rejected_operator += 1
            fo = 0.0
        if not ported:
            for i in range(m):
                j = bwd[i, n]
                row_sum = 0.0
                for kd in range(dof):
                    f_row[kd] = sent[j, i, kd] if j >= 0 else 0.0
                    row_sum = row_sum + f_row[kd]
                if math.isfinite(row_sum):
                    for kd in range(dof):
                        held[i, kd] = f_row[kd]
                else:
                    rejected_forces += 1
        else:
            for i in range(m):
                j = bwd[i, n]
                row_sum = 0.0
                for kd in range(dof + 1):
                    msg_row[kd] = back_msg[j, i, kd] if j >= 0 else 0.0
                    row_sum = row_sum + msg_row[kd]
                if math.isfinite(row_sum):
                    for kd in range(dof + 1):
                        held_msg[i, kd] = msg_row[kd]
                else:
                    rejected_forces += 1
                if tdpn:
                    for kd in range(dof):
                        held[i, kd] = held_msg[i, kd]
                else:   # the returned wave, energy-limited, as the force -sqrt(2b)·v
                    demand = 0.0
                    for kd in range(dof):
                        demand = demand + held_msg[i, kd] * held_msg[i, kd]
                    demand = 0.5 * dt * demand
                    scale = _wave_scale(held_msg[i, dof], hub_out[i], demand)
                    hub_out[i] += scale * scale * demand
                    dissipated[i] += (1.0 - scale * scale) * demand
                    for kd in range(dof):
                        wave_used[i, kd] = scale * held_msg[i, kd]
                        held[i, kd] = -wave_root[i] * wave_used[i, kd]
        for kd in range(dof):
            col = 0.0
            for i in range(m):
                col = col + held[i, kd]
            f_sum[kd] = col
            free[kd] = d * (m_over_dt * v[kd] - k_hub * x[kd] + fo - f_sum[kd])

        braked = False
        robust_held = False
        if exact:
            if kind == KIND_NONE:
                for i in range(m):
                    alpha[i] = 0.0
                    gain[i] = 0.0
                for kd in range(dof):
                    y[kd] = free[kd]
                    direction[kd] = free[kd]
            else:
                p2 = _dot(free, free)
                if kind == KIND_TCOPC:
                    c_step = c_max
                    if force_limited:
                        c_step = _force_total(c_max, math.sqrt(p2), d, w, force_max)
                    if energy_reserve <= 0.0:
                        c = _solve_exact(energy / dt, p2, _dot(f_sum, free), d, xi, c_step)
                    else:
                        target = _reserve_target(energy, energy_reserve, reserve_power, dt) / dt
                        c = _solve_reserve(energy / dt, p2, _dot(f_sum, free), d, xi, c_step,
                                           target)
                    if robust_solve:
                        for kd in range(dof):
                            drive[kd] = fo - f_sum[kd]
                        c, passed = _solve_robust(energy / dt, c, v, x, drive, f_sum, free, d,
                                                  box, dt, xi, c_step)
                        if (not passed or c == _BRAKE) and c_max == np.inf:
                            # HubCore._robust_hold: where its force fits controller.force_max
                            for kd in range(dof):
                                op_vec[kd] = fo
                            _robust_hold(v, x, op_vec, box, hold_force)
                            hold_gain = 0.0
                            for i in range(m):
                                hold_gain = hold_gain + hold_shares[i]
                            for kd in range(dof):
                                hold_dir[kd] = (hold_force[kd] - f_sum[kd]) / hold_gain
                            fits = True
                            if force_limited:
                                size = math.sqrt(_dot(hold_dir, hold_dir))
                                for i in range(m):
                                    if hold_shares[i] * size > force_max[i] * (1.0 - _MARGIN):
                                        fits = False
                            if fits:
                                robust_held = True
                                c = _BRAKE
                    if c != _BRAKE:     # c ≤ c_max already: the carry split fits the bounds
                        _split(alpha, c, w, alpha_max, total_max, diagonal, q, redistribute,
                               False)
                elif wave:      # the fixed wave damping b_i of every link
                    c = 0.0
                    for i in range(m):
                        c = c + wave_b[i]
                    for i in range(m):
                        alpha[i] = wave_b[i]
                else:   # KIND_TDPA / KIND_TDPN: every link keeps its own observer >= 0
                    for i in range(m):
                        if tdpn:
                            link_e[i] = ((held_msg[i, dof] + reserve) - hub_out[i]) / dt
                        else:
                            link_e[i] = link_energy[i] / dt
                        acc = 0.0
                        for kd in range(dof):
                            acc = acc + held[i, kd] * free[kd]
                        link_g[i] = acc
                    if force_limited:
                        p_norm = math.sqrt(p2)
                        for i in range(m):
                            link_bounds[i] = _force_link(alpha_max[i], p_norm, d, force_max[i])
                    else:
                        for i in range(m):
                            link_bounds[i] = alpha_max[i]
                    link_alphas, c = _solve_links(link_e, link_g, p2, d, link_bounds)
                    link_alphas, c, hold_split = _force_links(link_alphas, c, link_bounds)
                    for i in range(m):
                        link_hold[i] = link_alphas[i]
                        if c != 0.0 and c != _BRAKE:
                            tdpa_shares[i] = link_alphas[i] / c
                        else:
                            tdpa_shares[i] = hold_split[i]
                    if c != _BRAKE:
                        for i in range(m):
                            alpha[i] = c * tdpa_shares[i]
                if c == _BRAKE:
                    # infinite damping holds the hub; the damping force is p_F/d, shared
                    braked = True
                    for i in range(m):
                        if kind == KIND_TDPA or tdpn:
                            alpha[i] = link_hold[i]
                            gain[i] = tdpa_shares[i]
                        else:
                            alpha[i] = hold_alpha[i]
                            gain[i] = hold_shares[i]
                    if robust_held:     # HubCore._robust_hold: the hold robust to the model
                        for kd in range(dof):
                            direction[kd] = hold_dir[kd]
                            y[kd] = free[kd] - d * hold_gain * direction[kd]
                    else:
                        for kd in range(dof):
                            y[kd] = 0.0
                            direction[kd] = free[kd] / d
                else:
                    scale = 1.0 / (1.0 + d * c)
                    for kd in range(dof):
                        y[kd] = free[kd] * scale
                        direction[kd] = y[kd]
                    for i in range(m):
                        gain[i] = alpha[i]
        else:   # explicit: the paper's rule on the measured output (the previous velocity)
            for kd in range(dof):
                y[kd] = v[kd]
                direction[kd] = v[kd]
            y2_prev = _dot(y, y)
            if kind == KIND_NONE:
                for i in range(m):
                    alpha[i] = 0.0
            elif kind == KIND_TCOPC:
                e_obs = energy / dt + xi * y2_prev + _dot(f_sum, y)
                c = _solve_explicit(e_obs, y2_prev, np.inf)
                _split(alpha, c, w, alpha_max, total_max, diagonal, q, redistribute, True)
            elif wave:
                for i in range(m):
                    alpha[i] = wave_b[i]
            else:
                for i in range(m):
                    acc = 0.0
                    for kd in range(dof):
                        acc = acc + held[i, kd] * y[kd]
                    budget = ((held_msg[i, dof] + reserve) - hub_out[i]) / dt if tdpn else \
                        link_energy[i] / dt
                    alpha[i] = min(_solve_explicit(budget + acc, y2_prev, np.inf),
                                   alpha_max[i])
            for i in range(m):
                gain[i] = alpha[i]
        if device_apart:
            # the device's own response to the commanded damping force Σgain·direction
            total_gain = 0.0
            for i in range(m):
                total_gain = total_gain + gain[i]
            for kd in range(dof):
                asked[kd] = f_sum[kd] + total_gain * direction[kd]
            render_scale = 1.0      # HubCore._render_scale
            if render_max < np.inf:
                size = math.sqrt(_dot(asked, asked))
                if size > render_max:
                    render_scale = render_max / size
            for kd in range(dof):
                if render_scale < 1.0:
                    new_v[kd] = d_dev * (m_over_dt_dev * v_dev[kd] - k_dev * x[kd] + fo
                                         - render_scale * asked[kd])
                else:   # HubCore: the same with the force as asked
                    new_v[kd] = d_dev * (m_over_dt_dev * v_dev[kd] - k_dev * x[kd] + fo
                                         - f_sum[kd]) - d_dev * total_gain * direction[kd]
                measured[kd] = _measure(new_v[kd], sense_noise[n, kd], resolution) if sensed \
                    else new_v[kd]
                true_y[kd] = new_v[kd] if exact else v_dev[kd]
                if exact:
                    y[kd] = measured[kd]
            mismatch = 0.0
            for kd in range(dof):
                mismatch = mismatch + render_scale * asked[kd] * (true_y[kd] - y[kd])
            index_gap += dt * (xi_dev * _dot(true_y, true_y) - xi * _dot(y, y) + mismatch)

        y2 = _dot(y, y)
        energy_unc = energy + dt * (xi * y2 + _dot(f_sum, y))
        dir_y = _dot(direction, y)
        credit = xi * y2 if share_xi else 0.0
        dissipated_power = 0.0
        for i in range(m):
            dp = gain[i] * dir_y
            if not wave:    # wave: b·y is the wave transform, not a dissipation
                dissipated[i] += dt * dp
            power = 0.0
            if kind == KIND_TDPA or tdpn:
                acc = 0.0
                for kd in range(dof):
                    acc = acc + held[i, kd] * y[kd]
                power = acc + dp
                if render_scale < 1.0:      # hub.force_max: the link's rendered share
                    power = render_scale * power
            if kind == KIND_TDPA:
                link_energy[i] += dt * (power + w[i] * credit)
            elif tdpn:      # the hub port's energy in / out of channel i
                if power > 0.0:
                    hub_in[i] += dt * power
                else:
                    hub_out[i] -= dt * power
            dissipated_power += dp
        energy = energy_unc + dt * dissipated_power
        if render_scale < 1.0:      # the force the device did not render (device_apart)
            shortfall = _dot(asked, y)
            energy += dt * (render_scale - 1.0) * shortfall
            saturated_steps += 1
        if tanked:      # HubCore._vent
            if kind == KIND_TDPA:
                for i in range(m):
                    if link_energy[i] > w[i] * tank:
                        tank_vented += link_energy[i] - w[i] * tank
                        link_energy[i] = w[i] * tank
            elif energy > tank:
                tank_vented += energy - tank
                observer_vented += energy - tank
                energy = tank
        if tdpn:
            for i in range(m):
                for kd in range(dof):
                    out_msg[n, i, kd] = y[kd]
                out_msg[n, i, dof] = hub_in[i]
        elif wave:
            for i in range(m):
                energy_out = 0.0
                for kd in range(dof):
                    out_msg[n, i, kd] = wave_root[i] * y[kd] - wave_used[i, kd]
                    energy_out = energy_out + out_msg[n, i, kd] * out_msg[n, i, kd]
                hub_in[i] = hub_in[i] + 0.5 * dt * energy_out
                out_msg[n, i, dof] = hub_in[i]
        if not device_apart:        # (else new_v is the device's response, above)
            if exact:
                for kd in range(dof):
                    new_v[kd] = y[kd]
            else:
                total_gain = 0.0
                for i in range(m):
                    total_gain = total_gain + gain[i]
                for kd in range(dof):
                    new_v[kd] = free[kd] - d * total_gain * direction[kd]
        work = 0.0
        for kd in range(dof):
            work = work + fo * new_v[kd]
        operator_work += dt * work
        for kd in range(dof):
            x[kd] = x[kd] + dt * new_v[kd]
            v_dev[kd] = new_v[kd]
            v[kd] = measured[kd] if device_apart else new_v[kd]
        v2 = 0.0
        x2 = 0.0
        for kd in range(dof):
            v2 = v2 + v_dev[kd] * v_dev[kd]
        for kd in range(dof):
            x2 = x2 + x[kd] * x[kd]
        hub_energy = 0.5 * mass_dev * v2 + 0.5 * k_dev * x2
        for kd in range(dof):
            ys[n, kd] = y[kd]
            xs[n, kd] = x[kd]

        # 3. statistics (the definitions of summary.stats_from_result) and trajectories
        speed = math.sqrt(y2)
        speeds[n] = speed
        if not math.isfinite(speed):
            all_finite = False
        speed_peak = _max_nan(speed_peak, speed)
        if speed > 0.01 * speed_peak:
            last_exceed = n
        min_energy = _min_nan(min_energy, energy)
        true_min = _min_nan(true_min, energy + index_gap + observer_vented)
        hub_energy_max = _max_nan(hub_energy_max, hub_energy)
        injected = _max_nan(injected, operator_work)
        if braked:
            braked_steps += 1
        for kd in range(dof):
            felt[kd] = 0.0
            exerted[kd] = 0.0
        for i in range(m):
            mod2 = 0.0
            recv2 = 0.0
            power = 0.0
            for kd in range(dof):
                modified = held[i, kd] + gain[i] * direction[kd]
                change = modified - held[i, kd]
                if math.isfinite(change):
                    size = abs(change)
                    if not size <= peak_mod:   # np.nanmax: NaN means none yet
                        peak_mod = size
                mod2 = mod2 + change * change
                recv2 = recv2 + held[i, kd] * held[i, kd]
                power = power + modified * y[kd]
                felt[kd] = felt[kd] + modified
                exerted[kd] = exerted[kd] + sent[n, i, kd]
                if record:
                    t_recv[n, i, kd] = held[i, kd]
                    t_mod[n, i, kd] = modified
            sq_mod[i] += mod2
            sq_recv[i] += recv2
            channel[i] = channel[i] + dt * (power - node_power[i])
            channel_min[i] = _min_nan(channel_min[i], channel[i])
            node_energy[i] = node_energy[i] + dt * power
            node_energy_min[i] = _min_nan(node_energy_min[i], node_energy[i])
            node_power_peak[i] = _max_nan(node_power_peak[i], abs(power))
        transp2 = 0.0
        exert2 = 0.0
        for kd in range(dof):
            error = felt[kd] - exerted[kd]
            transp2 = transp2 + error * error
            exert2 = exert2 + exerted[kd] * exerted[kd]
        sq_transp += transp2
        sq_exerted += exert2
        if record:
            for kd in range(dof):
                t_y[n, kd] = y[kd]
                t_x[n, kd] = x[kd]
                t_v[n, kd] = v[kd]
            for i in range(m):
                t_alpha[n, i] = alpha[i]
                t_diss[n, i] = dissipated[i]
            t_e[n] = energy
            t_eu[n] = energy_unc
            t_he[n] = hub_energy
            t_w[n] = operator_work
            t_brake[n] = braked
            t_te[n] = energy + index_gap + observer_vented

        # divergence: the run is cut at the first bad step (that step included)
        if not (speed <= speed_limit) or not math.isfinite(energy) or \
                not math.isfinite(hub_energy):
            diverged = True
            n_done = n + 1
            break

    # 4. the followers: they do not feed back, so they are stepped now, from the commands
    #    each node read, with the synchronization error against the hub's position
    sync_dof = np.zeros(dof)
    sq_sync = np.zeros(m)
    n_follow = follow_a.shape[1]
    for i in range(m):
        npf = follow_n[i]
        fa, fb, fc = follow_a[i].copy(), follow_b[i].copy(), follow_c[i].copy()
        dv, dx = follow_d[i, 0], follow_d[i, 1]
        for kd in range(dof):
            fx = np.zeros(n_follow)
            fnew = np.zeros(n_follow)
            sync = 0.0
            for n in range(n_done):
                if ported:
                    u = cmd[n, i, kd]
                else:
                    j = fwd[i, n]
                    u = ys[j, kd] if j >= 0 else 0.0
                acc = 0.0
                for st in range(npf):
                    acc = acc + fc[1, st] * fx[st]
                position = acc + dx * u
                lag = xs[n, kd] - position
                sync = sync + lag * lag
                if record:
                    acc = 0.0
                    for st in range(npf):
                        acc = acc + fc[0, st] * fx[st]
                    t_fv[n, i, kd] = acc + dv * u
                    t_fx[n, i, kd] = position
                for r in range(npf):
                    acc = 0.0
                    for st in range(npf):
                        acc = acc + fa[r, st] * fx[st]
                    fnew[r] = acc + fb[r] * u
                for r in range(npf):
                    fx[r] = fnew[r]
            sync_dof[kd] = sync
        # Σ_k Σ_n (x − x_i)²: for several DOF in another order than the reference's
        # Σ_n Σ_k (round-off apart)
        total = 0.0
        for kd in range(dof):
            total = total + sync_dof[kd]
        sq_sync[i] = total

    stats = np.zeros(len(STAT_NAMES))
    node_stats = np.zeros((len(NODE_STAT_NAMES), m))
    stats[0] = n_done
    stats[1] = 1.0 if diverged else 0.0
    if n_done:
        tail_max = -np.inf
        for n in range(int(0.9 * n_done), n_done):
            tail_max = _max_nan(tail_max, speeds[n])
        stats[2] = min_energy
        stats[3] = energy
        stats[4] = hub_energy_max
        stats[5] = injected
        stats[6] = speed_peak
        stats[7] = tail_max if int(0.9 * n_done) < n_done else 0.0
        if not all_finite:
            settling = math.nan
        elif speed_peak == 0.0:
            settling = 0.0
        elif last_exceed == n_done - 1:
            settling = math.nan
        else:
            settling = (last_exceed + 1) * dt
        stats[8] = settling
        stats[9] = peak_mod
    stats[10] = braked_steps
    stats[11] = sq_transp
    stats[12] = sq_exerted
    stats[13] = rejected_forces
    stats[14] = rejected_operator
    stats[15] = true_min if n_done else 0.0
    stats[16] = saturated_steps
    stats[17] = tank_vented
    node_stats[0] = dissipated
    node_stats[1] = sq_mod
    node_stats[2] = sq_recv
    node_stats[3] = sq_sync
    if n_done:
        node_stats[4] = node_energy
        node_stats[5] = node_energy_min
        node_stats[6] = node_power_peak
        node_stats[7] = channel_min
    else:
        node_stats[4] = zero_m
        node_stats[5] = zero_m
        node_stats[6] = zero_m
        node_stats[7] = zero_m
    keep = n_done if record else 0
    trajectories = (t_y[:keep], t_x[:keep], t_v[:keep], t_recv[:keep], t_mod[:keep],
                    t_alpha[:keep], t_e[:keep], t_eu[:keep], t_he[:keep], t_w[:keep],
                    t_diss[:keep], t_fv[:keep], t_fx[:keep], t_brake[:keep], sent[:keep],
                    t_cmd[:keep], t_te[:keep])
    return stats, node_stats, x.copy(), trajectories


def hub_sequence(dt, hub_params, flags, link_params, q, f_op, rows, dof, sense_noise):
    """The hub of :func:`network_loop` driven by a given signal sequence (the parity tests).

    Parameters
    ----------
    f_op : ndarray, shape (N,)
        Operator force per step, N.
    rows : ndarray, shape (N, M, dof)
        The forces as received per step, N (non-finite rows are lost samples).
    sense_noise : ndarray, shape (N, dof) or (0, dof)
        As :func:`network_loop`'s.

    Returns
    -------
    stats, node_stats, position, trajectories
        As :func:`network_loop` (``record`` on, no delay, no divergence limit).
    """
    total, m = rows.shape[0], rows.shape[1]
    fwd = np.full((m, total), -1, dtype=np.int64)
    bwd = np.ascontiguousarray(np.broadcast_to(np.arange(total, dtype=np.int64), (m, total)))
    ones = np.ones(m, dtype=np.int64)
    node_a, node_b = np.zeros((m, 1, 1)), np.zeros((m, 1))
    follow_c, follow_d = np.zeros((m, 2, 1)), np.zeros((m, 2))
    return network_loop(float(dt), hub_params, flags, link_params, q,
                        np.ascontiguousarray(f_op, dtype=float), fwd, bwd, ones, node_a, node_b,
                        node_b, np.zeros(m), ones, node_a, node_b, follow_c, follow_d, int(dof),
                        math.inf, True, np.ascontiguousarray(rows, dtype=float),
                        np.ascontiguousarray(sense_noise, dtype=float))
