"""The hub step over many runs at once: a vectorized twin of the core's ``HubCore``.

:class:`HubBatch` holds K hubs (one per run; their models, Q, ξ and bounds may
differ, their controller kind, solver and bound policy may not) and advances
them together with NumPy, repeating :meth:`HubCore.step_raw`'s general path —
the same floating-point operations in the same order, the damping solves
through the vectorized twins in :mod:`tcopc_ros.core.damping` and
:func:`~tcopc_ros.core.weights.water_fill_many` — so every run gets the bits the
single-run engine gets (``test_sim_batch.py`` checks it step by step). Where a
twin would not pay (the bounded split of a full Q, a bisection fallback) the
scalar core function is called for the runs concerned.

Arrays have the run axis first: ``(K,)``, ``(K, dof)``, ``(K, M)``, ``(K, M, dof)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core.controller import ControllerConfig
from ..core.damping import (
    BRAKE,
    _where_min,
    solve_exact_total_damping_many,
    solve_explicit_total_damping_many,
    solve_link_damping_exact_many,
)
from ..core.hub import ImplicitEulerHub
from ..core.weights import water_fill_many
from .metrics import row_dot

__all__ = ["HubBatch", "kernel_key"]


def kernel_key(config: ControllerConfig) -> tuple:
    """What runs stepped by one :class:`HubBatch` must share: kind, solver, bound policy.

    Under ``redistribute`` also whether Q is diagonal (the split's algorithm).
    """
    diagonal = config.bounded_split.diagonal if config.bounded_split is not None else None
    return (config.kind, config.solver, config.bound_policy, diagonal)


def _sum_nodes(values: np.ndarray) -> np.ndarray:
    """``Σ_i values[:, i]`` from 0, node by node (Python's ``sum`` order)."""
    out = 0.0 + values[:, 0]
    for i in range(1, values.shape[1]):
        out = out + values[:, i]
    return out


class HubBatch:
    """K hubs with their observers and controllers, stepped together.

    Parameters
    ----------
    hubs : sequence of ImplicitEulerHub
        One per run, all with the same ``dt``.
    configs : sequence of ControllerConfig
        One per run, all with the same :func:`kernel_key` and node count.
    dof : int
    """

    def __init__(self, hubs: Sequence[ImplicitEulerHub], configs: Sequence[ControllerConfig],
                 dof: int) -> None:
        keys = {kernel_key(c) for c in configs}
        if len(keys) != 1 or len({h.dt for h in hubs}) != 1:
            raise ValueError("HubBatch: runs must share the controller kind, solver, bound "
                             "policy and dt")
        self.kind, self.solver, self.policy, _ = keys.pop()
        k, m = len(configs), configs[0].n_nodes
        self.dof, self.m = int(dof), m
        self.dt = hubs[0].dt
        self.d = np.array([h.feedthrough for h in hubs])
        self.m_over_dt = np.array([h.model.mass / h.dt for h in hubs])
        self.k = np.array([h.model.stiffness for h in hubs])
        self.mass = np.array([h.model.mass for h in hubs])
        self.xi = np.array([c.xi for c in configs])
        self.c_max = np.array([c.total_damping_max for c in configs])
        self.w = np.array([c.weights for c in configs])
        self.alpha_max = np.array([c.alpha_max for c in configs])
        self.splitters = [c.bounded_split for c in configs]
        redistribute = self.policy == "redistribute"
        self.total_max = np.array([s.total_max for s in self.splitters]) if redistribute \
            else None
        self.diagonal = redistribute and self.splitters[0].diagonal
        self.brake_gain = np.array([s.brake_shares for s in self.splitters]) if redistribute \
            else self.w
        self.brake_alpha = np.where(np.isfinite(self.alpha_max), self.alpha_max, BRAKE) \
            if redistribute else np.full((k, m), BRAKE)
        self.x = np.zeros((k, dof))
        self.v = np.zeros((k, dof))
        self.energy = np.zeros(k)
        self.link_energy = np.zeros((k, m))
        self.dissipated = np.zeros((k, m))
        self.operator_work = np.zeros(k)
        self.held = np.zeros((k, m, dof))
        #: per-run arrays (run axis first), selected together by :meth:`select`
        self._per_run = ["d", "m_over_dt", "k", "mass", "xi", "c_max", "w", "alpha_max",
                         "brake_gain", "brake_alpha", "x", "v", "energy", "link_energy",
                         "dissipated", "operator_work", "held"]
        if redistribute:
            self._per_run.append("total_max")

    def select(self, keep: np.ndarray) -> None:
        """Keep only the runs ``keep`` (indices or a boolean mask), in that order."""
        for name in self._per_run:
            setattr(self, name, getattr(self, name)[keep])
        idx = np.arange(len(self.splitters))[keep]
        self.splitters = [self.splitters[i] for i in idx]

    # ---------------------------------------------------------------------- step
    def step(self, f_op: np.ndarray, rows: np.ndarray):
        """Advance every run by one period (:meth:`HubCore.step_raw` over the runs).

        Parameters
        ----------
        f_op : ndarray, shape (K, dof)
            Operator forces, N (finite).
        rows : ndarray, shape (K, M, dof)
            Latest force of each node as received, N; a row with a non-finite entry
            holds the link's previous value.

        Returns
        -------
        y, gain, direction, alpha, braked
            ``(K, dof)``, ``(K, M)``, ``(K, dof)``, ``(K, M)``, ``(K,)``: as in
            :meth:`HubCore.step_raw`; the state (``energy``, ``x``, ``v``,
            ``dissipated``, ``operator_work``, ``held``) is updated in place.
        """
        dt = self.dt
        d = self.d[:, None]
        with np.errstate(all="ignore"):
            ok = np.isfinite(row_dot(rows, np.ones_like(rows)))
            held = np.where(ok[..., None], rows, self.held)
            self.held = held
            f_sum = _sum_nodes(held)
            free = d * (self.m_over_dt[:, None] * self.v - self.k[:, None] * self.x + f_op
                        - f_sum)
            if self.solver == "exact":
                alpha, y, gain, direction, braked = self._solve_exact(free, f_sum, held)
            else:
                alpha, y, gain, direction, braked = self._solve_explicit(f_sum, held)
            y2 = row_dot(y, y)
            energy_unc = self.energy + dt * (self.xi * y2 + row_dot(f_sum, y))
            dir_y = row_dot(direction, y)
            dp = gain * dir_y[:, None]
            self.dissipated = self.dissipated + dt * dp
            self.link_energy = self.link_energy + dt * (row_dot(held, y[:, None, :]) + dp)
            self.energy = energy_unc + dt * _sum_nodes(dp)
            if self.solver == "exact":
                new_v = y
            else:
                total_gain = _sum_nodes(gain)
                new_v = free - d * total_gain[:, None] * direction
            self.operator_work = self.operator_work + dt * row_dot(f_op, new_v)
            self.x = self.x + dt * new_v
            self.v = new_v
        return y, gain, direction, alpha, braked

    def _split(self, c: np.ndarray, active: np.ndarray) -> np.ndarray:
        """α for the totals ``c`` (K,): ``c·w`` (carry) or the bounded split (redistribute)."""
        alpha = c[:, None] * self.w
        if self.policy != "redistribute":
            return alpha
        bounds = self.alpha_max
        fits = np.all(alpha <= bounds, axis=1)
        full = ~fits & (c >= self.total_max)
        alpha = np.where(full[:, None], bounds, alpha)
        rest = np.nonzero(active & ~fits & ~full)[0]
        if rest.size:
            if self.diagonal:
                alpha[rest] = water_fill_many(c[rest], self.w[rest].T, bounds[rest].T).T
            else:
                for j in rest:
                    alpha[j] = self.splitters[j].split(float(c[j]))
        return alpha

    def _exact_output(self, c, free, brake_gain, brake_alpha, alpha_finite):
        braked = c == BRAKE
        scale = 1.0 / (1.0 + self.d * c)
        y_free = free * scale[:, None]
        y = np.where(braked[:, None], 0.0, y_free)
        direction = np.where(braked[:, None], free / self.d[:, None], y_free)
        alpha = np.where(braked[:, None], brake_alpha, alpha_finite)
        gain = np.where(braked[:, None], brake_gain, alpha_finite)
        return alpha, y, gain, direction, braked

    def _solve_exact(self, free, f_sum, held):
        k, m = self.w.shape
        if self.kind == "none":
            zeros = np.zeros((k, m))
            return zeros, free, zeros, free, np.zeros(k, dtype=bool)
        p2 = row_dot(free, free)
        e = self.energy / self.dt
        if self.kind == "tcopc":
            c = solve_exact_total_damping_many(e, p2, row_dot(f_sum, free), self.d, self.xi,
                                               self.c_max)
            return self._exact_output(c, free, self.brake_gain, self.brake_alpha,
                                      self._split(c, c != BRAKE))
        link_g = row_dot(held, free[:, None, :])
        alphas, c = solve_link_damping_exact_many((self.link_energy / self.dt).T, link_g.T,
                                                  p2, self.d, self.alpha_max.T)
        shared = (c != 0.0) & (c != BRAKE)
        weights = np.where(shared[:, None], alphas.T / c[:, None], 1.0 / m)
        return self._exact_output(c, free, weights, np.full((k, m), BRAKE),
                                  c[:, None] * weights)

    def _solve_explicit(self, f_sum, held):
        k, m = self.w.shape
        y = self.v
        y2 = row_dot(y, y)
        if self.kind == "none":
            alpha = np.zeros((k, m))
        elif self.kind == "tcopc":
            e_obs = self.energy / self.dt + self.xi * y2 + row_dot(f_sum, y)
            c = solve_explicit_total_damping_many(e_obs, y2)
            if self.policy == "redistribute":
                alpha = self._split(c, np.ones(k, dtype=bool))
            else:
                alpha = _where_min(c[:, None] * self.w, self.alpha_max)
        else:
            e_link = self.link_energy / self.dt + row_dot(held, y[:, None, :])
            alpha = _where_min(solve_explicit_total_damping_many(e_link, y2[:, None]),
                               self.alpha_max)
        return alpha, y, alpha, y, np.zeros(k, dtype=bool)
