"""Each controller kind's damping for one hub step: the solve and, where it holds the hub, the hold.

Given the received forces and the believed free response ``p_F`` of this step
(``work.force_sum``, ``work.free``), these functions set the step's damping: ``work.alpha``
(N·s/m per link), the damping force's ``work.gain`` and ``work.direction`` (the force on
link ``i`` is ``gain[i]·direction``, N), the believed output ``work.output`` and whether
the hub is held (``work.braked``). The closed-form solves are :mod:`..damping`,
:mod:`..weights` and :mod:`..robust`; this module chooses among them by kind and policy.

- :func:`solve_exact` — the joint solve with the hub's feedthrough (docs/method.md §4):
  ``tcopc`` (the total damping, optionally with the reserve, the step's force cap, the
  robust solve and its hold, split by Q), ``tdpa``/``tdpn`` (every link keeps its own
  observer ≥ 0), ``wave`` (the fixed wave damping) and ``none``;
- :func:`solve_explicit` — the paper's rule on the previous (measured) output.

Written in the subset of Python numba compiles; plain Python runs it unchanged.
"""

from __future__ import annotations

import math

from ..damping import (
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
from ..robust import robust_hold_force, solve_robust_damping
from ..weights import split_bounded
from .records import KIND_NONE, KIND_TCOPC, KIND_TDPN, KIND_WAVE, HubParams, HubState, StepWork

__all__ = ["dot", "solve_exact", "solve_explicit", "tcopc_damping", "link_damping",
           "split_total"]


def dot(a, b) -> float:
    """``aᵀb`` summed from 0, left to right (the order every engine used)."""
    out = 0.0
    for k in range(a.shape[0]):
        out = out + a[k] * b[k]
    return out


def split_total(p: HubParams, c: float, alpha, clip: bool) -> None:
    """α for the total damping ``c`` (N·s/m): the bounded Q-optimal split (redistribute),
    else ``c·w``, each link clipped at its bound when ``clip`` (the explicit rule)."""
    m = alpha.shape[0]
    if p.redistribute:
        split = split_bounded(c, p.weights, p.alpha_max, p.split_max, p.q_diagonal, p.q)
        for i in range(m):
            alpha[i] = split[i]
    elif clip:
        for i in range(m):
            alpha[i] = min(c * p.weights[i], p.alpha_max[i])
    else:
        for i in range(m):
            alpha[i] = c * p.weights[i]


def tcopc_damping(p: HubParams, s: HubState, w: StepWork, p2: float) -> tuple[float, bool]:
    """tcopc's total damping this step (N·s/m; :data:`BRAKE`: hold) and whether it is the
    robust hold (whose force ``work.hold_force`` moves the hub a little).

    The exact solve capped by the step's cap (``total_max``, lowered by the links' force
    limits), or the reserve's solve; with ``hub.model_error_bound`` the robust solve from
    there, and where it finds no damping or would hold the hub, the robust hold (not with a
    damping bound, whose hold α would be ∞, nor where its force per link would exceed
    ``controller.force_max``: the best effort is kept).
    """
    free, f_sum, d, dt = w.free, w.force_sum, p.feedthrough, p.dt
    cap = p.total_max
    if p.force_limited:
        cap = force_bound_total(p.total_max, math.sqrt(p2), d, p.weights, p.force_max)
    energy = s.energy[0]
    if p.energy_reserve <= 0.0:
        c = solve_exact_total_damping(energy / dt, p2, dot(f_sum, free), d, p.xi, cap)
    else:
        target = reserve_target(energy, p.energy_reserve, p.reserve_power, dt) / dt
        c = solve_reserve_damping(energy / dt, p2, dot(f_sum, free), d, p.xi, cap, target)
    if not p.robust:
        return c, False
    for k in range(p.dof):
        w.drive[k] = w.operator[k] - f_sum[k]
    c, passed = solve_robust_damping(energy / dt, c, s.velocity, s.position, w.drive, f_sum,
                                     free, d, p.error_box, dt, p.xi, cap)
    if not passed:
        s.robust_misses[0] += 1
    if (passed and c != BRAKE) or p.total_max != math.inf:
        return c, False
    robust_hold_force(s.velocity, s.position, w.operator, p.error_box, w.hold_force)
    shares = 0.0
    for i in range(p.hold_shares.shape[0]):
        shares = shares + p.hold_shares[i]
    for k in range(p.dof):
        w.direction[k] = (w.hold_force[k] - f_sum[k]) / shares
    if p.force_limited:
        size = math.sqrt(dot(w.direction, w.direction))
        for i in range(p.hold_shares.shape[0]):
            if p.hold_shares[i] * size > p.force_max[i] * (1.0 - FORCE_MARGIN):
                return c, False
    return BRAKE, True


def link_damping(p: HubParams, s: HubState, w: StepWork, p2: float) -> float:
    """tdpa/tdpn: every link keeps its own observer ≥ 0 (the per-link joint solve).

    Sets ``work.link_shares`` (each link's share of the total, or of a held hub's force)
    and ``work.alpha``; returns the total damping (N·s/m; :data:`BRAKE`: hold).
    """
    m, dt = p.weights.shape[0], p.dt
    for i in range(m):
        if p.kind == KIND_TDPN:     # the node port's energy as received, minus what left
            w.link_budget[i] = ((s.held[i, p.dof] + p.tdpn_reserve) - s.port_out[i]) / dt
        else:
            w.link_budget[i] = s.link_energy[i] / dt
        acc = 0.0
        for k in range(p.dof):
            acc = acc + s.forces[i, k] * w.free[k]
        w.link_drive[i] = acc
    if p.force_limited:
        p_norm = math.sqrt(p2)
        for i in range(m):
            w.link_bound[i] = force_bound_link(p.alpha_max[i], p_norm, p.feedthrough,
                                               p.force_max[i])
    else:
        for i in range(m):
            w.link_bound[i] = p.alpha_max[i]
    alphas, c = solve_link_damping_exact(w.link_budget, w.link_drive, p2, p.feedthrough,
                                         w.link_bound)
    alphas, c, shares = force_limited_links(alphas, c, w.link_bound)
    for i in range(m):
        w.link_shares[i] = alphas[i] / c if c != 0.0 and c != BRAKE else shares[i]
        w.alpha[i] = alphas[i] if c == BRAKE else c * w.link_shares[i]
    return c


def solve_exact(p: HubParams, s: HubState, w: StepWork) -> None:
    """The exact (joint) solve of every kind: damping, output, hold (see the module)."""
    m, dof, d = p.weights.shape[0], p.dof, p.feedthrough
    kind = p.kind
    w.braked[0] = False
    if kind == KIND_NONE:
        for i in range(m):
            w.alpha[i] = 0.0
            w.gain[i] = 0.0
        for k in range(dof):
            w.output[k] = w.free[k]
            w.direction[k] = w.free[k]
        return
    p2 = dot(w.free, w.free)
    robust_held = False
    if kind == KIND_TCOPC:
        c, robust_held = tcopc_damping(p, s, w, p2)
        if c != BRAKE:      # c ≤ the cap already: the carry split fits the bounds
            split_total(p, c, w.alpha, False)
    elif kind == KIND_WAVE:     # the fixed wave damping b_i of every link
        c = 0.0
        for i in range(m):
            c = c + p.wave_impedance[i]
            w.alpha[i] = p.wave_impedance[i]
    else:
        c = link_damping(p, s, w, p2)
    if c == BRAKE:
        # infinite damping holds the hub; its damping force is p_F/d, shared (the robust
        # hold: the force that holds every hub of the error box, direction set above)
        w.braked[0] = True
        shares = 0.0
        for i in range(m):
            if kind == KIND_TCOPC:
                w.alpha[i] = p.hold_alpha[i]
                w.gain[i] = p.hold_shares[i]
            else:
                w.gain[i] = w.link_shares[i]
            shares = shares + w.gain[i]
        for k in range(dof):
            if robust_held:
                w.output[k] = w.free[k] - d * shares * w.direction[k]
            else:
                w.output[k] = 0.0
                w.direction[k] = w.free[k] / d
        return
    scale = 1.0 / (1.0 + d * c)
    for k in range(dof):
        w.output[k] = w.free[k] * scale
        w.direction[k] = w.output[k]
    for i in range(m):
        w.gain[i] = w.alpha[i]


def solve_explicit(p: HubParams, s: HubState, w: StepWork) -> None:
    """The paper's rule on the measured output (the previous velocity): ``c = −E_obs/(ΔT·yᵀy)``
    where the observed energy including this step's exchange is negative."""
    m, dof, dt = p.weights.shape[0], p.dof, p.dt
    w.braked[0] = False
    for k in range(dof):
        w.output[k] = s.velocity[k]
        w.direction[k] = s.velocity[k]
    y2 = dot(w.output, w.output)
    if p.kind == KIND_NONE:
        for i in range(m):
            w.alpha[i] = 0.0
    elif p.kind == KIND_TCOPC:
        e_obs = s.energy[0] / dt + p.xi * y2 + dot(w.force_sum, w.output)
        split_total(p, solve_explicit_total_damping(e_obs, y2, math.inf), w.alpha, True)
    elif p.kind == KIND_WAVE:
        for i in range(m):
            w.alpha[i] = p.wave_impedance[i]
    else:
        for i in range(m):
            acc = 0.0
            for k in range(dof):
                acc = acc + s.forces[i, k] * w.output[k]
            if p.kind == KIND_TDPN:
                budget = ((s.held[i, dof] + p.tdpn_reserve) - s.port_out[i]) / dt
            else:
                budget = s.link_energy[i] / dt
            w.alpha[i] = min(solve_explicit_total_damping(budget + acc, y2, math.inf),
                             p.alpha_max[i])
    for i in range(m):
        w.gain[i] = w.alpha[i]
