"""The designer's weighting matrix Q and the distribution weights it implies.

The distributed passivity controller picks the damping vector ``A`` that
minimises ``½ AᵀQA`` subject to ``AᵀS = r``; the solution is the weighted
pseudo-inverse ``A = Q⁻¹S (SᵀQ⁻¹S)⁻¹ r``. When the hub broadcasts one flow
signal to every node, ``S`` is a multiple of the ones vector and the solution
distributes the total damping with the weights ``w = Q⁻¹1 / (1ᵀQ⁻¹1)``.

With per-link bounds ``0 ≤ α ≤ α_max`` the same problem, ``min αᵀQα`` subject
to ``Σα = c``, is solved exactly by :func:`water_fill` (diagonal Q) and
:func:`bounded_split` (any Q: water-filling or an active-set solve);
:class:`BoundedSplit` precomputes what a controller needs per step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["validate_q", "distribution_weights", "weighted_pseudo_inverse", "water_fill",
           "bounded_split", "BoundedSplit", "water_fill_many"]


def validate_q(q: Sequence[float] | Sequence[Sequence[float]] | np.ndarray, size: int,
               field: str = "q") -> np.ndarray:
    """Return Q as a validated symmetric positive-definite ``size × size`` matrix.

    Parameters
    ----------
    q : sequence or array
        A list of ``size`` positive numbers (diagonal Q) or a full matrix.
    size : int
        Number of remote nodes M.
    field : str
        Field name for error messages.

    Raises
    ------
    ConfigError
        If Q has the wrong size, is not finite, not symmetric or not positive definite.
    """
    shown = q.tolist() if isinstance(q, np.ndarray) else q  # errors stay on one line
    try:
        arr = np.array(q, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(field, f"{size} numbers or a {size}x{size} matrix", shown) from None
    if arr.ndim == 1:
        if arr.shape != (size,):
            raise ConfigError(field, f"{size} diagonal entries (one per node)", shown)
        arr = np.diag(arr)
    if arr.shape != (size, size):
        raise ConfigError(field, f"a {size}x{size} matrix (one row per node)", shown)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, "finite entries", shown)
    if np.max(np.abs(arr)) > 1e100:
        raise ConfigError(field, "entries of magnitude at most 1e100", shown)
    scale = max(float(np.max(np.abs(arr))), np.finfo(float).tiny)
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * scale):
        raise ConfigError(field, "a symmetric matrix", shown)
    arr = 0.5 * (arr + arr.T)
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ConfigError(field, "a positive-definite matrix", shown) from None
    if np.linalg.cond(arr) > 1e14:
        raise ConfigError(field, "a well-conditioned matrix (condition number <= 1e14)", shown)
    if np.any(np.diag(arr) < 1e-100):
        # Q⁻¹·1 must stay finite and normal (subnormal entries give inf/inf weights)
        raise ConfigError(field, "diagonal entries between 1e-100 and 1e100", shown)
    return arr


def distribution_weights(q_matrix: np.ndarray) -> np.ndarray:
    """Share of the total damping given to each node for a broadcast flow signal.

    Returns ``w = Q⁻¹1 / (1ᵀQ⁻¹1)``; it sums to 1. A full Q may give negative
    entries, which would mean generating energy on a link, so they are refused.

    Raises
    ------
    ConfigError
        If some weight is negative.
    """
    ones = np.ones(q_matrix.shape[0])
    q_inv_ones = np.linalg.solve(q_matrix, ones)
    weights = q_inv_ones / float(ones @ q_inv_ones)
    if not np.all(np.isfinite(weights)):
        raise ConfigError("q", "a matrix whose weights Q⁻¹·1/(1ᵀQ⁻¹·1) are finite",
                          q_matrix.tolist())
    if np.any(weights < 0.0):
        raise ConfigError("q", "a matrix with Q⁻¹·1 >= 0 elementwise (non-negative damping on "
                          "every link)", q_matrix.tolist())
    return weights


def weighted_pseudo_inverse(s_vec: np.ndarray, q_matrix: np.ndarray) -> np.ndarray:
    """Weighted pseudo-inverse ``S† = Q⁻¹S (SᵀQ⁻¹S)⁻¹`` of a column ``S``.

    Parameters
    ----------
    s_vec : ndarray, shape (M,)
        Per-link squared flow ``y_iᵀy_i`` in (m/s)².
    q_matrix : ndarray, shape (M, M)
        Symmetric positive-definite weighting matrix.

    Returns
    -------
    ndarray, shape (M,)
        ``S†``; zeros when ``SᵀQ⁻¹S`` is zero (nothing can be dissipated now).
    """
    q_inv_s = np.linalg.solve(q_matrix, s_vec)
    denom = float(s_vec @ q_inv_s)
    if not denom > 0.0:
        return np.zeros_like(s_vec)
    return q_inv_s / denom


def water_fill(total: float, weights: Sequence[float], bounds: Sequence[float]) -> list[float]:
    """Bounded split for a diagonal Q: ``α_i = min(t·w_i, α_max_i)`` with ``Σα = total``.

    For a diagonal Q the optimum of ``min αᵀQα`` s.t. ``Σα = total``,
    ``0 ≤ α ≤ α_max`` is ``α_i = min(t·w_i, α_max_i)`` (``w_i ∝ 1/Q_ii``, the
    unbounded weights), the level ``t`` set by the sum. Links are saturated in
    rounds: every round recomputes the level of the links still free and saturates
    those it would push past their bound; the level only grows, so at most M rounds.
    The arithmetic is in plain floats, link by link, in a fixed order (the batch
    engine's vectorized twin repeats it bit for bit).

    Parameters
    ----------
    total : float
        Total damping ``c`` to distribute, N·s/m, ``0 ≤ total < Σα_max``.
    weights : sequence of float
        Unbounded distribution weights (``> 0``, summing to 1 for a diagonal Q).
    bounds : sequence of float
        ``α_max`` per link, N·s/m (``> 0``; ``inf``: unbounded).

    Returns
    -------
    list of float
        α per link, N·s/m: ``α_i ≤ α_max_i`` exactly; the free links keep the
        ratios of ``weights``. When every link saturates (``total ≥ Σα_max`` up to
        round-off) the bounds themselves.
    """
    m = len(weights)
    saturated = [False] * m
    while True:
        fixed = 0.0
        free_weight = 0.0
        for i in range(m):
            if saturated[i]:
                fixed += bounds[i]
            else:
                free_weight += weights[i]
        if not free_weight > 0.0:
            return [float(b) for b in bounds]
        level = (total - fixed) / free_weight
        changed = False
        for i in range(m):
            if not saturated[i] and level * weights[i] > bounds[i]:
                saturated[i] = True
                changed = True
        if not changed:
            return [bounds[i] if saturated[i] else level * weights[i] for i in range(m)]


def _is_diagonal(q_matrix: np.ndarray) -> bool:
    return bool(np.count_nonzero(q_matrix - np.diag(np.diag(q_matrix))) == 0)


def bounded_split(total: float, q_matrix: np.ndarray, bounds: Sequence[float]) -> np.ndarray:
    """Exact minimiser of ``αᵀQα`` subject to ``Σα = total`` and ``0 ≤ α ≤ α_max``.

    Diagonal Q: :func:`water_fill`. Full Q: a primal active-set method (Nocedal and
    Wright, *Numerical Optimization*, algorithm 16.3) started from a feasible
    uniform water-fill; each working set's equality-constrained problem is solved
    directly, and the final point is re-solved from the optimal active set.

    Parameters
    ----------
    total : float
        Total damping, N·s/m, ``0 ≤ total ≤ Σα_max``.
    q_matrix : ndarray, shape (M, M)
        Validated symmetric positive-definite Q.
    bounds : sequence of float
        ``α_max`` per link, N·s/m (``≥ 0``; ``inf``: unbounded).

    Returns
    -------
    ndarray, shape (M,)
        The optimal α, N·s/m (the bounds when ``total ≥ Σα_max``).
    """
    upper = np.asarray(bounds, dtype=float)
    if total >= float(np.sum(upper)):
        return upper.copy()
    if not total > 0.0:
        return np.zeros_like(upper)
    if _is_diagonal(q_matrix):
        weights = distribution_weights(q_matrix).tolist()
        return np.array(water_fill(total, weights, upper.tolist()))
    return _active_set(total, q_matrix, upper)


def _active_set(total: float, q: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Primal active-set solve of the bounded split for a full Q (see :func:`bounded_split`)."""
    m = q.shape[0]
    alpha = np.array(water_fill(total, [1.0 / m] * m, upper.tolist()))
    # working set: -1 at the lower bound 0, +1 at the upper bound, 0 free
    work = np.where(alpha >= upper, 1, 0)
    scale = max(total, 1e-300)
    for _ in range(10 * m + 10):
        free = work == 0
        grad = q @ alpha
        step, nu = _eqp_step(q, grad, free)
        if np.max(np.abs(step), initial=0.0) <= 1e-13 * scale:
            if math.isnan(nu):
                # no free link (a degenerate vertex): any ν in [max g_upper, min g_lower]
                at_upper, at_lower = grad[work == 1], grad[work == -1]
                nu = float(at_upper.max()) if at_upper.size else float(at_lower.min())
            # multipliers of the working bounds: g_i − ν ≥ 0 at 0, ≤ 0 at the upper bound
            mult = np.where(work == -1, grad - nu, np.where(work == 1, nu - grad, 0.0))
            worst = int(np.argmin(mult))
            if mult[worst] >= -1e-12 * max(1.0, float(np.max(np.abs(grad)))):
                break
            work[worst] = 0
            continue
        ratio, blocking, side = 1.0, -1, 0
        for i in np.nonzero(free)[0]:
            if step[i] < 0.0 and -alpha[i] / step[i] < ratio:
                ratio, blocking, side = -alpha[i] / step[i], int(i), -1
            elif step[i] > 0.0 and (upper[i] - alpha[i]) / step[i] < ratio:
                ratio, blocking, side = (upper[i] - alpha[i]) / step[i], int(i), 1
        alpha = alpha + ratio * step
        if blocking >= 0:
            work[blocking] = side
            alpha[blocking] = 0.0 if side < 0 else upper[blocking]
    return _polish(total, q, upper, work)


def _eqp_step(q: np.ndarray, grad: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, float]:
    """Step ``p`` minimising ``½pᵀQp + gᵀp`` with ``Σp = 0``, ``p_i = 0`` off ``free``; and ν."""
    step = np.zeros(q.shape[0])
    if not np.any(free):
        return step, math.nan
    qff = q[np.ix_(free, free)]
    inv_one = np.linalg.solve(qff, np.ones(int(free.sum())))
    inv_g = np.linalg.solve(qff, grad[free])
    nu = float(inv_g.sum() / inv_one.sum())
    step[free] = nu * inv_one - inv_g
    return step, nu


def _polish(total: float, q: np.ndarray, upper: np.ndarray, work: np.ndarray) -> np.ndarray:
    """The point of the final working set, solved directly (no accumulated steps)."""
    alpha = np.where(work == 1, upper, 0.0)
    free = work == 0
    if np.any(free):
        fixed = alpha[~free]
        qff = q[np.ix_(free, free)]
        rhs = -q[np.ix_(free, ~free)] @ fixed
        inv_one = np.linalg.solve(qff, np.ones(int(free.sum())))
        inv_r = np.linalg.solve(qff, rhs)
        nu = (total - float(fixed.sum()) - float(inv_r.sum())) / float(inv_one.sum())
        alpha[free] = np.clip(inv_r + nu * inv_one, 0.0, upper[free])
    return alpha


class BoundedSplit:
    """The ``redistribute`` policy's per-step split for one controller configuration.

    Parameters
    ----------
    q_matrix : ndarray, shape (M, M)
        Validated Q.
    weights : ndarray, shape (M,)
        Its unbounded weights ``Q⁻¹1/(1ᵀQ⁻¹1)``.
    bounds : ndarray, shape (M,)
        ``α_max`` per link, N·s/m.

    Attributes
    ----------
    total_max : float
        ``Σα_max``: the largest total damping the links can take, N·s/m.
    diagonal : bool
        Q is diagonal (the split is a water-fill).
    brake_shares : list of float
        Limit of ``α/c`` as ``c → ∞`` (the links without a bound share a held
        hub's damping force); equals ``weights`` when no link is bounded.
    """

    def __init__(self, q_matrix: np.ndarray, weights: np.ndarray, bounds: np.ndarray) -> None:
        self.q = np.asarray(q_matrix, dtype=float)
        self.weights = [float(w) for w in weights]
        self.bounds = [float(b) for b in bounds]
        self.total_max = 0.0
        for b in self.bounds:
            self.total_max += b
        self.diagonal = _is_diagonal(self.q)
        if all(math.isinf(b) for b in self.bounds) or self.total_max < math.inf:
            self.brake_shares = list(self.weights)
        else:
            limit = [0.0 if math.isfinite(b) else math.inf for b in self.bounds]
            self.brake_shares = [float(s) for s in bounded_split(1.0, self.q, limit)]

    def split(self, total: float) -> list[float]:
        """α for the total damping ``total`` (N·s/m): ``total·w`` while that fits the bounds.

        ``total ≥ total_max`` gives the bounds (every link saturated).
        """
        alpha = [total * w for w in self.weights]
        if all(a <= b for a, b in zip(alpha, self.bounds)):
            return alpha
        if total >= self.total_max:
            return list(self.bounds)
        if self.diagonal:
            return water_fill(total, self.weights, self.bounds)
        return [float(a) for a in bounded_split(total, self.q, self.bounds)]


def water_fill_many(total: np.ndarray, weights: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """:func:`water_fill` over runs: ``total`` (K,), ``weights`` and ``bounds`` (M, K).

    The same rounds in the same floating-point order, run by run (the batch
    engine's twin; a parity test checks the bits). Returns α, shape (M, K).
    """
    m = weights.shape[0]
    saturated = np.zeros(weights.shape, dtype=bool)
    out = np.array(bounds, dtype=float)
    pending = np.ones(total.shape, dtype=bool)
    with np.errstate(all="ignore"):
        for _ in range(m + 1):
            fixed = np.zeros(total.shape)
            free_weight = np.zeros(total.shape)
            for i in range(m):
                fixed = np.where(saturated[i], fixed + bounds[i], fixed)
                free_weight = np.where(saturated[i], free_weight, free_weight + weights[i])
            all_bounds = pending & ~(free_weight > 0.0)
            pending &= ~all_bounds                       # ``out`` holds the bounds already
            level = (total - fixed) / free_weight
            grow = ~saturated & (level * weights > bounds)
            final = pending & ~np.any(grow, axis=0)
            out = np.where(final, np.where(saturated, bounds, level * weights), out)
            pending &= ~final
            if not np.any(pending):
                break
            saturated |= grow & pending
    return out
