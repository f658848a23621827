"""The typed records of one hub step: its parameters, its state and its outputs.

Named tuples of scalars and NumPy arrays: plain Python reads them by attribute, and numba
compiles them as typed records (they cache to disk and pass through every compiled
function), so :mod:`.stages` runs the same source in both. A field has a name, a unit
and one meaning; nothing is read by position. A scalar of the state is a one-element
array (``state.energy[0]``): a record's own fields are immutable, its arrays are not.

:func:`hub_params` is the one place that turns a hub model and a controller configuration
into :class:`HubParams`; :func:`new_state` and :func:`new_work` make the matching state and
step outputs (in Python for :class:`~tcopc_ros.core.hub_core.HubCore`, compiled inside the
offline kernel).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..controller import ControllerConfig
from ..hub import ImplicitEulerHub
from ..robust import error_box
from ..sensing import VelocitySensing

__all__ = ["KIND_NONE", "KIND_TCOPC", "KIND_TDPA", "KIND_TDPN", "KIND_WAVE", "KINDS",
           "HubParams", "HubState", "StepWork", "PortSample", "hub_params", "new_state",
           "new_work", "new_port_sample"]

#: Controller kinds as the step numbers them.
KIND_NONE, KIND_TCOPC, KIND_TDPA, KIND_TDPN, KIND_WAVE = 0, 1, 2, 3, 4
KINDS = {"none": KIND_NONE, "tcopc": KIND_TCOPC, "tdpa": KIND_TDPA, "tdpn": KIND_TDPN,
         "wave": KIND_WAVE}


class HubParams(NamedTuple):
    """Everything fixed about a hub step: the hub, the controller and their limits.

    The believed model is what the controller solves with; the device is what moves
    (they differ under ``hub.model_error``; :attr:`device_apart` is also set by a velocity
    sensor or a device force limit, which make the device's motion differ from the
    controller's prediction).
    """

    dt: float                   #: step ΔT, s
    dof: int                    #: degrees of freedom of the exchanged signals
    kind: int                   #: controller kind (``KIND_*``)
    exact: bool                 #: exact (joint) solve; False: the paper's explicit rule
    width: int                  #: values per link message: dof, or dof + 1 (tdpn, wave)
    feedthrough: float          #: believed hub's d = 1/(m/ΔT + b + kΔT), m/(N·s)
    mass_rate: float            #: believed hub's m/ΔT, kg/s
    damping: float              #: believed hub's b, N·s/m
    stiffness: float            #: believed hub's k, N/m
    xi: float                   #: the observer's passivity index ξ, N·s/m
    device_port: bool           #: the device is outside: its measured state comes in
                                #: (:class:`PortSample`), the force it must render goes out
    device_apart: bool          #: the device moves apart from the controller's prediction
    device_feedthrough: float   #: the device's d, m/(N·s)
    device_mass_rate: float     #: the device's m/ΔT, kg/s
    device_stiffness: float     #: the device's k, N/m
    device_mass: float          #: the device's m, kg (its stored energy)
    device_xi: float            #: the device's own index, N·s/m (the true energy)
    total_max: float            #: largest total damping c, N·s/m (``inf``: none)
    redistribute: bool          #: bound policy redistribute (the bounded Q-optimal split)
    q_diagonal: bool            #: Q is diagonal (the split is a water-fill)
    split_max: float            #: redistribute: Σα_max, N·s/m
    force_limited: bool         #: some link's damping force is limited
    render_max: float           #: hub.force_max: the largest force the device renders, N
    tdpn_reserve: float         #: tdpn: energy each channel end may spend first, J
    energy_reserve: float       #: tcopc: the energy reserve E_r, J (0: none)
    reserve_power: float        #: tcopc: the reserve's rebuild power ρ, W
    robust: bool                #: tcopc's exact solve robust to the model error box
    error_box: np.ndarray       #: (3, 2) rows m/ΔT, b, k; columns lowest, highest
    sensed: bool                #: the velocity is measured with noise or a resolution
    noise: np.ndarray           #: (N, dof) the velocity noise per step, m/s
    resolution: float           #: the velocity measurement's resolution, m/s (0: none)
    tank: float                 #: the energy tank's capacity E_max, J (``inf``: none)
    share_xi: bool              #: tdpa: the links are credited ξ·yᵀy split by w
    weights: np.ndarray         #: (M,) the split w = Q⁻¹1/(1ᵀQ⁻¹1)
    alpha_max: np.ndarray       #: (M,) damping bounds, N·s/m (``inf``: none)
    hold_shares: np.ndarray     #: (M,) tcopc: each link's share of a held hub's force
    hold_alpha: np.ndarray      #: (M,) tcopc: the α a held hub reports, N·s/m
    wave_impedance: np.ndarray  #: (M,) wave: b_i, N·s/m
    wave_root: np.ndarray       #: (M,) wave: √(2 b_i)
    force_max: np.ndarray       #: (M,) largest damping force per link, N (``inf``: none)
    q: np.ndarray               #: (M, M) Q


class HubState(NamedTuple):
    """What a hub step carries to the next: the hub's motion and every energy account."""

    position: np.ndarray        #: (dof,) x, m
    velocity: np.ndarray        #: (dof,) the velocity the controller knows (measured), m/s
    device_velocity: np.ndarray  #: (dof,) the device's true velocity, m/s
    held: np.ndarray            #: (M, width) the newest valid message per link
    forces: np.ndarray          #: (M, dof) the force per link it decodes to, N (``held``
                                #: itself for the plain kinds)
    link_energy: np.ndarray     #: (M,) tdpa's per-link observed energy, J
    dissipated: np.ndarray      #: (M,) cumulative dissipated energy per link, J
    port_in: np.ndarray         #: (M,) tdpn: energy in at the hub port; wave: forward-wave
                                #: energy sent, J
    port_out: np.ndarray        #: (M,) tdpn: energy out at the hub port; wave: returned-wave
                                #: energy used, J
    wave_used: np.ndarray       #: (M, dof) wave: the returned wave as reconstructed
    outgoing: np.ndarray        #: (M, width) what the last step sends on each link
    energy: np.ndarray          #: [E] closed-loop observed energy, J
    operator_work: np.ndarray   #: [W] cumulative work of the operator on the device, J
    index_gap: np.ndarray       #: [J] the true energy minus the observed one (model error,
                                #: sensing), J
    observer_vented: np.ndarray  #: [J] tcopc's tank: what the observed energy lost
    tank_vented: np.ndarray     #: [J] energy the tank vented (every observer's)
    saturation_energy: np.ndarray  #: [J] energy of the force asked of the device and not
                                   #: rendered (counted in ``energy``)
    steps: np.ndarray           #: [n] steps taken
    rejected_forces: np.ndarray  #: [n] received rows rejected as non-finite
    rejected_operator: np.ndarray  #: [n] steps whose operator force was non-finite
    saturated_steps: np.ndarray  #: [n] steps at which the device's force limit bound
    robust_misses: np.ndarray   #: [n] robust solve: steps no damping kept the bound ≥ 0
    port_stamp: np.ndarray      #: [s] device port: the stamp of the newest state taken
                                #: (NaN: none yet)
    port_samples: np.ndarray    #: [n] device port: states taken (intervals accounted + 1)
    limp_steps: np.ndarray      #: [n] device port: steps the device was commanded limp
    command: np.ndarray         #: (dof,) device port: the force the device must render, N


class PortSample(NamedTuple):
    """The device port's input of one step: the newest state the device reported."""

    stamp: np.ndarray           #: [s] its stamp, device time
    fresh: np.ndarray           #: [bool] a state not taken before
    limp: np.ndarray            #: [bool] no fresh state within the watchdog: command no force
    velocity: np.ndarray        #: (dof,) measured velocity, m/s
    position: np.ndarray        #: (dof,) measured position, m
    operator: np.ndarray        #: (dof,) the operator's force as measured, N
    operator_measured: np.ndarray  #: [bool] ``operator`` holds a measurement (else the
                                   #: hub estimates it from the motion)


class StepWork(NamedTuple):
    """One step's outputs (read after the step) and the scratch it works in.

    The damping force on link ``i`` is ``gain[i]·direction`` (N): ``α_i·y`` while the hub
    moves; while it is held, its share of the holding force.
    """

    output: np.ndarray          #: (dof,) y sent to every node (measured), m/s
    direction: np.ndarray       #: (dof,) the damping force's direction
    gain: np.ndarray            #: (M,) the damping force's gain per link
    alpha: np.ndarray           #: (M,) damping per link, N·s/m (``inf``: held)
    energy_uncontrolled: np.ndarray  #: [J] the energy after the step without its damping
    braked: np.ndarray          #: [bool] the hub was held
    stored_energy: np.ndarray   #: [J] the device's stored energy after the step
    render_scale: np.ndarray    #: [1] hub.force_max: the device rendered this share
    operator: np.ndarray        #: (dof,) the operator's force as applied (0: rejected), N
    force_sum: np.ndarray       #: (dof,) Σu_i, N
    free: np.ndarray            #: (dof,) the believed free response p_F, m/s
    asked: np.ndarray           #: (dof,) the force asked of the device (nodes + damping), N
    true_output: np.ndarray     #: (dof,) the device's true output, m/s
    moved: np.ndarray           #: (dof,) the device's new velocity, m/s
    measured: np.ndarray        #: (dof,) its measurement, m/s
    drive: np.ndarray           #: (dof,) F_op − Σu, N (robust solve)
    hold_force: np.ndarray      #: (dof,) the robust hold's total force, N
    link_budget: np.ndarray     #: (M,) per-link observers' energy / ΔT, W
    link_drive: np.ndarray      #: (M,) per-link received force · p_F, W
    link_bound: np.ndarray      #: (M,) per-link damping bound this step, N·s/m
    link_shares: np.ndarray     #: (M,) per-link share of a held hub's force


def hub_params(hub: ImplicitEulerHub, config: ControllerConfig, dof: int,
               device: ImplicitEulerHub | None = None, device_xi: float | None = None,
               sensing: VelocitySensing | None = None,
               device_force_max: float = math.inf, device_port: bool = False) -> HubParams:
    """The step's parameters for a hub and its controller.

    Parameters
    ----------
    hub : ImplicitEulerHub
        The discretized hub the controller solves with (its ``dt`` is the step).
    config : ControllerConfig
    dof : int
    device : ImplicitEulerHub, optional
        The hub as it moves when it differs from ``hub`` (``hub.model_error``).
    device_xi : float, optional
        The device's own index, N·s/m (default ``config.xi``).
    sensing : VelocitySensing, optional
        The device's velocity sensor.
    device_force_max : float
        ``hub.force_max``, N (``inf``: none).
    device_port : bool
        The device is outside (docs/device.md): ``hub`` is the model believed of it,
        discretized at the port's prediction interval, and no device is simulated here.
    """
    if not device_force_max > 0.0:
        raise ValueError(f"device_force_max must be > 0 N, not {device_force_max!r}")
    model, dt, m = hub.model, hub.dt, config.n_nodes
    dev = device if device is not None else hub
    split = config.bounded_split
    weights = _floats(config.weights)
    alpha_max = _floats(config.alpha_max)
    if split is not None:
        # a held hub is shared by the unbounded links; bounded ones sit at α_max
        hold_shares = _floats(split.brake_shares)
        hold_alpha = alpha_max.copy()
    else:
        hold_shares, hold_alpha = weights.copy(), np.full(m, math.inf)
    wave = _floats(config.wave_impedance)
    apart = not device_port and ((device is not None and device is not hub)
                                 or sensing is not None or device_force_max < math.inf)
    noise = _floats(sensing.noise).reshape(-1, dof) if sensing is not None \
        else np.zeros((0, dof))
    return HubParams(
        dt=float(dt), dof=int(dof), kind=KINDS[config.kind], exact=config.solver == "exact",
        width=dof + 1 if config.ported else dof, feedthrough=float(hub.feedthrough),
        mass_rate=float(model.mass / dt), damping=float(model.damping),
        stiffness=float(model.stiffness), xi=float(config.xi), device_port=bool(device_port),
        device_apart=apart, device_feedthrough=float(dev.feedthrough),
        device_mass_rate=float(dev.model.mass / dt),
        device_stiffness=float(dev.model.stiffness), device_mass=float(dev.model.mass),
        device_xi=float(device_xi) if device_xi is not None else float(config.xi),
        total_max=float(config.total_damping_max), redistribute=split is not None,
        q_diagonal=split is not None and bool(split.diagonal),
        split_max=float(split.total_max) if split is not None else math.inf,
        force_limited=config.force_limited, render_max=float(device_force_max),
        tdpn_reserve=float(config.tdpn_reserve), energy_reserve=float(config.energy_reserve),
        reserve_power=float(config.reserve_power), robust=config.robust,
        error_box=np.ascontiguousarray(error_box(model.mass, model.damping, model.stiffness,
                                                 dt, config.model_error_bound)),
        sensed=sensing is not None, noise=noise,
        resolution=float(sensing.resolution) if sensing is not None else 0.0,
        tank=float(config.tank_capacity), share_xi=config.hub_index == "share",
        weights=weights, alpha_max=alpha_max, hold_shares=hold_shares, hold_alpha=hold_alpha,
        wave_impedance=wave, wave_root=np.sqrt(2.0 * wave), force_max=_floats(config.force_max),
        q=_floats(config.q))


def _floats(values) -> np.ndarray:
    """``values`` as a fresh C-contiguous float64 array (one compiled type for every run)."""
    return np.array(values, dtype=np.float64, order="C")


def new_state(p: HubParams) -> HubState:
    """A hub at rest with every account at zero (plain Python and compiled alike)."""
    m, dof, width = p.weights.shape[0], p.dof, p.width
    held = np.zeros((m, width))
    forces = np.zeros((m, dof)) if width != dof else held
    return HubState(
        position=np.zeros(dof), velocity=np.zeros(dof), device_velocity=np.zeros(dof),
        held=held, forces=forces, link_energy=np.zeros(m), dissipated=np.zeros(m),
        port_in=np.zeros(m), port_out=np.zeros(m), wave_used=np.zeros((m, dof)),
        outgoing=np.zeros((m, width)), energy=np.zeros(1), operator_work=np.zeros(1),
        index_gap=np.zeros(1), observer_vented=np.zeros(1), tank_vented=np.zeros(1),
        saturation_energy=np.zeros(1), steps=np.zeros(1, dtype=np.int64),
        rejected_forces=np.zeros(1, dtype=np.int64),
        rejected_operator=np.zeros(1, dtype=np.int64),
        saturated_steps=np.zeros(1, dtype=np.int64), robust_misses=np.zeros(1, dtype=np.int64),
        port_stamp=np.full(1, np.nan), port_samples=np.zeros(1, dtype=np.int64),
        limp_steps=np.zeros(1, dtype=np.int64), command=np.zeros(dof))


def new_work(p: HubParams) -> StepWork:
    """The step's outputs and scratch for ``p`` (plain Python and compiled alike)."""
    m, dof = p.weights.shape[0], p.dof
    return StepWork(
        output=np.zeros(dof), direction=np.zeros(dof), gain=np.zeros(m), alpha=np.zeros(m),
        energy_uncontrolled=np.zeros(1), braked=np.zeros(1, dtype=np.bool_),
        stored_energy=np.zeros(1), render_scale=np.ones(1), operator=np.zeros(dof),
        force_sum=np.zeros(dof), free=np.zeros(dof), asked=np.zeros(dof),
        true_output=np.zeros(dof), moved=np.zeros(dof), measured=np.zeros(dof),
        drive=np.zeros(dof), hold_force=np.zeros(dof), link_budget=np.zeros(m),
        link_drive=np.zeros(m), link_bound=np.zeros(m), link_shares=np.zeros(m))


def new_port_sample(p: HubParams) -> PortSample:
    """A device-port input with no state yet (plain Python and compiled alike)."""
    dof = p.dof
    return PortSample(np.full(1, np.nan), np.zeros(1, dtype=np.bool_),
                      np.zeros(1, dtype=np.bool_), np.zeros(dof), np.zeros(dof), np.zeros(dof),
                      np.zeros(1, dtype=np.bool_))
