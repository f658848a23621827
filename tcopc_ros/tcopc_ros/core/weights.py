"""The designer's weighting matrix Q and the distribution weights it implies.

The distributed passivity controller picks the damping vector ``A`` that
minimises ``½ AᵀQA`` subject to ``AᵀS = r``; the solution is the weighted
pseudo-inverse ``A = Q⁻¹S (SᵀQ⁻¹S)⁻¹ r``. When the hub broadcasts one flow
signal to every node, ``S`` is a multiple of the ones vector and the solution
distributes the total damping with the weights ``w = Q⁻¹1 / (1ᵀQ⁻¹1)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["validate_q", "distribution_weights", "weighted_pseudo_inverse"]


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
