"""Scalar closed-form damping solves (tcopc_ros.core.damping).

Notation as in the module: e = E_prev/ΔT, p2 = p_Fᵀp_F, g = Fᵀp_F, d the hub
feedthrough, ξ the hub index, c the total damping. The energy after a step is
ΔT·(e + (ξ + c)·p2/(1+dc)² + g/(1+dc)).
"""

from __future__ import annotations

import math
import os
from decimal import Decimal, localcontext
from fractions import Fraction

import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from tcopc_ros.core.damping import (
    BRAKE,
    energy_after,
    solve_exact_total_damping,
    solve_explicit_total_damping,
    solve_link_damping_exact,
)

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 300
PROPS = settings(max_examples=EXAMPLES, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow])


def magnitudes(low_exp: int = -12, high_exp: int = 6, denormal: bool = True):
    """Non-negative floats spanning 0, tiny and large values (1e-12 … 1e6, and 1e-300)."""
    return st.one_of(
        st.just(0.0),
        st.sampled_from(([1e-300] if denormal else []) + [1e-12, 1e-6, 1.0, 1e3, 1e6]),
        st.builds(lambda m, x: m * 10.0 ** x, st.floats(1.0, 10.0),
                  st.integers(low_exp, high_exp)),
    )


signed = st.builds(lambda m, s: m * s, magnitudes(), st.sampled_from([1.0, -1.0]))


def consistent_g(p2: float, r: float) -> float:
    """g = Fᵀp_F for a force of size |r| along ±p_F: |g| ≤ |F|·√p2 (g = 0 when p2 = 0)."""
    return r * math.sqrt(p2)


feedthrough = st.builds(lambda m, x: m * 10.0 ** x, st.floats(1.0, 10.0), st.integers(-6, 1))


def exact_energy(e, p2, g, d, xi, c) -> Fraction:
    """energy_after in exact rational arithmetic (no round-off at all)."""
    e, p2, g, d, xi, c = (Fraction(v) for v in (e, p2, g, d, xi, c))
    s = 1 / (1 + d * c)
    return e + (xi + c) * p2 * s * s + g * s


def exact_minimal_root(e, p2, g, d, xi) -> Decimal | None:
    """Smallest c ≥ 0 with energy ≥ 0, from exactly computed quadratic coefficients.

    None when no finite c ≥ 0 works.
    """
    E, P, G, D, X = (Fraction(v) for v in (e, p2, g, d, xi))
    a0 = E + X * P + G
    if a0 >= 0 or P == 0:
        return Decimal(0)
    a2, a1 = E * D * D, 2 * E * D + P + D * G
    with localcontext() as ctx:
        ctx.prec = 60
        A2, A1, A0 = (Decimal(x.numerator) / Decimal(x.denominator) for x in (a2, a1, a0))
        if a2 == 0:
            return -A0 / A1 if a1 > 0 else None
        disc = A1 * A1 - 4 * A2 * A0
        return (-A1 + disc.sqrt()) / (2 * A2) if a1 < 0 else 2 * A0 / (-A1 - disc.sqrt())


# ---------------------------------------------------------------- exact solver
@PROPS
@given(e=magnitudes(), p2=magnitudes(denormal=False), r=signed, d=feedthrough,
       xi=magnitudes(-3, 3))
@example(e=0.0, p2=1.0, r=-20.0, d=0.01, xi=15.0)
@example(e=1e-300, p2=1.0, r=-20.0, d=0.01, xi=15.0)
@example(e=1.0, p2=1e6, r=-1e3, d=10.0, xi=0.0)
def test_exact_solution_keeps_energy_nonnegative_and_is_minimal(e, p2, r, d, xi):
    g = consistent_g(p2, r)
    c = solve_exact_total_damping(e, p2, g, d, xi)
    assert c >= 0.0
    assert energy_after(e, p2, g, d, xi, c) >= 0.0
    c_star = exact_minimal_root(e, p2, g, d, xi)
    if c == BRAKE:
        # Only when no finite damping suffices, or the finite one is so large that
        # the hub is held anyway (output reduced by more than 1e9).
        assert c_star is None or c_star * Decimal(d) > Decimal(1e9), (
            f"braked although c = {c_star} suffices")
        return
    # Round-off free check of the guarantee.
    scale = e + xi * p2 + abs(g) + c * p2
    assert exact_energy(e, p2, g, d, xi, c) >= -1e-12 * scale
    if c == 0.0:
        # No damping was applied: then none was needed (or nothing could be dissipated).
        assert p2 == 0.0 or e + xi * p2 + g >= 0.0
        return
    # Just-needed: 1e-6 less damping than returned breaks the energy condition,
    # unless c is so small that its contribution is at round-off level.
    lower = c * (1.0 - 1e-6)
    tiny = c * p2 <= 1e-9 * (e + xi * p2 + abs(g))
    held = c * d > 1e9  # y reduced by > 1e9: effectively braked, overflow territory
    # (a positive energy at ``lower`` below the round-off of its terms is no room: it
    # happens at the bottom of the float range, e.g. 5e-300 J with e ~ 1e-300)
    room = energy_after(e, p2, g, d, xi, lower) > 1e-15 * scale
    # terms near the subnormal range (|g| ~ 1e-300) have lost their relative precision
    subnormal = scale < 1e-280
    assert not room or tiny or held or subnormal
    # ... and agrees with the root computed in 60-digit arithmetic.
    assert c_star is not None
    if not tiny:
        assert Decimal(c) == pytest.approx(c_star, rel=Decimal("1e-6"))


@PROPS
@given(e=magnitudes(), p2=magnitudes(), r=signed, d=feedthrough, xi=magnitudes(-3, 3),
       cap=magnitudes(-3, 4))
def test_exact_solution_respects_upper_bound(e, p2, r, d, xi, cap):
    assume(cap > 0.0)
    g = consistent_g(p2, r)
    free = solve_exact_total_damping(e, p2, g, d, xi)
    capped = solve_exact_total_damping(e, p2, g, d, xi, cap)
    assert capped == min(free, cap)


def test_no_damping_when_energy_suffices():
    # e + ξP + g = 1 + 15 - 10 > 0
    assert solve_exact_total_damping(1.0, 1.0, -10.0, 0.01, 15.0) == 0.0


def test_no_damping_possible_without_free_motion():
    # p2 = 0: y = 0 whatever c is; nothing can be dissipated now (deficit carried).
    assert solve_exact_total_damping(-5.0, 0.0, 0.0, 0.01, 15.0) == 0.0


def test_known_value_linear_case():
    # e = 0 → A2 = 0, c = -A0/A1 with A0 = ξP + G = 15 - 20 = -5, A1 = P + dG = 0.8.
    c = solve_exact_total_damping(0.0, 1.0, -20.0, 0.01, 15.0)
    assert c == pytest.approx(6.25, rel=1e-12)
    assert energy_after(0.0, 1.0, -20.0, 0.01, 15.0, c) >= 0.0
    assert energy_after(0.0, 1.0, -20.0, 0.01, 15.0, 6.25 * (1 - 1e-9)) < 0.0


def test_known_value_quadratic_case():
    # e = 2, P = 1, G = -40, d = 0.1, ξ = 1: A2 = 0.02, A1 = 0.4 + 1 - 4 = -2.6, A0 = -37.
    e, p2, g, d, xi = 2.0, 1.0, -40.0, 0.1, 1.0
    a2, a1, a0 = e * d * d, 2 * e * d + p2 + d * g, e + xi * p2 + g
    expected = (-a1 + math.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    c = solve_exact_total_damping(e, p2, g, d, xi)
    assert c == pytest.approx(expected, rel=1e-12)
    assert energy_after(e, p2, g, d, xi, c) == pytest.approx(0.0, abs=1e-9)


def test_brake_when_no_finite_damping_suffices():
    # e = 0 and P + dG < 0: (ξ+c)P + G(1+dc) < 0 for every c ≥ 0.
    c = solve_exact_total_damping(0.0, 1.0, -200.0, 0.01, 15.0)
    assert c == BRAKE
    assert energy_after(0.0, 1.0, -200.0, 0.01, 15.0, c) == 0.0
    assert solve_exact_total_damping(0.0, 1.0, -200.0, 0.01, 15.0, c_max=50.0) == 50.0


def test_energy_after_brake_is_previous_energy():
    assert energy_after(3.5, 1.0, -1e6, 0.01, 15.0, BRAKE) == 3.5


# ------------------------------------------------- notes §5.3: cancellation-free root
@pytest.mark.parametrize("e", [1e-300, 0.0])
def test_cancellation_free_root_when_previous_energy_vanishes(e):
    p2, g, d, xi = 1.0, -20.0, 0.01, 15.0
    a2, a1, a0 = e * d * d, 2 * e * d + p2 + d * g, e + xi * p2 + g
    # The textbook root (-A1 + √(A1²-4A2A0))/(2A2) loses c entirely: √D rounds to A1
    # (e = 1e-300) or the formula is 0/0 (e = 0).
    with_textbook = None
    if a2 > 0.0:
        with_textbook = (-a1 + math.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
        assert with_textbook == 0.0
        assert energy_after(e, p2, g, d, xi, with_textbook) < 0.0
    else:
        with pytest.raises(ZeroDivisionError):
            (-a1 + math.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    c = solve_exact_total_damping(e, p2, g, d, xi)
    assert c == pytest.approx(6.25, rel=1e-9)
    assert energy_after(e, p2, g, d, xi, c) >= 0.0


# ---------------------------------------------------------------- explicit rule
def test_explicit_rule_values():
    assert solve_explicit_total_damping(-3.0, 2.0) == 1.5
    assert solve_explicit_total_damping(-3.0, 2.0, c_max=1.0) == 1.0
    assert solve_explicit_total_damping(0.0, 2.0) == 0.0
    assert solve_explicit_total_damping(4.0, 2.0) == 0.0
    assert solve_explicit_total_damping(-3.0, 0.0) == 0.0
    assert solve_explicit_total_damping(-3.0, math.nan) == 0.0


@PROPS
@given(e_obs=signed, y2=magnitudes())
def test_explicit_rule_zeroes_observed_energy(e_obs, y2):
    c = solve_explicit_total_damping(e_obs, y2)
    assert c >= 0.0
    if e_obs < 0.0 and y2 > 0.0 and math.isfinite(c):
        assert e_obs + c * y2 == pytest.approx(0.0, abs=1e-12 * abs(e_obs))


# ------------------------------------------------- per-link (decentralized) solve
@PROPS
@given(data=st.data(), m=st.integers(1, 5), p2=magnitudes(denormal=False), d=feedthrough)
def test_link_solve_keeps_every_link_nonnegative(data, m, p2, d):
    link_e = data.draw(st.lists(magnitudes(), min_size=m, max_size=m))
    link_g = [consistent_g(p2, r) for r in data.draw(st.lists(signed, min_size=m, max_size=m))]
    alphas, c = solve_link_damping_exact(link_e, link_g, p2, d, [math.inf] * m)
    assert len(alphas) == m
    assert all(a >= 0.0 for a in alphas)
    if c == BRAKE:
        return
    assert sum(alphas) == pytest.approx(c, rel=1e-6, abs=1e-12)
    s = 1.0 / (1.0 + d * c)
    for e_i, g_i, a_i in zip(link_e, link_g, alphas):
        scale = max(e_i, abs(g_i) * s, a_i * s * s * p2, 1e-300)
        assert e_i + s * g_i + a_i * s * s * p2 >= -1e-9 * scale


def test_link_solve_tiny_free_motion_does_not_crash():
    # Regression (damping.py, solve_link_damping_exact, needs(); fixed in 3f25563):
    # with a tiny but non-zero free response (|p_F| = 1e-150 m/s, e.g. a
    # long-decayed impulse response) s*s*p2 underflowed to 0.0 at the bisection's
    # lower end and needs() raised ZeroDivisionError instead of returning a damping.
    p2 = 1e-300
    link_g = [-1.0 * math.sqrt(p2)]  # a 1 N force against the motion
    alphas, c = solve_link_damping_exact([0.0], link_g, p2, 1.0, [math.inf])
    assert alphas[0] >= 0.0
    if c != BRAKE:
        s = 1.0 / (1.0 + c)
        assert link_g[0] * s + alphas[0] * s * s * p2 >= -1e-9 * abs(link_g[0])


def test_capped_infeasible_step_does_not_worsen_the_deficit():
    # Regression, fixed in cbf11da (damping.py, solve_exact_total_damping, concave
    # branch `a2 < 0`): with
    # a carried deficit (e < 0, only possible with a damping bound) and no c ≥ 0
    # that restores E ≥ 0, the solver returned c_max (or BRAKE) even when damping
    # *lowered* the energy: here the nodes absorb power (g > 0), and damping the
    # hub reduces that absorption. e = -10, P = 1, g = 5, d = 1, ξ = 0, c_max = 1:
    # E(0)/ΔT = -5 but E(c_max)/ΔT = -7.25 (and E(BRAKE)/ΔT = -10 without a bound).
    # Expected: never end below what no damping gives (argmax of E over [0, c_max]).
    e, p2, g, d, xi = -10.0, 1.0, 5.0, 1.0, 0.0
    for cap in (1.0, math.inf):
        c = solve_exact_total_damping(e, p2, g, d, xi, cap)
        assert energy_after(e, p2, g, d, xi, c) >= energy_after(e, p2, g, d, xi, 0.0), (cap, c)


@PROPS
@given(e=magnitudes(), p2=magnitudes(denormal=False), r=signed, d=feedthrough,
       xi=magnitudes(-3, 3), cap=st.one_of(st.just(math.inf), magnitudes(-3, 4)))
def test_carried_deficit_damping_is_feasible_or_best_effort(e, p2, r, d, xi, cap):
    """Under a carried deficit (e < 0): E ≥ 0 if reachable, else no c in [0, c_max] does better.

    (e = 0 is no deficit: where only the held hub reaches E ≥ 0 the bound is the answer,
    test_exact_solution_respects_upper_bound; hypothesis found e = 0 here once.)"""
    assume(e > 0.0)
    e = -e
    g = consistent_g(p2, r)
    if not cap > 0.0:
        cap = 1.0
    c = solve_exact_total_damping(e, p2, g, d, xi, cap)
    assert 0.0 <= c <= cap
    got = energy_after(e, p2, g, d, xi, c)
    if got >= 0.0:
        return
    finite_cap = cap if math.isfinite(cap) else 1e12 / d
    grid = [0.0, cap] + [finite_cap * x for x in
                         (1e-9, 1e-6, 1e-4, 1e-3, 0.01, 0.03, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99)]
    best = max(energy_after(e, p2, g, d, xi, x) for x in grid)
    scale = abs(e) + xi * p2 + abs(g) + (c * p2 if math.isfinite(c) else 0.0)
    assert got >= best - 1e-9 * scale, (c, got, best)
