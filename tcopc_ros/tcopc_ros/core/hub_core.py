"""One hub step: the hub model, the centralized observer and the distributed controller.

:class:`HubCore` is what every driver runs once per sampling period: the
offline simulator (both engines) and the ROS 2 ``hub_node``. It owns the hub
state and all energy accounting; time enters only as the step count (the
hub's own discrete time), never as wall-clock time.

The arithmetic is done on Python floats (the signals are a handful of
numbers per step, where NumPy's per-call overhead would dominate);
:meth:`HubCore.step` wraps the result in NumPy arrays, :meth:`HubCore.step_raw`
returns the plain lists for drivers that record thousands of steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isfinite
from operator import mul

import numpy as np

from .controller import ControllerConfig
from .damping import (
    BRAKE,
    FORCE_MARGIN,
    force_bound_link,
    force_bound_total,
    force_limited_links,
    reserve_target,
    solve_exact_total_damping,
    solve_explicit_total_damping,
    solve_link_damping_exact,
    solve_reserve_damping,
)
from .hub import ImplicitEulerHub
from .ports import energy_limited_scale
from .robust import error_box, robust_hold_force, solve_robust_damping
from .sensing import VelocitySensing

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
    """

    def __init__(self, hub: ImplicitEulerHub, config: ControllerConfig, dof: int = 1,
                 device: ImplicitEulerHub | None = None,
                 device_xi: float | None = None,
                 sensing: VelocitySensing | None = None,
                 device_force_max: float = math.inf) -> None:
        self.hub = hub
        self.config = config
        self.dof = int(dof)
        m = config.n_nodes
        self._m = m
        self._x = [0.0] * self.dof
        self._v = [0.0] * self.dof
        self.energy = 0.0
        self._link_energy = [0.0] * m
        self._dissipated = [0.0] * m
        self.operator_work = 0.0
        self._held = [[0.0] * self.dof for _ in range(m)]
        self.steps = 0
        #: Received force rows rejected as non-finite (the link's last value was held).
        self.rejected_forces = 0
        #: Steps whose operator force was non-finite (zero force applied instead).
        self.rejected_operator = 0
        self._weights = [float(w) for w in config.weights]
        self._alpha_max = [float(a) for a in config.alpha_max]
        self._c_max = config.total_damping_max
        # controller.force_max: this step's damping bound from each link's force limit
        self._force_max = [float(f) for f in config.force_max]
        self._force_limited = config.force_limited
        # controller.energy_reserve: tcopc's dissipation ahead of a deficit
        self._reserve, self._reserve_power = config.energy_reserve, config.reserve_power
        # bound_policy "redistribute": the bounded Q-optimal split (None: "carry", c·w)
        splitter = config.bounded_split
        self._split = splitter.split if splitter is not None else None
        if splitter is not None:
            # a held hub (c = ∞) is shared by the unbounded links; bounded ones sit at α_max
            self._brake_gain = splitter.brake_shares
            self._brake_alpha = [a if isfinite(a) else math.inf for a in self._alpha_max]
        else:
            self._brake_gain = self._weights
            self._brake_alpha = [math.inf] * m
        self._dt = hub.dt
        self._d = hub.feedthrough
        model = hub.model
        self._m_over_dt = model.mass / hub.dt
        self._k = model.stiffness
        self._xi = config.xi
        self._exact = config.solver == "exact"
        self._kind = config.kind
        # the hub ends of the tdpn / wave channels (docs/method.md §6)
        self._ported = config.ported
        self.message_width = self.dof + 1 if self._ported else self.dof
        if self._ported:
            self._held = [[0.0] * self.message_width for _ in range(m)]
        self._forces = [[0.0] * self.dof for _ in range(m)]
        #: tdpn: energy that entered / left each channel at the hub's port, J
        self.port_energy_in = [0.0] * m
        self.port_energy_out = [0.0] * m
        #: wave: returned-wave energy output by the hub's reconstruction, J
        self.wave_energy_used = [0.0] * m
        self._wave_b = [float(b) for b in config.wave_impedance]
        self._wave_root = [math.sqrt(2.0 * b) for b in self._wave_b]
        self._wave_used = [[0.0] * self.dof for _ in range(m)]
        self._share_xi = config.hub_index == "share"
        self._outgoing = [[0.0] * self.message_width for _ in range(m)]
        # hub.model_error / velocity sensing: the device that moves is apart from what the
        # controller knows; it renders the damping force the controller commands
        # (gain·direction, from the believed prediction), and the observer measures its output
        self.device = device if device is not None else hub
        self._sensing = sensing
        # the device's true velocity (the controller's own, self._v, is the measured one)
        self._v_dev = self._v
        # hub.force_max: the device renders at most this force of what it is asked
        self._render_max = float(device_force_max)
        if not self._render_max > 0.0:
            raise ValueError(f"device_force_max must be > 0 N, not {device_force_max!r}")
        #: energy of the force the device was asked for but did not render, J (Σ ΔT (F_rendered
        #: − F)ᵀy: counted in :attr:`energy`)
        self.saturation_energy = 0.0
        #: steps at which the device's force limit bound
        self.saturated_steps = 0
        self._device_apart = (device is not None and device is not hub) or sensing is not None \
            or self._render_max < math.inf
        dev = self.device.model
        self._d_dev, self._m_over_dt_dev = self.device.feedthrough, dev.mass / hub.dt
        self._mass_dev, self._k_dev = dev.mass, dev.stiffness
        self._xi_dev = float(device_xi) if device_xi is not None else self._xi
        #: the device's true closed-loop energy minus the observed one, J: the observer
        #: credits its believed index ξ and counts the measured output ŷ, the device has its
        #: own index and true output y (Σ ΔT (ξ_dev yᵀy − ξ ŷᵀŷ + (Σu + F)ᵀ(y − ŷ)))
        self.index_gap_energy = 0.0
        # hub.model_error_bound: tcopc's exact solve for every hub within the error box
        self._robust = config.robust
        self._box = error_box(model.mass, model.damping, model.stiffness, hub.dt,
                              config.model_error_bound) if self._robust else None
        #: steps at which no damping the robust solve tried kept the bound ≥ 0 (carried)
        self.robust_misses = 0
        # controller.tank_capacity: the observers' energy kept in a tank (docs/method.md §7.4)
        self._tanked = config.tanked
        self._tank = config.tank_capacity
        self._link_tanks = [w * self._tank for w in self._weights]
        #: energy vented by the tank (tcopc: the observer's; tdpa: every link's), J
        self.tank_vented = 0.0
        self._observer_vented = 0.0     # tcopc: the part the observed energy lost
        # dof = 1 with the exact solver is the common case; a scalar kernel
        # computes it bit-for-bit like the general one, about 3x faster.
        self._scalar = self.dof == 1 and self._exact and self._kind in ("tcopc", "none") \
            and not self._device_apart and not self._robust

    # ------------------------------------------------------------- state views
    @property
    def position(self) -> np.ndarray:
        """Hub position, m."""
        return np.array(self._x)

    def position_list(self) -> list[float]:
        """Hub position as a plain list (for per-step drivers), m."""
        return list(self._x)

    def dissipated_list(self) -> list[float]:
        """Cumulative dissipated energy per link as a plain list, J."""
        return list(self._dissipated)

    @property
    def velocity(self) -> np.ndarray:
        """Hub velocity (the device's true one), m/s."""
        return np.array(self._v_dev)

    @property
    def link_energy(self) -> np.ndarray:
        """Per-link observed energy ``ΔT Σ u'_iᵀy``, J (kept by ``tdpa`` only; zeros otherwise)."""
        return np.array(self._link_energy)

    @property
    def dissipated(self) -> np.ndarray:
        """Cumulative dissipated energy per link, J."""
        return np.array(self._dissipated)

    @property
    def held_forces(self) -> np.ndarray:
        """Last valid received force per link (decoded for ``tdpn``/``wave``), N."""
        return np.array(self._forces if self._ported else self._held)

    def outgoing(self) -> list[list[float]]:
        """What the last step sends on each link (shape (M, message width)).

        ``y`` on every link for ``tcopc``/``tdpa``/``none``; ``[y, E_in]`` (the energy that
        has entered the channel at the hub's port, J) for ``tdpn``; ``[u, E_u]`` (the forward
        wave and its cumulative energy, J) for ``wave``.
        """
        if self._ported:
            return [list(row) for row in self._outgoing]
        return [list(self._v) for _ in range(self._m)]

    def hub_energy(self) -> float:
        """Stored energy of the (simulated) hub ``½ m vᵀv + ½ k xᵀx``, J."""
        return 0.5 * self._mass_dev * sum(v * v for v in self._v_dev) + 0.5 * self._k_dev * sum(
            x * x for x in self._x)

    @property
    def true_energy(self) -> float:
        """The closed-loop energy counted with the simulated hub's own index and true
        velocity, J (equal to :attr:`energy` without ``hub.model_error``, sensing or a tcopc
        tank: the energy a tank vented was the network's)."""
        return self.energy + self.index_gap_energy + self._observer_vented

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
        f_op = np.asarray(operator_force, dtype=float).reshape(self.dof).tolist()
        rows = np.asarray(forces, dtype=float).reshape(self._m, self.message_width).tolist()
        y, received, gain, direction, alpha, energy, energy_unc, braked = self.step_raw(f_op, rows)
        received_arr = np.array(received)
        return HubStep(
            output=np.array(y), forces_received=received_arr,
            forces_modified=received_arr + np.outer(gain, direction), alpha=np.array(alpha),
            energy=energy, energy_uncontrolled=energy_unc, hub_energy=self.hub_energy(),
            operator_work=self.operator_work, dissipated=np.array(self._dissipated),
            braked=braked)

    def step_raw(self, f_op: list[float], rows: list[list[float]]) -> RawStep:
        """:meth:`step` on plain lists, for drivers that record many steps.

        Returns
        -------
        tuple
            ``(y, received, gain, direction, alpha, energy, energy_uncontrolled, braked)``:
            the damping force on link ``i`` is ``gain[i]·direction`` (N), i.e.
            ``α_i·y``, or, while the hub is held, ``w_i·p_F/d``. ``received`` is
            a list of the held per-link rows; callers must not modify it.
        """
        if not isfinite(sum(f_op)):
            self.rejected_operator += 1
            f_op = [0.0] * self.dof
        if self._scalar:
            return self._step_scalar(f_op, rows)
        m, dt, d = self._m, self._dt, self._d
        held = self._held
        for i in range(m):
            row = rows[i]
            # A non-finite entry (or an absurd row whose sum overflows) is a lost sample.
            if isfinite(sum(row)):
                held[i] = list(row)
            else:
                self.rejected_forces += 1
        if self._ported:
            held = self._decode(held)
        f_sum = [sum(col) for col in zip(*held)]
        m_over_dt, k = self._m_over_dt, self._k
        free = [d * (m_over_dt * v - k * x + fo - fs)
                for v, x, fo, fs in zip(self._v, self._x, f_op, f_sum)]

        if self._exact:
            alpha, y, gain, direction, braked = self._solve_exact(free, f_sum, held, f_op)
        else:
            alpha, y, gain, direction, braked = self._solve_explicit(f_sum, held)
        if self._device_apart:
            # the device's own response to the commanded damping force Σgain·direction
            total_gain, d_dev = sum(gain), self._d_dev
            asked = force = [fs + total_gain * u for fs, u in zip(f_sum, direction)]
            scale = self._render_scale(asked)
            if scale < 1.0:     # hub.force_max: the device renders the force scaled down
                force = [scale * f for f in asked]
                moved = [d_dev * (self._m_over_dt_dev * v - self._k_dev * x + fo - f)
                         for v, x, fo, f in zip(self._v_dev, self._x, f_op, force)]
            else:   # the same with the force as asked, in the order the model-error runs used
                moved = [d_dev * (self._m_over_dt_dev * v - self._k_dev * x + fo - fs)
                         - d_dev * total_gain * u
                         for v, x, fo, fs, u in zip(self._v_dev, self._x, f_op, f_sum,
                                                    direction)]
            sensed = moved if self._sensing is None else \
                self._sensing.measured(moved, self.steps)
            # this step's true output and the measured one the observer counts
            true_y = moved if self._exact else self._v_dev
            if self._exact:
                y = sensed
            self.index_gap_energy += dt * (
                self._xi_dev * sum(map(mul, true_y, true_y)) - self._xi * sum(map(mul, y, y))
                + sum(f * (t - s) for f, t, s in zip(force, true_y, y)))

        y2 = sum(map(mul, y, y))
        energy_unc = self.energy + dt * (self._xi * y2 + sum(map(mul, f_sum, y)))
        dir_y = sum(map(mul, direction, y))
        link_energy, dissipated = self._link_energy, self._dissipated
        kind = self._kind
        credit = self._xi * y2 if self._share_xi else 0.0
        # hub.force_max: each link's observer counts its share of the rendered force
        rendered = self._device_apart and scale < 1.0
        dissipated_power = 0.0
        for i in range(m):
            dp = gain[i] * dir_y
            if kind != "wave":      # wave: b·y is the wave transform, not a dissipation
                dissipated[i] += dt * dp
            if kind in ("tdpa", "tdpn"):
                power = sum(map(mul, held[i], y)) + dp
                if rendered:    # hub.force_max: the link's share of the rendered force
                    power = scale * power
            if kind == "tdpa":      # the per-link energies are tdpa's observers
                link_energy[i] += dt * (power + self._weights[i] * credit)
            elif kind == "tdpn":    # the hub port's energy in / out of channel i
                if power > 0.0:
                    self.port_energy_in[i] += dt * power
                else:
                    self.port_energy_out[i] -= dt * power
            dissipated_power += dp
        self.energy = energy_unc + dt * dissipated_power
        if rendered:
            # the observer counts the force the device rendered: the part it did not render
            shortfall = dt * (scale - 1.0) * sum(map(mul, asked, y))
            self.saturation_energy += shortfall
            self.saturated_steps += 1
            self.energy += shortfall
        if self._tanked:
            self._vent(link_energy)
        if self._ported:
            self._encode(y)

        if self._device_apart:
            new_v = moved
            self._v_dev = moved
        elif self._exact:
            new_v = y
        else:
            total_gain = sum(gain)
            new_v = [f - d * total_gain * u for f, u in zip(free, direction)]
        self.operator_work += dt * sum(map(mul, f_op, new_v))
        self._x = [x + dt * v for x, v in zip(self._x, new_v)]
        if self._device_apart:
            self._v = sensed
        else:
            self._v = self._v_dev = new_v
        self.steps += 1
        return y, held, gain, direction, alpha, self.energy, energy_unc, braked

    def _render_scale(self, force: list[float]) -> float:
        """``hub.force_max``: the factor the device scales the asked force by (1: renders it)."""
        if self._render_max == math.inf:
            return 1.0
        size = math.sqrt(sum(map(mul, force, force)))
        return self._render_max / size if size > self._render_max else 1.0

    def _vent(self, link_energy: list[float]) -> None:
        """The energy tank: the observer's energy (tcopc; each link's for tdpa, capacity
        ``w_i·E_max``) kept at most its capacity, the surplus counted in
        :attr:`tank_vented`."""
        if self._kind == "tdpa":
            for i, cap in enumerate(self._link_tanks):
                if link_energy[i] > cap:
                    self.tank_vented += link_energy[i] - cap
                    link_energy[i] = cap
        elif self.energy > self._tank:
            surplus = self.energy - self._tank
            self.tank_vented += surplus
            self._observer_vented += surplus
            self.energy = self._tank

    # ------------------------------------------------------ tdpn / wave ports
    def _decode(self, held: list[list[float]]) -> list[list[float]]:
        """The force rows of the ported kinds from the held messages (N)."""
        dof, forces = self.dof, self._forces
        if self._kind == "tdpn":
            for i, row in enumerate(held):
                forces[i] = row[:dof]
            return forces
        # wave: the returned wave, reconstructed with at most the energy the node sent,
        # as the force -sqrt(2b)·v (the b·y part is the link's fixed damping b)
        half_dt = 0.5 * self._dt
        for i, row in enumerate(held):
            demand = half_dt * sum(row[k] * row[k] for k in range(dof))
            scale = energy_limited_scale(row[dof], self.wave_energy_used[i], demand)
            self.wave_energy_used[i] += scale * scale * demand
            self._dissipated[i] += (1.0 - scale * scale) * demand
            used = [scale * row[k] for k in range(dof)]
            self._wave_used[i] = used
            root = self._wave_root[i]
            forces[i] = [-root * u for u in used]
        return forces

    def _encode(self, y: list[float]) -> None:
        """This step's outgoing messages of the ported kinds (:meth:`outgoing`)."""
        out = self._outgoing
        if self._kind == "tdpn":
            for i in range(self._m):
                out[i] = list(y) + [self.port_energy_in[i]]
            return
        half_dt = 0.5 * self._dt
        for i in range(self._m):
            root, used = self._wave_root[i], self._wave_used[i]
            wave = [root * yk - uk for yk, uk in zip(y, used)]
            previous = out[i][self.dof]
            out[i] = wave + [previous + half_dt * sum(w * w for w in wave)]

    def _step_scalar(self, f_op: list[float], rows: list[list[float]]) -> RawStep:
        """:meth:`step_raw` for one degree of freedom, exact solver, ``tcopc``/``none``.

        Same operations in the same order as the general path (so the results
        are identical to the last bit; a test checks it), on floats instead of lists.
        """
        dt, d = self._dt, self._d
        held = self._held
        f_sum = 0
        for i, row in enumerate(rows):
            h = row[0]
            if isfinite(h):
                held[i] = [h]
            else:
                self.rejected_forces += 1
                h = held[i][0]
            f_sum += h
        v, x = self._v[0], self._x[0]
        free = d * (self._m_over_dt * v - self._k * x + f_op[0] - f_sum)
        energy = self.energy
        braked = False
        if self._kind == "none":
            gain = alpha = [0.0] * self._m
            y = direction = free
        else:
            p2 = 0 + free * free
            c = self._solve_total(p2, 0 + f_sum * free, self._step_cap(p2))
            if c == BRAKE:
                gain = self._brake_gain
                alpha = self._brake_alpha[:]
                y = 0.0
                direction = free / d
                braked = True
            else:
                y = free * (1.0 / (1.0 + d * c))
                if self._split is None:
                    gain = alpha = [c * w for w in self._weights]
                else:
                    gain = alpha = self._split(c)
                direction = y
        energy_unc = energy + dt * (self._xi * (0 + y * y) + (0 + f_sum * y))
        dir_y = 0 + direction * y
        dissipated = self._dissipated
        dissipated_power = 0.0
        for i, g in enumerate(gain):
            dp = g * dir_y
            dissipated[i] += dt * dp
            dissipated_power += dp
        self.energy = energy_unc + dt * dissipated_power
        if self._tanked:
            self._vent(self._link_energy)
        self.operator_work += dt * (0 + f_op[0] * y)
        self._x = [x + dt * y]
        self._v = self._v_dev = [y]
        self.steps += 1
        return self._v, held, gain, [direction], alpha, self.energy, energy_unc, braked

    # ---------------------------------------------------------------- solvers
    def _solve_exact(self, free, f_sum, held, f_op):
        m, d = self._m, self._d
        kind = self._kind
        if kind == "none":
            return [0.0] * m, free, [0.0] * m, free, False
        p2 = sum(map(mul, free, free))
        if kind == "tcopc":
            cap = self._step_cap(p2)
            c = self._solve_total(p2, sum(map(mul, f_sum, free)), cap)
            if self._robust:
                c, missed = self._solve_robust(c, free, f_sum, f_op, cap)
                # the robust hold, where no damping passes or the solve holds the hub: not
                # with a damping bound (the hold's α is ∞), nor where its force per link
                # would exceed controller.force_max (then the best effort is kept)
                if (missed or c == BRAKE) and self._c_max == math.inf:
                    held = self._robust_hold(free, f_sum, f_op)
                    if held is not None:
                        return held
            if self._split is not None:
                # bound_policy "redistribute": the bounded Q-optimal split of c
                return self._exact_output(c, free, self._brake_gain, self._brake_alpha,
                                          self._split)
            weights = self._weights
        elif kind == "wave":        # the fixed wave damping b_i of every link
            b = self._wave_b
            c = sum(b)
            weights = [bi / c for bi in b]
            return self._exact_output(c, free, weights, [math.inf] * m, lambda total: list(b))
        else:
            link_g = [sum(map(mul, h, free)) for h in held]
            bounds = self._alpha_max
            if self._force_limited:
                p_norm = math.sqrt(p2)
                bounds = [force_bound_link(a, p_norm, d, f)
                          for a, f in zip(bounds, self._force_max)]
            alphas, c = solve_link_damping_exact(self._link_budgets(), link_g, p2, d, bounds)
            alphas, c, shares = force_limited_links(alphas, c, bounds)
            weights = [a / c for a in alphas] if c not in (0.0, BRAKE) else shares
            return self._exact_output(c, free, weights, alphas,
                                      lambda total: [total * w for w in weights])
        return self._exact_output(c, free, weights, [math.inf] * m,
                                  lambda total: [total * w for w in weights])

    def _solve_total(self, p2: float, g: float, cap: float) -> float:
        """tcopc's total damping this step (exact solve), N·s/m.

        Capped by ``cap`` (:meth:`_step_cap`); with ``energy_reserve``, the reserve's solve
        (:func:`~tcopc_ros.core.damping.solve_reserve_damping`).
        """
        d, dt = self._d, self._dt
        if self._reserve <= 0.0:
            return solve_exact_total_damping(self.energy / dt, p2, g, d, self._xi, cap)
        target = reserve_target(self.energy, self._reserve, self._reserve_power, dt) / dt
        return solve_reserve_damping(self.energy / dt, p2, g, d, self._xi, cap, target)

    def _solve_robust(self, c: float, free, f_sum, f_op, cap: float) -> tuple[float, bool]:
        """tcopc's damping for every hub in the error box (:mod:`.robust`), N·s/m, and
        whether it missed (no damping it tried keeps the bound ≥ 0)."""
        c, passed = solve_robust_damping(
            self.energy / self._dt, c, np.array(self._v), np.array(self._x),
            np.array([fo - fs for fo, fs in zip(f_op, f_sum)]), np.array(f_sum),
            np.array(free), self._d, self._box, self._dt, self._xi, cap)
        self.robust_misses += not passed
        return c, not passed

    def _robust_hold(self, free, f_sum, f_op):
        """``(alpha, y, gain, direction, braked)`` of a hold robust to the model's error: the
        total force on the hub is :func:`~.robust.robust_hold_force`, the controller's part
        of it shared by the hold's weights; None where that part exceeds a link's
        ``controller.force_max``. The hub moves (``y ≠ 0``) and the controller's force need
        not dissipate (it may lower what over-pushing nodes apply); the step's energy does
        not fall for any hub in the box."""
        hold = np.empty(self.dof)
        robust_hold_force(np.array(self._v), np.array(self._x), np.array(f_op), self._box,
                          hold)
        gain = self._brake_gain
        total, d = sum(gain), self._d
        direction = [(h - fs) / total for h, fs in zip(hold.tolist(), f_sum)]
        if self._force_limited:
            size = math.sqrt(sum(map(mul, direction, direction)))
            if any(g * size > f * (1.0 - FORCE_MARGIN) for g, f in zip(gain, self._force_max)):
                return None
        y = [f - d * total * u for f, u in zip(free, direction)]
        return self._brake_alpha[:], y, gain, direction, True

    def _step_cap(self, p2: float) -> float:
        """tcopc's largest total damping this step: ``c_max``, lowered by ``force_max`` to
        the largest total whose split keeps every damping force within it, N·s/m."""
        if self._force_limited:
            return force_bound_total(self._c_max, math.sqrt(p2), self._d, self._weights,
                                     self._force_max)
        return self._c_max

    def _exact_output(self, c, free, brake_gain, brake_alpha, split):
        """``(alpha, y, gain, direction, braked)`` of an exact step with total damping ``c``."""
        if c == BRAKE:
            # Infinite damping holds the hub (y = 0); the damping force is the
            # finite limit of c·y, i.e. p_F/d, shared by the weights.
            d = self._d
            return brake_alpha[:], [0.0] * self.dof, brake_gain, [f / d for f in free], True
        scale = 1.0 / (1.0 + self._d * c)
        y = [f * scale for f in free]
        alpha = split(c)
        return alpha, y, alpha, y, False

    def _solve_explicit(self, f_sum, held):
        m, dt = self._m, self._dt
        y = self._v
        y2 = sum(map(mul, y, y))
        if self._kind == "none":
            alpha = [0.0] * m
        elif self._kind == "tcopc":
            e_obs = self.energy / dt + self._xi * y2 + sum(map(mul, f_sum, y))
            c = solve_explicit_total_damping(e_obs, y2)
            if self._split is not None:
                # bound_policy "redistribute": the bounded Q-optimal split (total ≤ Σα_max)
                alpha = self._split(c)
            else:
                # The paper's weighted pseudo-inverse; with a broadcast output it equals
                # c·w (the tests check this against weighted_pseudo_inverse), each link
                # clipped at its bound.
                alpha = [min(c * w, a_max) for w, a_max in zip(self._weights, self._alpha_max)]
        elif self._kind == "wave":
            alpha = list(self._wave_b)
        else:
            alpha = [min(solve_explicit_total_damping(e + sum(map(mul, h, y)), y2), a_max)
                     for e, h, a_max in zip(self._link_budgets(), held, self._alpha_max)]
        return alpha, y, alpha, y, False

    def _link_budgets(self) -> list[float]:
        """Each link observer's energy before the step divided by ΔT, W.

        ``tdpa``: the link's own energy; ``tdpn``: the node port's input energy as received
        minus the energy that has left the channel at the hub's port.
        """
        dt = self._dt
        if self._kind == "tdpn":
            dof = self.dof
            reserve = self.config.tdpn_reserve
            return [((row[dof] + reserve) - out) / dt
                    for row, out in zip(self._held, self.port_energy_out)]
        return [e / dt for e in self._link_energy]
