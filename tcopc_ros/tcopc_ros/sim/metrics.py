"""Figures of merit of a run: pure functions over arrays (no scenario, no I/O).

Shared by the offline summary (:mod:`.summary`, ``tcopc_sim``), the batch
engine (:mod:`.batch`) and the analysis of recorded runs (``tcopc_analyze``),
so the three report the same quantities with the same definitions
(docs/cli.md, ``summary.json``). Notation per step ``n`` (N steps): hub output
``y`` (m/s), hub position ``x`` (m), node ``i``'s force as received at the hub
``u_i`` (held when a sample is missing), after the controller ``u'_i = u_i + α_i y``
(N; while the hub is held, ``α_i = ∞`` and ``u'_i − u_i`` is the finite holding
force ``w_i p_F/d``), the force node ``i`` sent (before the backward delay)
``f_i``, and its follower's position ``x_i`` (m). ``rms(v) = √(Σ_n |v[n]|²/N)``
with ``|·|`` the Euclidean norm over the degrees of freedom.

- **braked fraction**: share of the steps at which the hub was held;
- **force distortion** of node ``i``: ``rms(u'_i − u_i)/rms(u_i)`` — how much the
  controller changed the force the hub applies, relative to the force itself
  (held steps included with their holding force); 0 when both are 0, undefined
  (NaN, ``null`` in JSON) when ``rms(u_i) = 0 < rms(u'_i − u_i)``;
- **synchronization error** of node ``i``: ``rms(x − x_i)``, m (at the same step,
  delays included), and the worst node;
- **transparency error**: ``rms(Σ_i u'_i − Σ_i f_i)``, N — the force the network
  applies to the hub (what the operator feels through it) against the force the
  environments exert at that instant, undelayed; relative: divided by
  ``rms(Σ_i f_i)`` (0 when both are 0, NaN when only the latter is);
- **energy flow** ``E_i[n] = Σ_{k≤n} ΔT·P_i[k]`` and **power** ``P_i[n] = u'_iᵀy``
  of node ``i``: final and minimum ``E_i`` (J) and peak ``|P_i|`` (W).

Every rms is computed from running sums of squares (:class:`SquareSums` and the
``*_from_sums`` functions), so an engine that never stores trajectories (the batch
engine) accumulates the same sums and calls the same finishing functions. Sums
over the degrees of freedom run left to right (:func:`row_dot`), which any engine
can repeat bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["row_dot", "braked_fraction", "rms_from_sum", "ratio_or_nan", "force_distortion",
           "force_distortion_from_sums", "sync_error", "transparency_error", "node_power",
           "node_energy", "energy_flow_stats", "channel_energy_min", "square_sums", "node_sum"]


def row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``Σ_k a[..., k]·b[..., k]`` over the last axis, summed left to right from 0.

    The order of Python's ``sum(map(mul, a, b))`` (the hub kernel's), unlike
    ``np.sum``, whose order depends on the array's length and layout.
    """
    out = 0.0 + a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def braked_fraction(braked_steps: int, steps: int) -> float:
    """Share of the steps at which the hub was held (0 for an empty run)."""
    return float(braked_steps) / steps if steps else 0.0


def rms_from_sum(sum_sq, steps: int):
    """``√(Σ|v|²/N)`` from the running sum of squares (0 for an empty run)."""
    if not steps:
        return np.zeros_like(np.asarray(sum_sq, dtype=float))
    return np.sqrt(np.asarray(sum_sq, dtype=float) / steps)


def ratio_or_nan(num, den):
    """``num/den`` elementwise: 0 where both are 0, NaN where only ``den`` is 0."""
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = num / np.where(den > 0.0, den, 1.0)
    return np.where(den > 0.0, out, np.where(num == 0.0, 0.0, math.nan))


def square_sums(values: np.ndarray) -> np.ndarray:
    """``Σ_n |v[n]|²`` per trailing index: ``values`` (N, ..., dof) → shape ``(...)``."""
    return np.sum(row_dot(values, values), axis=0)


def force_distortion_from_sums(sum_sq_modification: np.ndarray,
                               sum_sq_received: np.ndarray) -> np.ndarray:
    """Per node ``rms(u'_i − u_i)/rms(u_i)`` from the two sums of squares (see module doc)."""
    return ratio_or_nan(np.sqrt(sum_sq_modification), np.sqrt(sum_sq_received))


def force_distortion(received: np.ndarray, modified: np.ndarray) -> np.ndarray:
    """Per node force distortion.

    Parameters
    ----------
    received, modified : ndarray, shape (N, M, dof)
        ``u_i`` and ``u'_i``, N.

    Returns
    -------
    ndarray, shape (M,)
        Dimensionless; NaN where undefined (see the module docstring).
    """
    return force_distortion_from_sums(square_sums(modified - received), square_sums(received))


def sync_error(hub_position: np.ndarray, follower_position: np.ndarray) -> np.ndarray:
    """Per node ``rms(x − x_i)``, m.

    Parameters
    ----------
    hub_position : ndarray, shape (N, dof)
    follower_position : ndarray, shape (N, M, dof)
    """
    return rms_from_sum(square_sums(hub_position[:, None, :] - follower_position),
                        hub_position.shape[0])


def transparency_error(forces_modified: np.ndarray, forces_sent: np.ndarray) -> tuple[float,
                                                                                      float]:
    """``(rms(Σu'_i − Σf_i) in N, that divided by rms(Σf_i))``; see the module docstring.

    Parameters
    ----------
    forces_modified, forces_sent : ndarray, shape (N, M, dof)
    """
    felt = node_sum(forces_modified)
    exerted = node_sum(forces_sent)
    n = forces_modified.shape[0]
    err = rms_from_sum(square_sums(felt - exerted), n)
    return float(err), float(ratio_or_nan(err, rms_from_sum(square_sums(exerted), n)))


def node_sum(forces: np.ndarray) -> np.ndarray:
    """``Σ_i forces[:, i, :]`` summed node by node from 0, shape (N, dof)."""
    out = 0.0 + forces[:, 0, :]
    for i in range(1, forces.shape[1]):
        out = out + forces[:, i, :]
    return out


def node_power(forces_modified: np.ndarray, output: np.ndarray) -> np.ndarray:
    """``P_i[n] = u'_i[n]ᵀ y[n]``, W, shape (N, M); 0 while the hub is held (y = 0)."""
    return row_dot(forces_modified, output[:, None, :])


def node_energy(power: np.ndarray, dt: float) -> np.ndarray:
    """``E_i[n] = Σ_{k≤n} ΔT·P_i[k]``, J, shape (N, M) (a sequential running sum)."""
    return np.cumsum(dt * power, axis=0)


def channel_energy_min(forces_modified: np.ndarray, output: np.ndarray,
                       forces_sent: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
    """``min_n ΔT·Σ_{k≤n} (u'_i·y − f_i·v_i)`` per link, J (zeros for an empty run).

    The energy stored in channel ``i`` between the hub's port (the force the hub
    used, ``u'_i``, at its output ``y``) and the node's (the node's force ``f_i`` at the
    velocity its follower was commanded, ``v_i``): the two-port statement of the
    ``tdpn`` and ``wave`` baselines, ≥ 0 at every step when the channel is passive.
    """
    if output.shape[0] == 0:
        return np.zeros(forces_sent.shape[1])
    power = node_power(forces_modified, output) - row_dot(forces_sent, command)
    return np.min(np.cumsum(dt * power, axis=0), axis=0)


def energy_flow_stats(power: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """``(final E_i, min_n E_i[n], max_n |P_i[n]|)`` per node (zeros for an empty run)."""
    m = power.shape[1]
    if power.shape[0] == 0:
        return np.zeros(m), np.zeros(m), np.zeros(m)
    energy = node_energy(power, dt)
    return energy[-1], np.min(energy, axis=0), np.max(np.abs(power), axis=0)
