"""One hub step: the hub model, the centralized observer and the distributed controller.

:class:`HubCore` is what both drivers run every sampling period: the offline
simulator and the ROS 2 ``hub_node``. It owns the hub state and all energy
accounting; time enters only as the step index (the hub's own discrete time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .controller import ControllerConfig
from .damping import (BRAKE, solve_exact_total_damping, solve_explicit_total_damping,
                      solve_link_damping_exact)
from .hub import ImplicitEulerHub

__all__ = ["HubStep", "HubCore"]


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
        What the energy would have been with no damping this step, J.
    hub_energy : float
        Stored energy of the hub, J.
    operator_work : float
        Cumulative work of the operator on the hub, J.
    dissipated : ndarray, shape (M,)
        Cumulative energy dissipated per link, J.
    braked : bool
        True when the controller held the hub (infinite damping).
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
        The discretized hub (its ``dt`` is the step).
    config : ControllerConfig
        Stabilizer, solver, Q, ξ and damping bounds.
    dof : int
        Degrees of freedom of the exchanged signals.
    """

    def __init__(self, hub: ImplicitEulerHub, config: ControllerConfig, dof: int = 1) -> None:
        self.hub = hub
        self.config = config
        self.dof = int(dof)
        m = config.n_nodes
        self.position = np.zeros(self.dof)
        self.velocity = np.zeros(self.dof)
        self.energy = 0.0
        self.link_energy = np.zeros(m)
        self.dissipated = np.zeros(m)
        self.operator_work = 0.0
        self.held_forces = np.zeros((m, self.dof))
        self.steps = 0

    # ------------------------------------------------------------------ inputs
    def hold(self, forces: np.ndarray) -> np.ndarray:
        """Replace missing (non-finite) rows with the last valid sample of that link."""
        forces = np.asarray(forces, dtype=float).reshape(self.config.n_nodes, self.dof)
        good = np.all(np.isfinite(forces), axis=1)
        self.held_forces[good] = forces[good]
        return self.held_forces.copy()

    # -------------------------------------------------------------------- step
    def step(self, operator_force: np.ndarray, forces: np.ndarray) -> HubStep:
        """Advance the hub by one sampling period.

        Parameters
        ----------
        operator_force : ndarray, shape (dof,)
            Force of the operator on the hub, N.
        forces : ndarray, shape (M, dof)
            Latest force of each node as received at the hub, N; a row of NaN
            means "no valid sample": the link's previous value is held.

        Returns
        -------
        HubStep
        """
        cfg = self.config
        dt = self.hub.dt
        f_op = np.asarray(operator_force, dtype=float).reshape(self.dof)
        received = self.hold(forces)
        f_sum = received.sum(axis=0)
        d = self.hub.feedthrough
        prediction = self.hub.prediction(self.position, self.velocity)
        free = prediction + d * (f_op - f_sum)
        energy_prev = self.energy

        if cfg.solver == "exact":
            alpha, output, damping_forces, braked = self._exact(free, f_sum, received, d)
        else:
            alpha, output, damping_forces, braked = self._explicit(received, f_sum)

        y2 = float(output @ output)
        self.energy = energy_prev + dt * (cfg.xi * y2 + float(f_sum @ output)
                                          + float(damping_forces.sum(axis=0) @ output))
        energy_uncontrolled = energy_prev + dt * (cfg.xi * y2 + float(f_sum @ output))
        self.link_energy += dt * (received @ output + (damping_forces @ output))
        self.dissipated += dt * (damping_forces @ output)

        total_force = f_op - f_sum - damping_forces.sum(axis=0)
        if cfg.solver == "exact":
            new_velocity = output
        else:
            new_velocity = prediction + d * total_force
        self.operator_work += dt * float(f_op @ new_velocity)
        self.position, self.velocity = self.hub.advance(self.position, new_velocity)
        self.steps += 1
        return HubStep(
            output=output.copy(),
            forces_received=received,
            forces_modified=received + damping_forces,
            alpha=alpha,
            energy=self.energy,
            energy_uncontrolled=energy_uncontrolled,
            hub_energy=self.hub.energy(self.position, self.velocity),
            operator_work=self.operator_work,
            dissipated=self.dissipated.copy(),
            braked=braked,
        )

    # ---------------------------------------------------------------- solvers
    def _exact(self, free, f_sum, received, d):
        cfg = self.config
        dt = self.hub.dt
        m = cfg.n_nodes
        p2 = float(free @ free)
        if cfg.kind == "none":
            return np.zeros(m), free.copy(), np.zeros((m, self.dof)), False
        if cfg.kind == "tcopc":
            c = solve_exact_total_damping(self.energy / dt, p2, float(f_sum @ free), d, cfg.xi,
                                          cfg.total_damping_max)
            weights = cfg.weights
        else:
            alphas, c = solve_link_damping_exact(
                (self.link_energy / dt).tolist(), (received @ free).tolist(), p2, d,
                cfg.alpha_max.tolist())
            weights = np.asarray(alphas) / c if c not in (0.0, BRAKE) else np.full(m, 1.0 / m)
        if c == BRAKE:
            # Infinite damping: the hub is held, y = 0; the damping force is the
            # finite limit c·y → p_F/d, shared by the weights.
            damping_forces = np.outer(weights, free / d)
            return np.full(m, math.inf), np.zeros(self.dof), damping_forces, True
        output = free / (1.0 + d * c)
        alpha = c * weights
        return alpha, output, np.outer(alpha, output), False

    def _explicit(self, received, f_sum):
        cfg = self.config
        dt = self.hub.dt
        m = cfg.n_nodes
        output = self.velocity.copy()
        y2 = float(output @ output)
        if cfg.kind == "none":
            alpha = np.zeros(m)
        elif cfg.kind == "tcopc":
            e_obs = self.energy / dt + cfg.xi * y2 + float(f_sum @ output)
            c = solve_explicit_total_damping(e_obs, y2)
            # The paper's weighted pseudo-inverse; with a broadcast output it
            # equals c·w (checked in the tests against weighted_pseudo_inverse).
            alpha = np.minimum(c * cfg.weights, cfg.alpha_max)
        else:
            e_obs = self.link_energy / dt + received @ output
            alpha = np.array([solve_explicit_total_damping(float(e), y2) for e in e_obs])
            alpha = np.minimum(alpha, cfg.alpha_max)
        return alpha, output, np.outer(alpha, output), False
