"""The exact solve made robust to the hub model's error (``hub.model_error_bound``).

The exact solve (:func:`~tcopc_ros.core.damping.solve_exact_total_damping`) predicts the
hub's output from the model the controller believes. On a device whose mass ``m``, damping
``b`` and stiffness ``k`` are each known only to a relative error ε (the believed value is
the true one × (1 + e), ``|e| ≤ ε``), the controller commands the damping force
``F = c·y′`` with the believed prediction ``y′ = p′/(1 + d′c)``, and the device answers

    y = (m v/ΔT − k x + F_op − Σu − F) / (m/ΔT + b + k ΔT)

per degree of freedom. This ``y`` is a linear-fractional function of each of ``m``, ``b``,
``k`` separately, hence monotone in each on the error box: its range over the box is the
interval spanned by the box's 8 corners. The observer's energy after the step,
``E + ΔT Σ_k (ξ y_k² + (Σu_k + F_k) y_k)``, is separable over the degrees of freedom and a
convex quadratic in each ``y_k`` (ξ ≥ 0): its least value over the product of the
per-DOF intervals — a lower bound of its least value over the box — is exact arithmetic on
the interval ends and the clipped vertex (:func:`robust_energy_rate`).

:func:`solve_robust_damping` raises the believed solve's ``c`` until that lower bound is
≥ 0 (doubling from a small damping, then bisection), within the step's cap. Statement: at
every step where the damping it returns has a bound ≥ 0, the observed energy after the
step is ≥ 0 for every hub within the error box (and, the index being the box's least, so is
the true one); where none of those it tries has (``HubCore.robust_misses`` counts the steps;
a core counter, not in the summary), the hub is held with :func:`robust_hold_force`: the
total force on the hub (nodes and controller) is the hold force of the hub in the box
nearest zero, which no hub in the box can take energy from (the step's energy does not
fall, for every hub in the box). Holding with the believed model's force instead would
leave a lighter or heavier hub moving, and the nodes' forces doing work on that motion.

Scalar loops over numpy arrays: the compiled kernel compiles these functions as they are
(``register_jitable``).
"""

from __future__ import annotations

import math

import numpy as np

from .damping import BRAKE, as_hold

__all__ = ["error_box", "robust_energy_rate", "solve_robust_damping", "robust_hold_force"]

#: Doublings of the damping tried before the hub is held: from 1e-6 of the hub's own
#: impedance scale 1/d′ up to ~1e21 of it. The bound is not monotone in c (a large damping
#: force over-brakes a lighter hub), so the search starts small.
_DOUBLINGS = 90
_START = 1e-6
#: Bisection steps between the last failing and the first passing damping.
_BISECTIONS = 50


def error_box(mass: float, damping: float, stiffness: float, dt: float,
              bound: float) -> np.ndarray:
    """The true parameters a believed hub may have under a relative error ``bound`` < 1.

    Returns
    -------
    ndarray, shape (3, 2)
        Rows ``m/ΔT`` (kg/s), ``b`` (N·s/m), ``k`` (N/m); columns lowest, highest: the
        believed value / (1 + ε) and / (1 − ε).
    """
    lo, hi = 1.0 / (1.0 + bound), 1.0 / (1.0 - bound)
    return np.array([[mass / dt * lo, mass / dt * hi], [damping * lo, damping * hi],
                     [stiffness * lo, stiffness * hi]])


def robust_energy_rate(e: float, c: float, v: np.ndarray, x: np.ndarray, g: np.ndarray,
                       f_sum: np.ndarray, pred: np.ndarray, d: float, box: np.ndarray,
                       dt: float, xi: float) -> float:
    """Lower bound over the error box of the observed energy after the step / ΔT, W.

    Parameters
    ----------
    e : float
        Observed energy before the step / ΔT, W.
    c : float
        Total damping, N·s/m (``inf``: the held hub, whose damping force is ``p′/d′``).
    v, x : ndarray, shape (dof,)
        Hub velocity (m/s) and position (m) before the step.
    g : ndarray, shape (dof,)
        ``F_op − Σu``: the operator's force minus the nodes' forces, N.
    f_sum : ndarray, shape (dof,)
        ``Σu``, N.
    pred : ndarray, shape (dof,)
        The believed prediction ``p′`` (free response), m/s.
    d : float
        The believed feedthrough, m/(N·s).
    box : ndarray, shape (3, 2)
        :func:`error_box`.
    dt : float
        Step, s.
    xi : float
        The observer's index, N·s/m.
    """
    scale = c / (1.0 + d * c) if c < math.inf else 1.0 / d     # a held hub: F = p′/d′
    total = e
    for kd in range(v.shape[0]):
        force = scale * pred[kd]
        drive = g[kd] - force
        lo = math.inf
        hi = -math.inf
        for i in range(2):
            for j in range(2):
                for k in range(2):
                    m_dt, b, stiff = box[0, i], box[1, j], box[2, k]
                    y = (m_dt * v[kd] - stiff * x[kd] + drive) / (m_dt + b + stiff * dt)
                    lo = min(lo, y)
                    hi = max(hi, y)
        a = f_sum[kd] + force
        if xi > 0.0:
            y_min = min(hi, max(lo, -a / (2.0 * xi)))
        else:
            y_min = lo if a >= 0.0 else hi
        total += xi * y_min * y_min + a * y_min
    return total


def solve_robust_damping(e: float, c_start: float, v: np.ndarray, x: np.ndarray,
                         g: np.ndarray, f_sum: np.ndarray, pred: np.ndarray, d: float,
                         box: np.ndarray, dt: float, xi: float,
                         c_max: float) -> tuple[float, bool]:
    """A damping (within ``c_max``) at or above ``c_start`` whose step keeps the observed
    energy ≥ 0 for every hub in ``box``, N·s/m, and whether one was found.

    ``c_start`` is the believed solve's damping (:data:`BRAKE`: it would hold the hub); it is
    kept when it passes. Else the damping is doubled from ``2·c_start`` (from ``10⁻⁶/d′``
    when ``c_start`` is 0 or the hub held) up to ``c_max`` and the first passing one is
    bisected against the last failing one: a passing damping, not necessarily the least
    (the bound is not monotone in ``c``). Where none passes, the damping tried (``c_start``
    included) with the largest bound: a best effort, the deficit is carried. A damping that
    divides the response by more than HOLD_RATIO is reported as :data:`BRAKE`, as the exact
    solve reports a hold. Arguments as in :func:`robust_energy_rate`.

    Returns
    -------
    c : float
        The damping, N·s/m (:data:`BRAKE`: the hub held).
    passed : bool
        Whether the damping's bound is ≥ 0 (False: the best effort, the deficit carried).
    """
    held = c_start == BRAKE
    start_rate = robust_energy_rate(e, c_start, v, x, g, f_sum, pred, d, box, dt, xi)
    if not held and start_rate >= 0.0:
        return c_start, True
    low = 0.0 if held else c_start
    high = 2.0 * low if low > 0.0 else _START / d
    best, best_rate = c_start, start_rate if start_rate == start_rate else -math.inf
    passed = False
    for _ in range(_DOUBLINGS):
        last = high >= c_max
        if last:
            high = c_max
        rate = robust_energy_rate(e, high, v, x, g, f_sum, pred, d, box, dt, xi)
        if rate >= 0.0:
            passed = True
            break
        if rate > best_rate:
            best, best_rate = high, rate
        if last:
            break
        low = high
        high = high * 2.0
    if passed:
        for _ in range(_BISECTIONS):
            mid = 0.5 * (low + high)
            if mid <= low or mid >= high:
                break
            if robust_energy_rate(e, mid, v, x, g, f_sum, pred, d, box, dt, xi) >= 0.0:
                high = mid
            else:
                low = mid
        found, ok = high, True
    else:               # best_rate ≥ 0 only for a held start that passed
        found, ok = best, best_rate >= 0.0
    c = as_hold(found, d)
    if c != found:      # reported as a hold: the verdict is the hold's own bound
        ok = robust_energy_rate(e, c, v, x, g, f_sum, pred, d, box, dt, xi) >= 0.0
    return c, bool(ok)


def robust_hold_force(v: np.ndarray, x: np.ndarray, f_op: np.ndarray, box: np.ndarray,
                      out: np.ndarray) -> None:
    """The total force on the hub that holds it robustly to the model's error, N (``out``).

    Per degree of freedom, the force that would hold a hub of mass ``m`` and stiffness ``k``
    is ``q = m v/ΔT − k x + F_op``; over the error box it spans ``[q_lo, q_hi]``. The hold
    force is the point of that interval nearest zero (``q_lo`` if it is > 0, ``q_hi`` if
    < 0, else 0). Statement: for every hub in the box the step's power
    ``ξ yᵀy + Fᵀy`` with ``y = (q − F)/(m/ΔT + b + k ΔT)`` is ≥ 0 (the index ξ at most the
    hub's b): per DOF it is ``d[(ξd − 1)u² + q u]`` with ``u = q − F`` between 0 and ``q``,
    so ``q u ≥ u²`` and the power is ≥ ``ξ d² u²``. So a held step never lowers the observed
    energy, whichever hub of the box it is; a hub whose own hold force is farther from zero
    keeps moving a little in the direction of ``q`` (the exact hold is this one's limit,
    ε → 0).

    Parameters
    ----------
    v, x : ndarray, shape (dof,)
        Hub velocity (m/s) and position (m) before the step.
    f_op : ndarray, shape (dof,)
        The operator's force, N.
    box : ndarray, shape (3, 2)
        :func:`error_box`.
    out : ndarray, shape (dof,)
        Receives the total hold force (nodes' plus controller's), N.
    """
    for kd in range(v.shape[0]):
        inertia_lo = min(box[0, 0] * v[kd], box[0, 1] * v[kd])
        inertia_hi = max(box[0, 0] * v[kd], box[0, 1] * v[kd])
        spring_lo = min(-box[2, 0] * x[kd], -box[2, 1] * x[kd])
        spring_hi = max(-box[2, 0] * x[kd], -box[2, 1] * x[kd])
        q_lo = inertia_lo + spring_lo + f_op[kd]
        q_hi = inertia_hi + spring_hi + f_op[kd]
        out[kd] = q_lo if q_lo > 0.0 else (q_hi if q_hi < 0.0 else 0.0)
