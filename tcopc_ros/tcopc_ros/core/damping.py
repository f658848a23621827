"""Closed-form damping solves of the passivity controllers (scalars only).

These functions are the numerical heart of the controllers; they take and
return plain floats so that every driver (the stateful controller, the fast
simulator, the ROS hub node) runs the very same arithmetic.

Notation for one hub step (notes §5): ``e = E_prev/ΔT`` (W), the hub's
free-response output ``p_F`` with ``P = p_Fᵀp_F`` ((m/s)²), the received
force sum ``F`` with ``G = Fᵀp_F`` (W), feedthrough ``d`` (m/(N·s)) and the
hub index ``ξ`` (N·s/m). With total damping ``c`` the output is
``y = p_F/(1 + d c)`` and the closed-loop energy after the step is

    E = ΔT·(e + (ξ + c)·P/(1+dc)² + G/(1+dc)).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BRAKE", "HOLD_RATIO", "LINK_SCALE_MIN", "solve_exact_total_damping", "energy_after",
           "solve_explicit_total_damping", "solve_link_damping_exact", "link_scale_exact",
           "link_needs", "link_feasible"]

#: Sentinel total damping meaning "infinite damping": the hub is held (y = 0).
BRAKE = math.inf

#: A damping that divides the hub's free response by more than this (``1 + d·c``)
#: holds the hub for every practical purpose; it is reported as :data:`BRAKE`, so
#: that whether a step "held the hub" does not depend on round-off in ``E ≈ 0``.
HOLD_RATIO = 1e12


def energy_after(e: float, p2: float, g: float, d: float, xi: float, c: float) -> float:
    """Closed-loop power budget ``E/ΔT`` after a step with total damping ``c`` (W).

    ``c = BRAKE`` gives ``e``: a held hub exchanges no energy.
    """
    if c == BRAKE:
        return e
    s = 1.0 / (1.0 + d * c)
    return e + (xi + c) * p2 * s * s + g * s


def solve_exact_total_damping(e: float, p2: float, g: float, d: float, xi: float,
                              c_max: float = math.inf) -> float:
    """Smallest total damping ``c >= 0`` with ``E ≥ 0`` after the step (joint solve).

    Multiplying the energy condition by ``(1+dc)²`` gives the quadratic
    ``A2 c² + A1 c + A0 ≥ 0`` with ``A2 = e d²``, ``A1 = 2ed + P + dG`` and
    ``A0 = e + ξP + G``. Its positive root is taken in the form that does not
    cancel (``2A0/(−A1 − √D)`` for ``A1 ≥ 0``).

    Parameters
    ----------
    e : float
        Closed-loop energy before the step divided by ΔT, W.
    p2 : float
        Squared norm of the free-response output, (m/s)².
    g : float
        Received force sum dotted with the free response, W.
    d : float
        Hub feedthrough, m/(N·s).
    xi : float
        Hub passivity index, N·s/m.
    c_max : float
        Upper bound of the total damping, N·s/m (``inf``: unbounded).

    Returns
    -------
    float
        ``c`` in N·s/m; :data:`BRAKE` when only infinite damping (a held hub)
        keeps the energy non-negative; ``c_max`` when the bound binds (the
        remaining deficit is then carried forward).
    """
    a0 = e + xi * p2 + g
    if a0 >= 0.0 or p2 <= 0.0:
        return 0.0
    a2 = e * d * d
    a1 = 2.0 * e * d + p2 + d * g
    if a2 > 0.0:
        disc = a1 * a1 - 4.0 * a2 * a0
        root = math.sqrt(disc)
        if a1 >= 0.0:
            den = -a1 - root
            # den == 0 only when a1 and 4·a2·a0 both underflow (signals ~1e-150): then
            # sqrt(-a0/a2) >= the root (the exact root for a1 = 0), still feasible
            c = 2.0 * a0 / den if den < 0.0 else math.sqrt(-a0) / math.sqrt(a2)
        else:
            c = (-a1 + root) / (2.0 * a2)
    elif a2 == 0.0 and a1 > 0.0:
        c = -a0 / a1
    elif a2 < 0.0:
        # A deficit is being carried (only after a bounded step): the quadratic
        # is concave; take its smaller positive root, or, when no damping can
        # restore E >= 0, the damping that leaves the largest energy.
        disc = a1 * a1 - 4.0 * a2 * a0
        if disc < 0.0 or a1 <= 0.0:
            return _best_effort_damping(e, p2, g, d, xi, c_max)
        c = 2.0 * a0 / (-a1 - math.sqrt(disc))
    else:
        return min(BRAKE, c_max)
    if not math.isfinite(c) or c < 0.0:
        return min(BRAKE, c_max)
    # Round-off guard: make the computed energy non-negative in floating point.
    for _ in range(4):
        if energy_after(e, p2, g, d, xi, c) >= 0.0:
            break
        c = c * (1.0 + 1e-12) + 1e-300
    else:
        c = BRAKE
    if d * c > HOLD_RATIO:
        c = BRAKE
    return min(c, c_max)


def _best_effort_damping(e: float, p2: float, g: float, d: float, xi: float,
                         c_max: float) -> float:
    """The ``c`` in ``[0, c_max]`` that maximizes the energy after the step.

    In ``s = 1/(1 + d c)`` the energy is the quadratic ``e + a s² + b s`` with
    ``a = P(ξ − 1/d)`` and ``b = P/d + G``; ``s`` ranges over ``[s_min, 1]``,
    ``s_min = 1/(1 + d c_max)`` (0 when unbounded: the held hub).
    """
    s_min = 0.0 if c_max == math.inf else 1.0 / (1.0 + d * c_max)
    a = p2 * (xi - 1.0 / d)
    b = p2 / d + g
    candidates = [1.0, s_min]
    if a < 0.0:
        candidates.append(min(1.0, max(s_min, -b / (2.0 * a))))
    best = max(candidates, key=lambda s: e + a * s * s + b * s)
    if best <= 0.0:
        return BRAKE
    return min((1.0 / best - 1.0) / d, c_max)


def solve_explicit_total_damping(e_observed: float, y2: float, c_max: float = math.inf) -> float:
    """The paper's rule on a measured output: ``c = −E_obs/(ΔT·yᵀy)`` when ``E_obs < 0``.

    Parameters
    ----------
    e_observed : float
        Observed energy including this step's exchange, divided by ΔT, W.
    y2 : float
        ``yᵀy`` of the measured hub output, (m/s)².
    c_max : float
        Upper bound, N·s/m.

    Returns
    -------
    float
        Total damping ``c`` in N·s/m (0 when nothing can or need be dissipated).
    """
    if e_observed >= 0.0 or not y2 > 0.0:
        return 0.0
    return min(-e_observed / y2, c_max)


def solve_link_damping_exact(link_e: list[float], link_g: list[float], p2: float, d: float,
                             alpha_max: list[float]) -> tuple[list[float], float]:
    """Per-link (decentralized) joint solve: every link keeps its own energy ≥ 0.

    Link ``i`` needs ``e_i + s·g_i + α_i s² P ≥ 0`` with ``s = 1/(1 + d Σα)``; the
    least total damping is the largest feasible ``s``. Multiplied by ``s²P``,
    feasibility reads ``h(s) = (P/d)·s(1 − s) − Σ_i max(0, −e_i − s g_i) ≥ 0``: a
    concave quadratic minus a convex piecewise-linear function, so ``h`` is concave
    and its largest root is found in closed form on the linear piece that holds it
    (:func:`link_scale_exact`). The slack is handed to the links in need, so
    ``Σα = (1/s − 1)/d`` exactly.

    Parameters
    ----------
    link_e : list of float
        Each link's energy before the step divided by ΔT, W.
    link_g : list of float
        Each link's received force dotted with the free response, W.
    p2, d : float
        As in :func:`solve_exact_total_damping`.
    alpha_max : list of float
        Per-link damping bounds, N·s/m.

    Returns
    -------
    (alphas, c) : (list of float, float)
        Per-link damping and the total; ``c = BRAKE`` for a held hub.
    """
    m = len(link_e)
    if p2 <= 0.0 or all(link_e[i] + link_g[i] >= 0.0 for i in range(m)):
        return [0.0] * m, 0.0
    s = link_scale_exact(link_e, link_g, p2, d)
    if s is None:
        return [0.0] * m, BRAKE
    c = (1.0 / s - 1.0) / d
    need = link_needs(link_e, link_g, p2, s)
    total = sum(need)
    slack = c - total
    alphas = [n + slack * n / total for n in need] if total > 0.0 else [c / m] * m
    if any(a > amax for a, amax in zip(alphas, alpha_max)):
        alphas = [min(a, amax) for a, amax in zip(alphas, alpha_max)]
        c = sum(alphas)
    return alphas, c


def link_needs(link_e: list[float], link_g: list[float], p2: float, s: float) -> list[float]:
    """Damping each link needs at the scale ``s``: ``max(0, −e_i − s g_i)/(s² P)``, N·s/m."""
    out = []
    scale = s * s * p2
    for e, g in zip(link_e, link_g):
        deficit = -(e + s * g)
        if deficit <= 0.0:
            out.append(0.0)
        else:
            # scale can underflow to 0 for tiny motions: then no finite damping helps.
            out.append(deficit / scale if scale > 0.0 else math.inf)
    return out


def link_feasible(link_e: list[float], link_g: list[float], p2: float, d: float,
                  s: float) -> bool:
    """Whether the links' needs at ``s`` fit the total damping ``(1/s − 1)/d`` (in floats)."""
    return sum(link_needs(link_e, link_g, p2, s)) <= (1.0 / s - 1.0) / d


#: Smallest scale ``s = 1/(1 + d c)`` before the hub counts as held.
LINK_SCALE_MIN = 1.0 / (1.0 + HOLD_RATIO)


def link_scale_exact(link_e: list[float], link_g: list[float], p2: float,
                     d: float) -> float | None:
    """Largest scale ``s ∈ [s_min, 1]`` at which every link can keep its energy ≥ 0.

    ``None`` when even ``s_min`` (:data:`LINK_SCALE_MIN`) is infeasible (hold the hub).
    The root of ``h`` is computed on its linear piece (the breakpoints are
    ``t_i = −e_i/g_i``), checked with :func:`link_feasible` in floating point and
    nudged down if round-off left it a hair infeasible; a bisection settles the
    (never observed) case that the nudges do not.
    """
    s_min = LINK_SCALE_MIN
    if not link_feasible(link_e, link_g, p2, d, s_min):
        return None
    a = p2 / d
    m = len(link_e)
    # the largest breakpoint in (s_min, 1) with h >= 0 starts the piece holding the root
    lo, hi = s_min, 1.0
    for i in range(m):
        g = link_g[i]
        t = -link_e[i] / g if g != 0.0 else math.nan
        if s_min < t < 1.0:
            deficit = 0.0
            for k in range(m):
                deficit = deficit + max(0.0, -(link_e[k] + t * link_g[k]))
            if a * t * (1.0 - t) - deficit >= 0.0:
                lo = max(lo, t)
            else:
                hi = min(hi, t)
    for i in range(m):  # the piece ends at the next breakpoint above lo
        g = link_g[i]
        t = -link_e[i] / g if g != 0.0 else math.nan
        if lo < t < hi:
            hi = t
    mid = 0.5 * (lo + hi)
    e_in = g_in = 0.0
    for k in range(m):
        inside = link_e[k] + mid * link_g[k] < 0.0
        e_in = e_in + (link_e[k] if inside else 0.0)
        g_in = g_in + (link_g[k] if inside else 0.0)
    # h = −a s² + b s + e_in on the piece; its larger root, without cancellation
    b = a + g_in
    root = math.sqrt(max(0.0, b * b + 4.0 * a * e_in))
    s = (b + root) / (2.0 * a) if b >= 0.0 else -2.0 * e_in / (b - root)
    s = min(max(s, lo), hi)
    for _ in range(8):
        if link_feasible(link_e, link_g, p2, d, s):
            return s
        s = max(s_min, s * (1.0 - 1e-15))
    return _bisect_link_scale(link_e, link_g, p2, d)


def _bisect_link_scale(link_e: list[float], link_g: list[float], p2: float, d: float) -> float:
    """Bisection for :func:`link_scale_exact` (``s_min`` is known to be feasible)."""
    lo, hi = LINK_SCALE_MIN, 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if link_feasible(link_e, link_g, p2, d, mid):
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return lo


# ----------------------------------------------------------------------------------------
# Vectorized twins over many runs (the batch engine). Each repeats its scalar original's
# floating-point operations in the same order, branch by branch (a parity test checks the
# bits): keep the two in step when changing either. Arrays have the run axis last.

def _where_min(a, b):
    """Python's ``min(a, b)`` elementwise: ``b`` only where ``b < a``."""
    return np.where(b < a, b, a)


def _where_max(a, b):
    """Python's ``max(a, b)`` elementwise: ``b`` only where ``b > a``."""
    return np.where(b > a, b, a)


def energy_after_many(e, p2, g, d, xi, c):
    """:func:`energy_after` over arrays."""
    with np.errstate(all="ignore"):
        s = 1.0 / (1.0 + d * c)
        out = e + (xi + c) * p2 * s * s + g * s
    return np.where(c == BRAKE, e, out)


def solve_exact_total_damping_many(e, p2, g, d, xi, c_max):
    """:func:`solve_exact_total_damping` over arrays of runs (all arguments broadcast)."""
    e, p2, g, d, xi, c_max = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                                   for v in (e, p2, g, d, xi, c_max)))
    with np.errstate(all="ignore"):
        a0 = e + xi * p2 + g
        zero = (a0 >= 0.0) | (p2 <= 0.0)
        a2 = e * d * d
        a1 = 2.0 * e * d + p2 + d * g
        disc = a1 * a1 - 4.0 * a2 * a0
        root = np.sqrt(disc)
        pos = ~zero & (a2 > 0.0)
        den = -a1 - root
        c_pos = np.where(a1 >= 0.0,
                         np.where(den < 0.0, 2.0 * a0 / den, np.sqrt(-a0) / np.sqrt(a2)),
                         (-a1 + root) / (2.0 * a2))
        lin = ~zero & ~pos & (a2 == 0.0) & (a1 > 0.0)
        neg = ~zero & ~pos & ~lin & (a2 < 0.0)
        best = neg & ((disc < 0.0) | (a1 <= 0.0))
        c_neg = 2.0 * a0 / (-a1 - root)
        solved = pos | lin | (neg & ~best)
        c = np.where(pos, c_pos, np.where(lin, -a0 / a1, c_neg))
        brake = ~zero & ~solved & ~best          # includes NaN signals
        bad = solved & ~(np.isfinite(c) & ~(c < 0.0))
        brake |= bad
        solved &= ~bad
        # Round-off guard: nudge c up until the computed energy is non-negative (4 tries).
        ok = np.zeros_like(solved)
        for _ in range(4):
            ok |= solved & (energy_after_many(e, p2, g, d, xi, c) >= 0.0)
            c = np.where(solved & ~ok, c * (1.0 + 1e-12) + 1e-300, c)
        c = np.where(solved & ~ok, BRAKE, c)
        c = np.where(solved & (d * c > HOLD_RATIO), BRAKE, c)
        out = np.where(solved, _where_min(c, c_max), 0.0)
        out = np.where(brake, _where_min(np.full_like(c, BRAKE), c_max), out)
    if np.any(best):
        out = np.where(best, _best_effort_damping_many(e, p2, g, d, xi, c_max), out)
    return out


def _best_effort_damping_many(e, p2, g, d, xi, c_max):
    """:func:`_best_effort_damping` over arrays."""
    with np.errstate(all="ignore"):
        s_min = np.where(c_max == math.inf, 0.0, 1.0 / (1.0 + d * c_max))
        a = p2 * (xi - 1.0 / d)
        b = p2 / d + g

        def value(s):
            return e + a * s * s + b * s

        best = np.ones_like(e)
        best_value = value(best)
        for cand, valid in ((s_min, True),
                            (_where_min(np.ones_like(e), _where_max(s_min, -b / (2.0 * a))),
                             a < 0.0)):
            v = value(cand)
            take = valid & (v > best_value)
            best = np.where(take, cand, best)
            best_value = np.where(take, v, best_value)
        out = _where_min((1.0 / best - 1.0) / d, c_max)
    return np.where(best <= 0.0, BRAKE, out)


def solve_explicit_total_damping_many(e_observed, y2, c_max=math.inf):
    """:func:`solve_explicit_total_damping` over arrays."""
    with np.errstate(all="ignore"):
        c = _where_min(-e_observed / y2, np.broadcast_to(c_max, np.shape(y2)))
    return np.where((e_observed >= 0.0) | ~(y2 > 0.0), 0.0, c)


def link_needs_many(link_e, link_g, p2, s):
    """:func:`link_needs` over arrays: ``link_e``, ``link_g`` shape (M, ...), the rest (...)."""
    with np.errstate(all="ignore"):
        scale = s * s * p2
        deficit = -(link_e + s * link_g)
        need = np.where(scale > 0.0, deficit / scale, math.inf)
    return np.where(deficit <= 0.0, 0.0, need)


def _sum_rows(values):
    """``sum(values)`` as Python sums a list: from 0, row by row (axis 0)."""
    out = 0.0 + values[0]
    for row in values[1:]:
        out = out + row
    return out


def link_feasible_many(link_e, link_g, p2, d, s):
    """:func:`link_feasible` over arrays."""
    with np.errstate(all="ignore"):
        return _sum_rows(link_needs_many(link_e, link_g, p2, s)) <= (1.0 / s - 1.0) / d


def solve_link_damping_exact_many(link_e, link_g, p2, d, alpha_max):
    """:func:`solve_link_damping_exact` over runs: ``link_*``, ``alpha_max`` (M, K); p2, d (K,).

    Returns ``(alphas (M, K), c (K,))``.
    """
    m, k = link_e.shape
    with np.errstate(all="ignore"):
        trivial = (p2 <= 0.0) | np.all(link_e + link_g >= 0.0, axis=0)
        s = np.ones(k)
        held = np.zeros(k, dtype=bool)
        todo = np.nonzero(~trivial)[0]
        if todo.size:
            sub = link_scale_exact_many(link_e[:, todo], link_g[:, todo], p2[todo], d[todo])
            held[todo] = np.isnan(sub)
            s[todo] = np.where(np.isnan(sub), 1.0, sub)
        c = (1.0 / s - 1.0) / d
        need = link_needs_many(link_e, link_g, p2, s)
        total = _sum_rows(need)
        slack = c - total
        alphas = np.where(total > 0.0, need + slack * need / total, c / m)
        clip = np.any(alphas > alpha_max, axis=0)
        clipped = _where_min(alphas, alpha_max)
        alphas = np.where(clip, clipped, alphas)
        c = np.where(clip, _sum_rows(clipped), c)
    quiet = trivial | held
    alphas = np.where(quiet, 0.0, alphas)
    c = np.where(trivial, 0.0, np.where(held, BRAKE, c))
    return alphas, c


def link_scale_exact_many(link_e, link_g, p2, d):
    """:func:`link_scale_exact` over runs; NaN where it returns None (hold the hub)."""
    s_min = LINK_SCALE_MIN
    m = link_e.shape[0]
    with np.errstate(all="ignore"):
        feasible_min = link_feasible_many(link_e, link_g, p2, d, s_min)
        a = p2 / d
        lo = np.full_like(a, s_min)
        hi = np.ones_like(a)
        breaks = np.where(link_g != 0.0, -link_e / link_g, math.nan)   # (M, K)
        for i in range(m):
            t = breaks[i]
            inside = (s_min < t) & (t < 1.0)
            deficit = 0.0
            for k in range(m):
                term = -(link_e[k] + t * link_g[k])
                deficit = deficit + np.where(term > 0.0, term, 0.0)
            up = a * t * (1.0 - t) - deficit >= 0.0
            lo = np.where(inside & up, _where_max(lo, t), lo)
            hi = np.where(inside & ~up, _where_min(hi, t), hi)
        for i in range(m):
            t = breaks[i]
            hi = np.where((lo < t) & (t < hi), t, hi)
        mid = 0.5 * (lo + hi)
        e_in = g_in = 0.0
        for k in range(m):
            inside = link_e[k] + mid * link_g[k] < 0.0
            e_in = e_in + np.where(inside, link_e[k], 0.0)
            g_in = g_in + np.where(inside, link_g[k], 0.0)
        b = a + g_in
        rad = b * b + 4.0 * a * e_in
        root = np.sqrt(np.where(rad > 0.0, rad, 0.0))
        s = np.where(b >= 0.0, (b + root) / (2.0 * a), -2.0 * e_in / (b - root))
        s = _where_min(_where_max(s, lo), hi)
        done = np.zeros(s.shape, dtype=bool)
        for _ in range(8):
            done |= link_feasible_many(link_e, link_g, p2, d, s)
            s = np.where(done, s, _where_max(np.full_like(s, s_min), s * (1.0 - 1e-15)))
    for j in np.nonzero(~done & feasible_min)[0]:
        s[j] = _bisect_link_scale(link_e[:, j].tolist(), link_g[:, j].tolist(), float(p2[j]),
                                  float(d[j]))
    return np.where(feasible_min, s, math.nan)
