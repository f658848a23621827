"""One hub step for a driver: hub model, centralized observer and distributed controller.

:class:`HubCore` is what the ROS 2 ``hub_node`` and the reference engine run once per
sampling period. It owns the step's typed records (:mod:`.step.records`) and runs the
one hub step (:func:`~.step.stages.hub_step`) compiled — the very function the offline
kernel compiles into its loop, so the two agree to the bit. Time enters only as the step
count (the hub's own discrete time), never as wall-clock time.

:meth:`HubCore.step` returns NumPy arrays (:class:`HubStep`); :meth:`HubCore.step_raw`
plain lists for drivers that record thousands of steps; :meth:`HubCore.step_arrays` takes
and leaves arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .controller import ControllerConfig
from .hub import ImplicitEulerHub
from .sensing import VelocitySensing
from .step import hub_params, hub_step, new_state, new_work
from .step.records import new_port_sample
from .step.stages import port_step

__all__ = ["HubStep", "HubCore", "RawStep"]


#: ``(output, received, gain, direction, alpha, energy, energy_uncontrolled, braked)`` as
#: plain lists/floats; see :meth:`HubCore.step_raw` and :class:`HubStep`.
RawStep = tuple


@dataclass
class HubStep:
    """What the hub saw and did in one step (all arrays are fresh copies).

    Attributes
    ----------
    output : ndarray, shape (dof,)
        Flow ``y`` sent to every node, m/s.
    forces_received : ndarray, shape (M, dof)
        Forces as received (held when a sample was missing), N.
    forces_modified : ndarray, shape (M, dof)
        Forces after the controller, ``u_i + α_i y``, N.
    alpha : ndarray, shape (M,)
        Damping per link, N·s/m (``inf`` while the hub is held).
    energy : float
        Closed-loop observed energy after the step, J (the invariant: >= 0).
    energy_uncontrolled : float
        The same without this step's damping, J.
    hub_energy : float
        Stored energy of the hub after the step, J.
    operator_work : float
        Cumulative work of the operator on the hub, J.
    dissipated : ndarray, shape (M,)
        Cumulative energy dissipated per link, J.
    braked : bool
        True when the controller held the hub (infinite damping; with the robust solve's
        hold, ``hub.model_error_bound``, the hub may still move a little).
    """

    output: np.ndarray
    forces_received: np.ndarray
    forces_modified: np.ndarray
    alpha: np.ndarray
    energy: float
    energy_uncontrolled: float
    hub_energy: float
    operator_work: float
    dissipated: np.ndarray
    braked: bool


class HubCore:
    """Hub model plus centralized passivity observer and distributed controller.

    Parameters
    ----------
    hub : ImplicitEulerHub
        The discretized hub the controller solves with (its ``dt`` is the step).
    config : ControllerConfig
        Stabilizer, solver, Q, ξ and damping bounds.
    dof : int
        Degrees of freedom of the exchanged signals.
    device : ImplicitEulerHub, optional
        The hub as it is simulated when it differs from ``hub`` (``hub.model_error``): it
        moves under the operator's and nodes' forces and the damping force the controller
        commands (α_i·y′ with the prediction y′ of ``hub``; a held hub: the force that
        holds ``hub``), and its output is what the observer measures and the nodes get.
    device_xi : float, optional
        The device's own passivity index, N·s/m (:attr:`true_energy`; default ``config.xi``).
    sensing : VelocitySensing, optional
        The device's velocity sensor (``hub.velocity_noise``, ``hub.velocity_resolution``):
        the controller solves with, the observer counts and the nodes receive the measured
        velocity; the device moves with its true one.
    device_force_max : float, optional
        ``hub.force_max``: the largest force the device renders of the total the nodes and
        the controller ask (``Σu_i`` plus the damping force), N (default ``inf``). Beyond it
        the device renders that force scaled to the limit; the observer counts the rendered
        force (the shortfall's energy in :attr:`saturation_energy`), so a deficit the limit
        forces shows in the energy and is carried.
    compiled : bool, optional
        Run the step compiled (default: numba, the code loaded from the disk cache) or as
        plain Python (the same source, no numba: a cheaper start, a slower step).
    device_port : bool, optional
        The device is outside (docs/device.md): ``hub`` is the model believed of it, at the
        port's prediction interval; step with :meth:`step_port`.

    Attributes
    ----------
    params, state, work : HubParams, HubState, StepWork
        The step's records (:mod:`tcopc_ros.core.step.records`): read them for anything the
        properties below do not give; ``work`` holds the last step's outputs.
    """

    def __init__(self, hub: ImplicitEulerHub, config: ControllerConfig, dof: int = 1,
                 device: ImplicitEulerHub | None = None,
                 device_xi: float | None = None,
                 sensing: VelocitySensing | None = None,
                 device_force_max: float = math.inf, compiled: bool = True,
                 device_port: bool = False) -> None:
        self.hub = hub
        self.config = config
        self.dof = int(dof)
        self.device = device if device is not None else hub
        self.params = hub_params(hub, config, self.dof, device, device_xi, sensing,
                                 device_force_max, device_port)
        self.state = new_state(self.params)
        self.work = new_work(self.params)
        #: values per link message: dof, or dof + 1 with the energy element (tdpn, wave)
        self.message_width = self.params.width
        self._f_op = np.zeros(self.dof)
        self._rows = np.zeros((config.n_nodes, self.message_width))
        #: whether the step runs compiled (else the same source as plain Python)
        self.compiled = bool(compiled)
        #: device port: the newest device state, filled by :meth:`step_port`
        self.sample = new_port_sample(self.params)
        if self.compiled:
            # numba is imported here, not with the module: only a compiled core pays for it
            from .step.compiled import (
                entry,
                hold_records,
                hold_sample,
                hub_step_compiled,
                port_step_compiled,
            )

            # the compiled step works on the records by reference (core/step/byref.py): the
            # holders borrow the arrays of params/state/work, which this object keeps alive
            held = hold_records(self.params, self.state, self.work)
            if device_port:
                self._args = (*held, hold_sample(self.sample), self._rows)
                self._step = entry(port_step_compiled, *self._args)
            else:
                self._args = (*held, self._f_op, self._rows)
                self._step = entry(hub_step_compiled, *self._args)
        elif device_port:
            self._args = (self.params, self.state, self.work, self.sample, self._rows)
            self._step = port_step
        else:
            self._args = (self.params, self.state, self.work, self._f_op, self._rows)
            self._step = hub_step

    # ------------------------------------------------------------- state views
    @property
    def position(self) -> np.ndarray:
        """Hub position, m."""
        return self.state.position.copy()

    def position_list(self) -> list[float]:
        """Hub position as a plain list (for per-step drivers), m."""
        return self.state.position.tolist()

    def dissipated_list(self) -> list[float]:
        """Cumulative dissipated energy per link as a plain list, J."""
        return self.state.dissipated.tolist()

    @property
    def velocity(self) -> np.ndarray:
        """Hub velocity (the device's true one), m/s."""
        return self.state.device_velocity.copy()

    @property
    def link_energy(self) -> np.ndarray:
        """Per-link observed energy ``ΔT Σ u'_iᵀy``, J (kept by ``tdpa`` only; zeros otherwise)."""
        return self.state.link_energy.copy()

    @property
    def link_observer_energy(self) -> np.ndarray:
        """Each link observer's energy before the next step, J: tdpa's ``ΔT Σ u'_iᵀy``; tdpn's
        node-port energy as received (plus the reserve) minus what left at the hub's port."""
        s, p = self.state, self.params
        if self.config.kind == "tdpn":
            return (s.held[:, p.dof] + p.tdpn_reserve) - s.port_out
        return s.link_energy.copy()

    @property
    def dissipated(self) -> np.ndarray:
        """Cumulative dissipated energy per link, J."""
        return self.state.dissipated.copy()

    @property
    def held_forces(self) -> np.ndarray:
        """Last valid received force per link (decoded for ``tdpn``/``wave``), N."""
        return self.state.forces.copy()

    @property
    def held_messages(self) -> np.ndarray:
        """Last valid received message per link (with the energy element for tdpn/wave)."""
        return self.state.held.copy()

    def outgoing(self) -> list[list[float]]:
        """What the last step sends on each link (shape (M, message width)).

        ``y`` on every link for ``tcopc``/``tdpa``/``none``; ``[y, E_in]`` (the energy that
        has entered the channel at the hub's port, J) for ``tdpn``; ``[u, E_u]`` (the forward
        wave and its cumulative energy, J) for ``wave``.
        """
        return self.state.outgoing.tolist()

    def hub_energy(self) -> float:
        """Stored energy of the (simulated) hub ``½ m vᵀv + ½ k xᵀx`` after the last step, J."""
        return float(self.work.stored_energy[0])

    @property
    def energy(self) -> float:
        """Closed-loop observed energy, J."""
        return float(self.state.energy[0])

    @energy.setter
    def energy(self, value: float) -> None:
        self.state.energy[0] = value

    @property
    def true_energy(self) -> float:
        """The closed-loop energy counted with the simulated hub's own index and true
        velocity, J (equal to :attr:`energy` without ``hub.model_error``, sensing or a tcopc
        tank: the energy a tank vented was the network's)."""
        s = self.state
        return float(s.energy[0] + s.index_gap[0] + s.observer_vented[0])

    @property
    def index_gap_energy(self) -> float:
        """The device's true closed-loop energy minus the observed one, J: the observer
        credits its believed index ξ and counts the measured output ŷ, the device has its
        own index and true output y (Σ ΔT (ξ_dev yᵀy − ξ ŷᵀŷ + (Σu + F)ᵀ(y − ŷ)))."""
        return float(self.state.index_gap[0])

    operator_work = property(lambda self: float(self.state.operator_work[0]),
                             doc="Cumulative work of the operator on the hub, J.")
    steps = property(lambda self: int(self.state.steps[0]), doc="Steps taken.")
    rejected_forces = property(lambda self: int(self.state.rejected_forces[0]),
                               doc="Received force rows rejected as non-finite (the link's "
                                   "last value was held).")
    rejected_operator = property(lambda self: int(self.state.rejected_operator[0]),
                                 doc="Steps whose operator force was non-finite (zero force "
                                     "applied instead).")
    saturation_energy = property(lambda self: float(self.state.saturation_energy[0]),
                                 doc="Energy of the force the device was asked for but did "
                                     "not render, J (Σ ΔT (F_rendered − F)ᵀy: counted in "
                                     ":attr:`energy`).")
    saturated_steps = property(lambda self: int(self.state.saturated_steps[0]),
                               doc="Steps at which the device's force limit bound.")
    robust_misses = property(lambda self: int(self.state.robust_misses[0]),
                             doc="Steps at which no damping the robust solve tried kept the "
                                 "bound ≥ 0 (carried).")
    tank_vented = property(lambda self: float(self.state.tank_vented[0]),
                           doc="Energy vented by the tank (tcopc: the observer's; tdpa: every "
                               "link's), J.")
    port_energy_in = property(lambda self: self.state.port_in.tolist(),
                              doc="tdpn: energy that entered each channel at the hub's port, J "
                                  "(wave: the forward-wave energy sent).")
    port_energy_out = property(lambda self: self.state.port_out.tolist(),
                               doc="tdpn: energy that left each channel at the hub's port, J.")
    wave_energy_used = property(lambda self: self.state.port_out.tolist(),
                                doc="wave: returned-wave energy output by the hub's "
                                    "reconstruction, J.")

    # -------------------------------------------------------------------- step
    def step(self, operator_force, forces) -> HubStep:
        """Advance the hub by one sampling period.

        Parameters
        ----------
        operator_force : array_like, shape (dof,)
            Force of the operator on the hub, N.
        forces : array_like, shape (M, dof) or (M, dof + 1)
            Latest force of each node as received at the hub, N (for ``tdpn`` and
            ``wave`` the whole message: force or returned wave, then the energy
            element, see :meth:`outgoing`); a row with a non-finite entry means
            "no valid sample": the link's previous value is held (initially zero).

        Returns
        -------
        HubStep
        """
        self.step_arrays(operator_force, forces)
        return self.last_step()

    def last_step(self) -> HubStep:
        """The last step's :class:`HubStep` (of :meth:`step_arrays`, :meth:`step_port`...)."""
        w, s = self.work, self.state
        received = s.forces.copy()
        return HubStep(
            output=w.output.copy(), forces_received=received,
            forces_modified=received + np.outer(w.gain, w.direction), alpha=w.alpha.copy(),
            energy=float(s.energy[0]), energy_uncontrolled=float(w.energy_uncontrolled[0]),
            hub_energy=float(w.stored_energy[0]), operator_work=float(s.operator_work[0]),
            dissipated=s.dissipated.copy(), braked=bool(w.braked[0]))

    def step_arrays(self, operator_force, forces) -> None:
        """Advance the hub by one step; the outputs are in :attr:`work` (arguments as
        :meth:`step`, anything NumPy turns into the shapes (dof,) and (M, width))."""
        self._f_op[:] = operator_force
        self._rows[:] = np.reshape(forces, self._rows.shape)
        self._step(*self._args)

    def step_port(self, rows, stamp: float = math.nan, velocity=None, position=None,
                  operator=None, fresh: bool = True, limp: bool = False) -> None:
        """A device-port step (``device_port``): the newest device state and every link's
        newest message in, the force the device must render in :attr:`state` ``.command``
        and the velocity the links are sent in :attr:`work` ``.output``.

        Parameters
        ----------
        rows : array_like, shape (M, width)
            As :meth:`step`'s ``forces``.
        stamp : float
            The state's stamp, s (device time; the energy is integrated over the stamps).
        velocity, position : array_like, shape (dof,)
            The measured velocity (m/s) and position (m).
        operator : array_like, shape (dof,), optional
            The operator's force as the device measures it, N (None: estimated).
        fresh : bool
            A state not given before (False: no new state this step).
        limp : bool
            No fresh state within the watchdog: command no force.
        """
        d = self.sample
        d.fresh[0], d.limp[0] = fresh, limp
        if fresh:
            d.stamp[0] = stamp
            d.velocity[:] = velocity
            d.position[:] = position
            d.operator_measured[0] = operator is not None
            if operator is not None:
                d.operator[:] = operator
        self.step_sample(rows)

    def step_sample(self, rows) -> None:
        """:meth:`step_port` on the device state already in :attr:`sample`."""
        self._rows[:] = np.reshape(rows, self._rows.shape)
        self._step(*self._args)

    def step_raw(self, f_op: list[float], rows: list[list[float]]) -> RawStep:
        """:meth:`step` on plain lists, for drivers that record many steps.

        Returns
        -------
        tuple
            ``(y, received, gain, direction, alpha, energy, energy_uncontrolled, braked)``:
            the damping force on link ``i`` is ``gain[i]·direction`` (N), i.e.
            ``α_i·y``, or, while the hub is held, its share of the holding force.
            ``received`` is the list of the held per-link force rows.
        """
        self._f_op[:] = f_op
        self._rows[:] = rows
        self._step(*self._args)
        w = self.work
        return (w.output.tolist(), self.state.forces.tolist(), w.gain.tolist(),
                w.direction.tolist(), w.alpha.tolist(), float(self.state.energy[0]),
                float(w.energy_uncontrolled[0]), bool(w.braked[0]))
