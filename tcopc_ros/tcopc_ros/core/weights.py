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
           "bounded_split", "split_bounded", "BoundedSplit"]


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
    return active_set_split(total, np.ascontiguousarray(q_matrix, dtype=float), upper)


# The active-set solve below is written in the subset of Python that numba compiles (index
# arrays and loops instead of boolean-mask fancy indexing and np.ix_): the compiled offline
# kernel (tcopc_ros.sim.kernel) compiles these very functions, the Python drivers call them.

def active_set_split(total: float, q: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Primal active-set solve of the bounded split for a full Q (see :func:`bounded_split`).

    ``0 < total < Σ upper``; ``q`` a C-contiguous float array, ``upper`` float (M,).
    """
    m = q.shape[0]
    alpha = np.array(water_fill(total, [1.0 / m] * m, upper))
    # working set: -1 at the lower bound 0, +1 at the upper bound, 0 free
    work = np.zeros(m, dtype=np.int64)
    for i in range(m):
        if alpha[i] >= upper[i]:
            work[i] = 1
    scale = max(total, 1e-300)
    for _ in range(10 * m + 10):
        grad = q @ alpha
        step, nu = _eqp_step(q, grad, work)
        largest = 0.0
        for i in range(m):
            largest = max(largest, abs(step[i]))
        if largest <= 1e-13 * scale:
            if math.isnan(nu):
                # no free link (a degenerate vertex): any ν in [max g_upper, min g_lower]
                nu = _vertex_multiplier(grad, work)
            # multipliers of the working bounds: g_i − ν ≥ 0 at 0, ≤ 0 at the upper bound
            worst, worst_mult, grad_max = -1, math.inf, 1.0
            for i in range(m):
                grad_max = max(grad_max, abs(grad[i]))
                mult = grad[i] - nu if work[i] == -1 else (nu - grad[i] if work[i] == 1 else 0.0)
                if mult < worst_mult:
                    worst, worst_mult = i, mult
            if worst_mult >= -1e-12 * grad_max:
                break
            work[worst] = 0
            continue
        ratio, blocking, side = 1.0, -1, 0
        for i in range(m):
            if work[i] != 0:
                continue
            if step[i] < 0.0 and -alpha[i] / step[i] < ratio:
                ratio, blocking, side = -alpha[i] / step[i], i, -1
            elif step[i] > 0.0 and (upper[i] - alpha[i]) / step[i] < ratio:
                ratio, blocking, side = (upper[i] - alpha[i]) / step[i], i, 1
        alpha = alpha + ratio * step
        if blocking >= 0:
            work[blocking] = side
            alpha[blocking] = 0.0 if side < 0 else upper[blocking]
    return _polish(total, q, upper, work)


def _vertex_multiplier(grad: np.ndarray, work: np.ndarray) -> float:
    """ν at a vertex: the largest gradient at an upper bound, else the smallest at 0."""
    top, bottom, any_top = -math.inf, math.inf, False
    for i in range(grad.shape[0]):
        if work[i] == 1:
            top, any_top = max(top, grad[i]), True
        elif work[i] == -1:
            bottom = min(bottom, grad[i])
    return top if any_top else bottom


def _free_indices(work: np.ndarray) -> np.ndarray:
    count = 0
    for w in work:
        if w == 0:
            count += 1
    idx = np.empty(count, dtype=np.int64)
    k = 0
    for i in range(work.shape[0]):
        if work[i] == 0:
            idx[k] = i
            k += 1
    return idx


def _sub_matrix(q: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    out = np.empty((rows.shape[0], cols.shape[0]))
    for a in range(rows.shape[0]):
        for b in range(cols.shape[0]):
            out[a, b] = q[rows[a], cols[b]]
    return out


def _eqp_step(q: np.ndarray, grad: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, float]:
    """Step ``p`` minimising ``½pᵀQp + gᵀp`` with ``Σp = 0``, ``p_i = 0`` off the free links
    (``work == 0``); and ν (NaN when no link is free)."""
    step = np.zeros(q.shape[0])
    free = _free_indices(work)
    if free.shape[0] == 0:
        return step, math.nan
    qff = _sub_matrix(q, free, free)
    inv_one = np.linalg.solve(qff, np.ones(free.shape[0]))
    inv_g = np.linalg.solve(qff, grad[free])
    nu = float(inv_g.sum() / inv_one.sum())
    for a in range(free.shape[0]):
        step[free[a]] = nu * inv_one[a] - inv_g[a]
    return step, nu


def _polish(total: float, q: np.ndarray, upper: np.ndarray, work: np.ndarray) -> np.ndarray:
    """The point of the final working set, solved directly (no accumulated steps)."""
    m = q.shape[0]
    alpha = np.zeros(m)
    for i in range(m):
        if work[i] == 1:
            alpha[i] = upper[i]
    free = _free_indices(work)
    if free.shape[0] > 0:
        fixed_idx = np.empty(m - free.shape[0], dtype=np.int64)
        k = 0
        for i in range(m):
            if work[i] != 0:
                fixed_idx[k] = i
                k += 1
        fixed = alpha[fixed_idx]
        qff = _sub_matrix(q, free, free)
        rhs = -(_sub_matrix(q, free, fixed_idx) @ fixed)
        inv_one = np.linalg.solve(qff, np.ones(free.shape[0]))
        inv_r = np.linalg.solve(qff, rhs)
        nu = (total - float(fixed.sum()) - float(inv_r.sum())) / float(inv_one.sum())
        for a in range(free.shape[0]):
            i = free[a]
            alpha[i] = min(max(inv_r[a] + nu * inv_one[a], 0.0), upper[i])
    return alpha


def split_bounded(total: float, weights: np.ndarray, bounds: np.ndarray, total_max: float,
                  diagonal: bool, q: np.ndarray) -> list[float]:
    """The ``redistribute`` split of ``total`` (N·s/m): ``total·w`` while that fits the bounds.

    ``total ≥ total_max`` gives the bounds; otherwise the exact bounded minimiser
    (:func:`water_fill` for a diagonal Q, :func:`active_set_split` for a full one).
    One function for :meth:`BoundedSplit.split` and the compiled kernel.
    """
    m = len(weights)
    alpha = [total * weights[i] for i in range(m)]
    fits = True
    for i in range(m):
        if not alpha[i] <= bounds[i]:
            fits = False
    if fits:
        return alpha
    if total >= total_max:
        return [float(b) for b in bounds]
    if diagonal:
        return water_fill(total, weights, bounds)
    # as bounded_split: Σα_max by np.sum (pairwise in NumPy, sequential when compiled:
    # the two differ by round-off from 8 links on, as do the active set's sums)
    upper_sum = np.sum(np.asarray(bounds, dtype=np.float64))
    if total >= upper_sum:
        return [float(b) for b in bounds]
    if not total > 0.0:
        return [0.0] * m
    split = active_set_split(total, q, np.asarray(bounds, dtype=np.float64))
    return [float(a) for a in split]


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
        self.q = np.ascontiguousarray(q_matrix, dtype=float)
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

        ``total ≥ total_max`` gives the bounds (every link saturated); see
        :func:`split_bounded`.
        """
        return split_bounded(total, self.weights, self.bounds, self.total_max, self.diagonal,
                             self.q)
