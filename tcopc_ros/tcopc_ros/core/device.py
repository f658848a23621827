"""A leader device the hub does not simulate: its own model, tick by tick (docs/device.md).

An impedance-type haptic device: the operator moves its handle, it measures its motion and
renders the force it is commanded. :func:`device_tick` is one servo tick of such a device
with mass–spring–damper dynamics (the true ``hub.model``), implicit Euler at its own period:

    m (v⁺ − v)/Δ = F_op − F_rendered − b v⁺ − k x⁺,   x⁺ = x + Δ v⁺,

where ``F_rendered`` is the newest command it has received, scaled to its force limit. It
measures ``v⁺`` with its sensor (noise, resolution) and publishes the stamped state. The
offline engines step it, and the ROS ``device_node`` runs it, so a simulated device and the
hub's device port can be tested against each other; a real device replaces it one for one.

Its own account is the network's true energy at the device port,
``E_true = Σ Δ (ξ_dev v⁺ᵀv⁺ + F_renderedᵀv⁺)``: the quantity the hub's observer estimates
from what the device tells it. Written in the subset of Python numba compiles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .hub import HubModel
from .sensing import measure

__all__ = ["DeviceParams", "DeviceState", "device_params", "new_device_state", "device_tick",
           "render_scale", "port_schedule", "PORT_TOLERANCE", "stored_energy", "port_truth",
           "PortRun", "advance_port"]


class DeviceParams(NamedTuple):
    """A simulated device: its true dynamics, force limit and velocity sensor."""

    dt: float                   #: servo period Δ, s
    dof: int
    feedthrough: float          #: d = 1/(m/Δ + b + kΔ), m/(N·s)
    mass_rate: float            #: m/Δ, kg/s
    stiffness: float            #: k, N/m
    mass: float                 #: m, kg
    xi: float                   #: its own passivity index (damping b), N·s/m
    force_max: float            #: the largest force it renders, N (``inf``: none)
    noise: np.ndarray           #: (ticks, dof) velocity noise per tick, m/s
    resolution: float           #: velocity resolution, m/s (0: none)


class DeviceState(NamedTuple):
    """The device's motion, what it renders and its true energy account."""

    position: np.ndarray        #: (dof,) x, m
    velocity: np.ndarray        #: (dof,) true v, m/s
    measured: np.ndarray        #: (dof,) the velocity it reports, m/s
    command: np.ndarray         #: (dof,) the newest command received, N
    rendered: np.ndarray        #: (dof,) the force rendered at the last tick, N
    operator: np.ndarray        #: (dof,) the operator's force at the last tick, N
    ticks: np.ndarray           #: [n] ticks taken
    true_energy: np.ndarray     #: [J] Σ Δ (ξ vᵀv + F_renderedᵀv)
    operator_work: np.ndarray   #: [J] Σ Δ F_opᵀv
    saturated_ticks: np.ndarray  #: [n] ticks at which the force limit bound


def device_params(model: HubModel, dt: float, dof: int, force_max: float = math.inf,
                  noise: np.ndarray | None = None, resolution: float = 0.0) -> DeviceParams:
    """The parameters of a device with true dynamics ``model`` ticking every ``dt`` s."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"device dt must be > 0 s, not {dt!r}")
    feed = 1.0 / (model.mass / dt + model.damping + model.stiffness * dt)
    return DeviceParams(float(dt), int(dof), feed, model.mass / dt, float(model.stiffness),
                        float(model.mass), float(model.damping), float(force_max),
                        np.zeros((0, dof)) if noise is None
                        else np.ascontiguousarray(noise, dtype=float).reshape(-1, dof),
                        float(resolution))


def new_device_state(dof: int) -> DeviceState:
    """A device at rest, commanded no force."""
    return DeviceState(np.zeros(dof), np.zeros(dof), np.zeros(dof), np.zeros(dof), np.zeros(dof),
                       np.zeros(dof), np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros(1),
                       np.zeros(1, dtype=np.int64))


def render_scale(force, force_max: float) -> float:
    """The factor a device with limit ``force_max`` scales the asked ``force`` by (1: all)."""
    if force_max == math.inf:
        return 1.0
    size = 0.0
    for k in range(force.shape[0]):
        size = size + force[k] * force[k]
    size = math.sqrt(size)
    return force_max / size if size > force_max else 1.0


def device_tick(p: DeviceParams, s: DeviceState, operator) -> None:
    """One servo tick: render the newest command (scaled to the limit) against the operator's
    force ``operator`` (N), move, measure. ``s.command`` is what the device last received."""
    scale = render_scale(s.command, p.force_max)
    if scale < 1.0:
        s.saturated_ticks[0] += 1
    tick = s.ticks[0]
    power = 0.0
    work = 0.0
    v2 = 0.0
    for k in range(p.dof):
        s.rendered[k] = scale * s.command[k]
        s.operator[k] = operator[k]
        v = p.feedthrough * (p.mass_rate * s.velocity[k] - p.stiffness * s.position[k]
                             + operator[k] - s.rendered[k])
        s.velocity[k] = v
        s.position[k] = s.position[k] + p.dt * v
        noise = p.noise[tick, k] if tick < p.noise.shape[0] else 0.0
        s.measured[k] = measure(v, noise, p.resolution) if (
            p.resolution > 0.0 or p.noise.shape[0] > 0) else v
        power = power + s.rendered[k] * v
        work = work + operator[k] * v
        v2 = v2 + v * v
    s.true_energy[0] += p.dt * (p.xi * v2 + power)
    s.operator_work[0] += p.dt * work
    s.ticks[0] = tick + 1


#: A tick or a step at most this long after an event (s) sees it (the delay lines' rule).
PORT_TOLERANCE = 1e-9


def port_schedule(hub_dt: float, steps: int, device_dt: float, ticks: int,
                  latency: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Which command each device tick renders and which state each hub step sees.

    The hub commands at ``j·hub_dt`` (arriving ``latency`` s later); the device ticks at
    ``k·device_dt``, renders the newest command that arrived before the tick (a command
    computed from the state of a tick takes effect at the next tick at the earliest) and
    publishes its state, which the hub sees from that instant on.

    Returns
    -------
    tick_command : ndarray of int64, shape (ticks,)
        The hub step whose command tick ``k`` renders (−1: none yet, no force).
    step_state : ndarray of int64, shape (steps,)
        The newest tick whose state hub step ``n`` sees (−1: none yet).
    """
    sent = np.arange(steps) * hub_dt + latency
    tick_times = np.arange(ticks) * device_dt
    tick_command = np.searchsorted(sent, tick_times - PORT_TOLERANCE, side="left") - 1
    step_state = np.searchsorted(tick_times, np.arange(steps) * hub_dt + PORT_TOLERANCE,
                                 side="right") - 1
    return tick_command.astype(np.int64), step_state.astype(np.int64)


def stored_energy(p: DeviceParams, s: DeviceState) -> float:
    """The device's true stored energy ``½ m vᵀv + ½ k xᵀx``, J."""
    v2 = 0.0
    x2 = 0.0
    for k in range(p.dof):
        v2 = v2 + s.velocity[k] * s.velocity[k]
        x2 = x2 + s.position[k] * s.position[k]
    return 0.5 * p.mass * v2 + 0.5 * p.stiffness * x2


def port_truth(hs, hw, p: DeviceParams, s: DeviceState) -> None:
    """Offline, where the simulated device is known: the hub's records carry the device's
    truth after a device-port step — its stored energy (``work.stored_energy``), the
    operator's work on it (``state.operator_work``) and the true energy at the port
    (``state.index_gap`` becomes the true minus the observed energy)."""
    hw.stored_energy[0] = stored_energy(p, s)
    hs.operator_work[0] = s.operator_work[0]
    hs.index_gap[0] = s.true_energy[0] - hs.energy[0] - hs.observer_vented[0]


class PortRun(NamedTuple):
    """A device port offline: the schedule of :func:`port_schedule`, the operator's force per
    tick, the hub's commands so far and the cursors of :func:`advance_port`."""

    operator: np.ndarray        #: (ticks, dof) the operator's force at every tick, N
    tick_command: np.ndarray    #: (ticks,) the hub step whose command a tick renders
    step_state: np.ndarray      #: (steps,) the newest tick a hub step sees
    commands: np.ndarray        #: (steps, dof) the hub's command of every step, N
    hub_dt: float               #: the hub's period, s
    watchdog: float             #: a state older than this is not used, s
    operator_measured: bool     #: the device reports the operator's force
    ticked: np.ndarray          #: [n] the last tick taken
    seen: np.ndarray            #: [n] the newest tick the hub has seen


def advance_port(p: DeviceParams, s: DeviceState, run: PortRun, n: int, sample) -> None:
    """Tick the device up to hub step ``n`` and fill the hub's ``sample``
    (:class:`~tcopc_ros.core.step.records.PortSample`) with what it sees then."""
    newest = run.step_state[n]
    for k in range(run.ticked[0] + 1, newest + 1):
        j = run.tick_command[k]
        for i in range(p.dof):
            s.command[i] = run.commands[j, i] if j >= 0 else 0.0
        device_tick(p, s, run.operator[k])
    if newest > run.ticked[0]:
        run.ticked[0] = newest
    fresh = newest > run.seen[0] and newest >= 0
    if newest > run.seen[0]:
        run.seen[0] = newest
    stamp = newest * p.dt
    sample.fresh[0] = fresh
    sample.limp[0] = newest < 0 or n * run.hub_dt - stamp > run.watchdog + 1e-12
    if fresh:
        sample.stamp[0] = stamp
        sample.operator_measured[0] = run.operator_measured
        for i in range(p.dof):
            sample.velocity[i] = s.measured[i]
            sample.position[i] = s.position[i]
            sample.operator[i] = s.operator[i]
