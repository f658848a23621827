"""Closed-form damping solves of the passivity controllers (scalars only).

These functions are the numerical heart of the controllers; they take and
return plain floats (or sequences of floats) so that every driver runs the
very same source: :class:`~tcopc_ros.core.hub_core.HubCore` calls them as
Python (the ROS hub node, the reference simulator), and the compiled offline
kernel (:mod:`tcopc_ros.sim.kernel`) compiles these very functions with
numba. They are therefore written in the subset of Python numba compiles:
plain loops, no generators, no ``key=`` functions, no ``for ... else``.
This module does not import numba.

Notation for one hub step (notes §5): ``e = E_prev/ΔT`` (W), the hub's
free-response output ``p_F`` with ``P = p_Fᵀp_F`` ((m/s)²), the received
force sum ``F`` with ``G = Fᵀp_F`` (W), feedthrough ``d`` (m/(N·s)) and the
hub index ``ξ`` (N·s/m). With total damping ``c`` the output is
``y = p_F/(1 + d c)`` and the closed-loop energy after the step is

    E = ΔT·(e + (ξ + c)·P/(1+dc)² + G/(1+dc)).
"""

from __future__ import annotations

import math

__all__ = ["BRAKE", "HOLD_RATIO", "LINK_SCALE_MIN", "FORCE_MARGIN", "solve_exact_total_damping",
           "energy_after", "solve_explicit_total_damping", "solve_link_damping_exact",
           "link_scale_exact", "link_needs", "link_feasible", "force_bound_total",
           "force_bound_link", "force_limited_links", "reserve_target", "solve_reserve_damping",
           "as_hold"]

#: Sentinel total damping meaning "infinite damping": the hub is held (y = 0).
BRAKE = math.inf

#: A damping that divides the hub's free response by more than this (``1 + d·c``)
#: holds the hub for every practical purpose; it is reported as :data:`BRAKE`, so
#: that whether a step "held the hub" does not depend on round-off in ``E ≈ 0``.
HOLD_RATIO = 1e12


#: Relative margin by which a force-derived damping bound is lowered, so that the force the
#: bound gives, ``α·|p|/(1 + d·c)``, stays at or below the limit in floating point.
FORCE_MARGIN = 1e-12


def force_bound_total(c_max: float, p_norm: float, d: float, weights, force_max) -> float:
    """Largest total damping whose split ``c·w`` keeps every damping force within its limit.

    With the exact solve the output is ``y = p_F/(1 + d c)``, so link ``i``'s damping
    force is ``|α_i y| = c·w_i·|p_F|/(1 + d c)``: increasing in ``c`` and tending to
    ``w_i|p_F|/d`` (the link's share of the force that holds the hub). Where
    ``w_i|p_F| > d·F_i`` the limit ``F_i`` binds at ``c = F_i/(w_i|p_F| − d F_i)``;
    elsewhere even a held hub stays within it.

    Parameters
    ----------
    c_max : float
        The bound the damping bounds already set, N·s/m (``inf``: none).
    p_norm : float
        ``|p_F|``, norm of the hub's free response this step, m/s.
    d : float
        Hub feedthrough, m/(N·s).
    weights : sequence of float
        The split ``w`` (sums to 1).
    force_max : sequence of float
        Largest damping force per link, N (``inf``: unlimited).

    Returns
    -------
    float
        The total damping bound for this step, N·s/m (``inf`` when no limit binds).
    """
    out = c_max
    for i in range(len(weights)):
        excess = weights[i] * p_norm - d * force_max[i]
        if excess > 0.0:
            bound = force_max[i] / excess * (1.0 - FORCE_MARGIN)
            if bound < out:
                out = bound
    return out


def force_bound_link(alpha_max: float, p_norm: float, d: float, force_max: float) -> float:
    """Largest damping of one link whose force stays within ``force_max`` (N·s/m).

    The other links' damping only lowers ``|y| = |p_F|/(1 + d Σα)``, so
    ``α_i|p_F|/(1 + d α_i) ≤ F_i``, i.e. ``α_i ≤ F_i/(|p_F| − d F_i)``, suffices
    whatever they do (``inf`` when ``|p_F| ≤ d F_i``: even holding the hub alone is
    within the limit). The smaller of that and ``alpha_max``.
    """
    excess = p_norm - d * force_max
    if excess > 0.0:
        bound = force_max / excess * (1.0 - FORCE_MARGIN)
        if bound < alpha_max:
            return bound
    return alpha_max


def force_limited_links(alphas, c: float, bounds):
    """The per-link decentralized solve's result within this step's force bounds.

    Parameters
    ----------
    alphas : list of float
        :func:`solve_link_damping_exact`'s damping per link (solved with ``bounds``).
    c : float
        Its total (:data:`BRAKE`: hold the hub).
    bounds : list of float
        Each link's :func:`force_bound_link`, N·s/m.

    Returns
    -------
    (alphas, c, shares) : (list of float, float, list of float)
        When the solve holds the hub but some link may not take its share of the holding
        force: the links whose bound is finite at it (``α_i = bound_i``, no share of the
        holding force: the hub is then held by the others, or, when every link is bounded,
        not held: ``c = Σ bound_i``); else the input unchanged. ``shares``: each link's
        share of the holding force (``1/M`` for every link when nothing is bounded).
    """
    m = len(bounds)
    bounded = 0
    for i in range(m):
        if bounds[i] < math.inf:
            bounded += 1
    if c != BRAKE:
        return alphas, c, [1.0 / m] * m
    if bounded == 0:
        return [math.inf] * m, c, [1.0 / m] * m
    out = [bounds[i] for i in range(m)]     # inf where unbounded: the links holding the hub
    if bounded == m:
        return out, _total(out), [1.0 / m] * m
    shares = [0.0 if bounds[i] < math.inf else 1.0 / (m - bounded) for i in range(m)]
    return out, BRAKE, shares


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
    guarded = False
    for _ in range(4):
        if energy_after(e, p2, g, d, xi, c) >= 0.0:
            guarded = True
            break
        c = c * (1.0 + 1e-12) + 1e-300
    if not guarded:
        # the root sits within the round-off of the terms (a0 ≈ 0 by cancellation): add
        # damping of that size, growing, before holding the hub
        extra = 1e-15 * (abs(e) + xi * p2 + abs(g)) / p2
        for _ in range(8):
            c = c + extra
            if energy_after(e, p2, g, d, xi, c) >= 0.0:
                guarded = True
                break
            extra = extra * 16.0
    if not guarded:
        c = BRAKE
    return min(as_hold(c, d), c_max)


def as_hold(c: float, d: float) -> float:
    """``c``, or :data:`BRAKE` where it divides the hub's response by more than
    :data:`HOLD_RATIO` (``d·c``): such a damping holds the hub and is reported as held, so
    that whether a step held the hub does not depend on round-off."""
    return BRAKE if d * c > HOLD_RATIO else c


def reserve_target(energy: float, reserve: float, power: float, dt: float) -> float:
    """The energy a step with an energy reserve aims to end at, J.

    ``min(E_r, E + ρ·ΔT)``: the reserve ``E_r`` once it is reached, else the current energy
    raised at the rebuild power ``ρ`` (W) at most; never below 0 (``reserve = 0``: 0).
    """
    if reserve <= 0.0:
        return 0.0
    return max(0.0, min(reserve, energy + power * dt))


def solve_reserve_damping(e: float, p2: float, g: float, d: float, xi: float, c_max: float,
                          target: float) -> float:
    """Total damping with an energy reserve, N·s/m: dissipation ahead of a deficit.

    The least damping that keeps the energy after the step at or above ``target·ΔT``
    (:func:`reserve_target`), but never less than :func:`solve_exact_total_damping`'s
    (energy ≥ 0), and only where it reaches the target without holding the hub: where no
    damping within ``c_max`` short of holding the hub reaches it, the plain solve's damping
    is used (no best effort for the reserve's sake).

    Parameters
    ----------
    e, p2, g, d, xi, c_max : float
        As in :func:`solve_exact_total_damping`.
    target : float
        The energy to end the step at, divided by ΔT, W (≤ 0: the plain solve).
    """
    c_safe = solve_exact_total_damping(e, p2, g, d, xi, c_max)
    if target <= 0.0 or c_safe == BRAKE:
        return c_safe
    c_reserve = solve_exact_total_damping(e - target, p2, g, d, xi, c_max)
    if c_reserve == BRAKE or c_reserve <= c_safe or \
            energy_after(e - target, p2, g, d, xi, c_reserve) < 0.0:
        return c_safe
    return c_reserve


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
    # the first of the candidates 1, s_min and (a < 0) the clipped vertex with the largest
    # energy (ties and NaN keep the earlier one)
    best = 1.0
    best_energy = e + a * best * best + b * best
    n_candidates = 3 if a < 0.0 else 2
    for k in range(1, n_candidates):
        s = s_min if k == 1 else min(1.0, max(s_min, -b / (2.0 * a)))
        energy = e + a * s * s + b * s
        if energy > best_energy:
            best, best_energy = s, energy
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
    quiet = p2 <= 0.0
    if not quiet:
        quiet = True
        for i in range(m):
            if not link_e[i] + link_g[i] >= 0.0:
                quiet = False
                break
    if quiet:
        return [0.0] * m, 0.0
    s = link_scale_exact(link_e, link_g, p2, d)
    if s is None:
        return [0.0] * m, BRAKE
    c = (1.0 / s - 1.0) / d
    need = link_needs(link_e, link_g, p2, s)
    total = _total(need)
    slack = c - total
    alphas = [n + slack * n / total for n in need] if total > 0.0 else [c / m] * m
    clipped = False
    for i in range(m):
        if alphas[i] > alpha_max[i]:
            clipped = True
    if clipped:
        alphas = [min(alphas[i], alpha_max[i]) for i in range(m)]
        c = 0.0
        for a in alphas:
            c = c + a
    return alphas, c


def _total(values) -> float:
    """``sum(values)`` in Python's order (from 0, left to right), also when compiled."""
    out = 0.0
    for v in values:
        out = out + v
    return out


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
    return _total(link_needs(link_e, link_g, p2, s)) <= (1.0 / s - 1.0) / d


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
