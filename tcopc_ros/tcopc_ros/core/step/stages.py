"""One hub step, written once: the hub model, the centralized observer and every controller.

:func:`hub_step` is what every driver runs once per sampling period — the ROS 2 hub node
and the reference engine through :class:`~tcopc_ros.core.hub_core.HubCore`, the offline
kernel inside its compiled loop. Its stages, in order:

1. :func:`take_messages` — the newest valid message per link (a row with a non-finite
   value is a lost sample: the link's last one is held) and the operator's force;
2. :func:`decode_ports` — the hub ends of the tdpn and wave channels: the force each
   message stands for (docs/method.md §6);
3. :func:`free_response` — the received force sum and the believed hub's free response;
4. the controller: :func:`~.solve.solve_exact` or :func:`~.solve.solve_explicit`;
5. :func:`device_response` — where the device moves apart from the prediction (model
   error, a velocity sensor, a force limit): its own motion under the force it renders,
   and what the observer then measures;
6. :func:`account` — the observer's energy, every link's dissipation and observer, the
   force the device did not render; :func:`vent` — the energy tank;
7. :func:`encode_ports` — this step's tdpn/wave messages; :func:`advance` — the hub's
   new state and the operator's work.

Time enters only as the step count. Written in the subset of Python numba compiles (scalar
loops over the arrays of :mod:`.records`); plain Python runs the same source.
"""

from __future__ import annotations

import math

from ..device import render_scale
from ..ports import energy_limited_scale
from ..sensing import measure
from .records import KIND_TDPA, KIND_TDPN, KIND_WAVE, HubParams, HubState, PortSample, StepWork
from .solve import dot, solve_exact, solve_explicit

__all__ = ["hub_step", "take_messages", "decode_ports", "free_response", "device_response",
           "account", "vent", "encode_ports", "advance", "stored_energy", "true_energy",
           "port_step", "take_device_state", "command_device"]


def take_messages(p: HubParams, s: HubState, w: StepWork, f_op, rows) -> None:
    """Hold each link's newest valid message and take the operator's force (N).

    A row whose sum is not finite (a non-finite entry, or absurd values that overflow) is
    a lost sample, counted in ``rejected_forces``; a non-finite operator force is counted
    in ``rejected_operator`` and replaced by zero.
    """
    dof, width, held, operator = p.dof, p.width, s.held, w.operator
    total = 0.0
    for k in range(dof):
        total = total + f_op[k]
    valid = math.isfinite(total)
    if not valid:
        s.rejected_operator[0] += 1
    for k in range(dof):
        operator[k] = f_op[k] if valid else 0.0
    for i in range(held.shape[0]):
        total = 0.0
        for k in range(width):
            total = total + rows[i, k]
        if math.isfinite(total):
            for k in range(width):
                held[i, k] = rows[i, k]
        else:
            s.rejected_forces[0] += 1


def decode_ports(p: HubParams, s: HubState) -> None:
    """The force each held tdpn/wave message stands for (``state.forces``, N).

    tdpn: the message's force. wave: the returned wave, reconstructed with at most the
    energy the node sent (the part withheld is dissipated), as the force ``−√(2b)·v``.
    """
    dof, held, forces = p.dof, s.held, s.forces
    used, port_out, dissipated = s.wave_used, s.port_out, s.dissipated
    for i in range(held.shape[0]):
        if p.kind == KIND_TDPN:
            for k in range(dof):
                forces[i, k] = held[i, k]
            continue
        demand = 0.0
        for k in range(dof):
            demand = demand + held[i, k] * held[i, k]
        demand = 0.5 * p.dt * demand
        scale = energy_limited_scale(held[i, dof], port_out[i], demand)
        port_out[i] += scale * scale * demand
        dissipated[i] += (1.0 - scale * scale) * demand
        for k in range(dof):
            used[i, k] = scale * held[i, k]
            forces[i, k] = -p.wave_root[i] * used[i, k]


def free_response(p: HubParams, s: HubState, w: StepWork) -> None:
    """``Σu_i`` (N) and the believed hub's free response ``p_F = d(m v/ΔT − k x + F_op − Σu)``
    (m/s): the output the step would have without damping."""
    forces, force_sum, free = s.forces, w.force_sum, w.free
    v, x, operator = s.velocity, s.position, w.operator
    for k in range(p.dof):
        col = 0.0
        for i in range(forces.shape[0]):
            col = col + forces[i, k]
        force_sum[k] = col
        free[k] = p.feedthrough * (p.mass_rate * v[k] - p.stiffness * x[k] + operator[k] - col)


def device_response(p: HubParams, s: HubState, w: StepWork) -> None:
    """The device's own step under the force it renders, and the velocity it measures.

    It is asked the nodes' forces plus the controller's damping force (from the believed
    prediction); beyond ``hub.force_max`` it renders that force scaled to the limit
    (``work.render_scale``). The observer then counts the measured output (exact solve) and
    ``state.index_gap`` keeps what the true energy differs by.
    """
    dof, dd = p.dof, p.device_feedthrough
    gain, direction, asked, y = w.gain, w.direction, w.asked, w.output
    moved, measured, true_y = w.moved, w.measured, w.true_output
    v_dev, x, operator, force_sum = s.device_velocity, s.position, w.operator, w.force_sum
    total_gain = 0.0
    for i in range(gain.shape[0]):
        total_gain = total_gain + gain[i]
    for k in range(dof):
        asked[k] = force_sum[k] + total_gain * direction[k]
    scale = 1.0
    if p.render_max < math.inf:
        size = math.sqrt(dot(asked, asked))
        if size > p.render_max:
            scale = p.render_max / size
    w.render_scale[0] = scale
    step = s.steps[0]
    for k in range(dof):
        inertia = p.device_mass_rate * v_dev[k] - p.device_stiffness * x[k]
        if scale < 1.0:
            moved[k] = dd * (inertia + operator[k] - scale * asked[k])
        else:   # the same with the force as asked, in the order the model-error runs used
            moved[k] = dd * (inertia + operator[k] - force_sum[k]) - dd * total_gain * direction[k]
        noise = p.noise[step, k] if step < p.noise.shape[0] else 0.0
        measured[k] = measure(moved[k], noise, p.resolution) if p.sensed else moved[k]
        true_y[k] = moved[k] if p.exact else v_dev[k]
        if p.exact:
            y[k] = measured[k]
    mismatch = 0.0
    for k in range(dof):
        mismatch = mismatch + scale * asked[k] * (true_y[k] - y[k])
    s.index_gap[0] += p.dt * (p.device_xi * dot(true_y, true_y) - p.xi * dot(y, y) + mismatch)


def account(p: HubParams, s: HubState, w: StepWork, y, dt: float) -> None:
    """The observer's energy after an interval ``dt`` (s) closed by the output ``y`` (m/s),
    each link's dissipation and observer.

    ``E⁺ = E + ΔT(ξ yᵀy + Σuᵀy) + ΔT Σ_i gain_i·directionᵀy``; tdpa's link observers and
    tdpn's hub ports count each link's power (its share of the rendered force under
    ``hub.force_max``); the force the device did not render is counted against ``E``.
    """
    kind, gain = p.kind, w.gain
    forces, dissipated = s.forces, s.dissipated
    y2 = dot(y, y)
    energy_unc = s.energy[0] + dt * (p.xi * y2 + dot(w.force_sum, y))
    w.energy_uncontrolled[0] = energy_unc
    dir_y = dot(w.direction, y)
    credit = p.xi * y2 if p.share_xi else 0.0
    scale = w.render_scale[0] if p.device_apart or p.device_port else 1.0
    dissipated_power = 0.0
    for i in range(gain.shape[0]):
        dp = gain[i] * dir_y
        if kind != KIND_WAVE:      # wave: b·y is the wave transform, not a dissipation
            dissipated[i] += dt * dp
        if kind == KIND_TDPA or kind == KIND_TDPN:
            acc = 0.0
            for k in range(p.dof):
                acc = acc + forces[i, k] * y[k]
            power = acc + dp
            if scale < 1.0:
                power = scale * power
            if kind == KIND_TDPA:
                s.link_energy[i] += dt * (power + p.weights[i] * credit)
            elif power > 0.0:
                s.port_in[i] += dt * power
            else:
                s.port_out[i] -= dt * power
        dissipated_power += dp
    energy = energy_unc + dt * dissipated_power
    if scale < 1.0:
        shortfall = dt * (scale - 1.0) * dot(w.asked, y)
        s.saturation_energy[0] += shortfall
        s.saturated_steps[0] += 1
        energy += shortfall
    s.energy[0] = energy


def vent(p: HubParams, s: HubState) -> None:
    """The energy tank: the observer's energy (tcopc; each tdpa link's, capacity
    ``w_i·E_max``) kept at most its capacity, the surplus counted as vented."""
    if p.kind == KIND_TDPA:
        for i in range(s.link_energy.shape[0]):
            cap = p.weights[i] * p.tank
            if s.link_energy[i] > cap:
                s.tank_vented[0] += s.link_energy[i] - cap
                s.link_energy[i] = cap
    elif s.energy[0] > p.tank:
        surplus = s.energy[0] - p.tank
        s.tank_vented[0] += surplus
        s.observer_vented[0] += surplus
        s.energy[0] = p.tank


def encode_ports(p: HubParams, s: HubState, w: StepWork) -> None:
    """This step's message per link (``state.outgoing``): ``y`` (tcopc, tdpa, none),
    ``[y, E_in]`` (tdpn) or ``[forward wave, its cumulative energy]`` (wave)."""
    dof, y, out, port_in = p.dof, w.output, s.outgoing, s.port_in
    for i in range(out.shape[0]):
        if p.kind == KIND_WAVE:
            energy_out = 0.0
            for k in range(dof):
                out[i, k] = p.wave_root[i] * y[k] - s.wave_used[i, k]
                energy_out = energy_out + out[i, k] * out[i, k]
            port_in[i] = port_in[i] + 0.5 * p.dt * energy_out
            out[i, dof] = port_in[i]
            continue
        for k in range(dof):
            out[i, k] = y[k]
        if p.kind == KIND_TDPN:
            out[i, dof] = port_in[i]


def advance(p: HubParams, s: HubState, w: StepWork) -> None:
    """The hub's new position and velocity (the device's and the measured one) and the
    operator's work on it."""
    dof, moved, gain, x = p.dof, w.moved, w.gain, s.position
    if not p.device_apart:
        if p.exact:
            for k in range(dof):
                moved[k] = w.output[k]
        else:
            total_gain = 0.0
            for i in range(gain.shape[0]):
                total_gain = total_gain + gain[i]
            for k in range(dof):
                moved[k] = w.free[k] - p.feedthrough * total_gain * w.direction[k]
    work = 0.0
    for k in range(dof):
        work = work + w.operator[k] * moved[k]
    s.operator_work[0] += p.dt * work
    for k in range(dof):
        x[k] = x[k] + p.dt * moved[k]
        s.device_velocity[k] = moved[k]
        s.velocity[k] = w.measured[k] if p.device_apart else moved[k]
    w.stored_energy[0] = stored_energy(p, s)
    s.steps[0] += 1


def hub_step(p: HubParams, s: HubState, w: StepWork, f_op, rows) -> None:
    """Advance the hub by one sampling period.

    Parameters
    ----------
    p : HubParams
    s : HubState
        Updated in place.
    w : StepWork
        Receives the step's outputs (``output``, ``direction``, ``gain``, ``alpha``,
        ``energy_uncontrolled``, ``braked``).
    f_op : ndarray, shape (dof,)
        The operator's force on the hub, N.
    rows : ndarray, shape (M, width)
        Each link's newest message as received (force, N; tdpn/wave: the message with its
        energy element); a row with a non-finite value means no valid sample.
    """
    take_messages(p, s, w, f_op, rows)
    if p.width != p.dof:
        decode_ports(p, s)
    free_response(p, s, w)
    if p.exact:
        solve_exact(p, s, w)
    else:
        solve_explicit(p, s, w)
    if p.device_apart:
        device_response(p, s, w)
    account(p, s, w, w.output, p.dt)
    if p.tank < math.inf:
        vent(p, s)
    encode_ports(p, s, w)
    advance(p, s, w)


def take_device_state(p: HubParams, s: HubState, w: StepWork, d: PortSample) -> None:
    """Device port: account the interval the newest device state closes, then hold it.

    The interval (its length from the states' stamps, not the hub's period) is accounted
    with the force the hub last commanded and the measured velocity that closes it, as
    :func:`account` accounts a simulated step. Where the device gives no measured operator's
    force, ``work.operator`` becomes the believed model's estimate of it over the interval:
    ``m(v⁺ − v)/Δ + b v⁺ + k x⁺ + F_rendered``.
    """
    if not d.fresh[0]:
        return
    interval = d.stamp[0] - s.port_stamp[0]     # NaN before the first state
    if interval > 0.0:
        mass = p.mass_rate * p.dt
        for k in range(p.dof):
            if d.operator_measured[0]:
                w.operator[k] = d.operator[k]
            else:
                w.operator[k] = (mass * (d.velocity[k] - s.velocity[k]) / interval
                                 + p.damping * d.velocity[k] + p.stiffness * d.position[k]
                                 + w.render_scale[0] * w.asked[k])
        account(p, s, w, d.velocity, interval)
        if p.tank < math.inf:
            vent(p, s)
        s.operator_work[0] += interval * dot(w.operator, d.velocity)
    elif d.operator_measured[0]:
        for k in range(p.dof):
            w.operator[k] = d.operator[k]
    s.port_stamp[0] = d.stamp[0]
    s.port_samples[0] += 1
    for k in range(p.dof):
        s.position[k] = d.position[k]
        s.velocity[k] = d.velocity[k]
        s.device_velocity[k] = d.velocity[k]


def command_device(p: HubParams, s: HubState, w: StepWork, d: PortSample) -> None:
    """Device port: the force the device must render (``state.command``): the links' forces
    plus the controller's damping force; none while the device is limp. The links are sent
    the device's measured velocity (0 while limp)."""
    total_gain = 0.0
    for i in range(w.gain.shape[0]):
        total_gain = total_gain + w.gain[i]
    limp = d.limp[0]
    if limp:
        s.limp_steps[0] += 1
        for i in range(w.gain.shape[0]):
            w.gain[i] = 0.0
    for k in range(p.dof):
        if limp:
            w.force_sum[k] = 0.0
            w.asked[k] = 0.0
        else:
            w.asked[k] = w.force_sum[k] + total_gain * w.direction[k]
        s.command[k] = w.asked[k]
        w.output[k] = 0.0 if limp else s.velocity[k]
    w.render_scale[0] = render_scale(w.asked, p.render_max)
    w.stored_energy[0] = stored_energy(p, s)


def port_step(p: HubParams, s: HubState, w: StepWork, d: PortSample, rows) -> None:
    """One hub step with the device outside (docs/device.md).

    Parameters
    ----------
    p : HubParams
        With ``device_port``; the believed model discretized at the port's interval.
    s, w : HubState, StepWork
    d : PortSample
        The newest device state (``fresh`` when not taken before; ``limp`` when the
        watchdog found none recent enough).
    rows : ndarray, shape (M, width)
        Each link's newest message, as for :func:`hub_step`.
    """
    take_device_state(p, s, w, d)
    take_messages(p, s, w, w.operator, rows)
    if p.width != p.dof:
        decode_ports(p, s)
    free_response(p, s, w)
    if p.exact:
        solve_exact(p, s, w)
    else:
        solve_explicit(p, s, w)
    command_device(p, s, w, d)
    encode_ports(p, s, w)
    s.steps[0] += 1


def stored_energy(p: HubParams, s: HubState) -> float:
    """The device's stored energy ``½ m vᵀv + ½ k xᵀx``, J."""
    return 0.5 * p.device_mass * dot(s.device_velocity, s.device_velocity) \
        + 0.5 * p.device_stiffness * dot(s.position, s.position)


def true_energy(s: HubState) -> float:
    """The closed-loop energy counted with the device's own index and true velocity, J
    (the observed one without a model error, a sensor or a tcopc tank)."""
    return s.energy[0] + s.index_gap[0] + s.observer_vented[0]
