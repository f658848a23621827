"""Bounded damping: the ``redistribute`` policy (issue 10 §4) and ``carry`` left as it was.

* the split is the optimum of ``min αᵀQα`` s.t. ``Σα = c``, ``0 ≤ α ≤ α_max``:
  checked against scipy.optimize, against an enumeration of active sets, and by
  its KKT certificate, on random diagonal and full SPD Q and random bounds;
* in closed loop: α ≥ 0, α ≤ α_max, E ≥ 0 at every step until every link is at
  its bound, the links below their bounds share as Q prescribes;
* unbounded or never-binding, ``redistribute`` is bit-identical to ``carry``.
"""

from __future__ import annotations

import itertools
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import Bounds, LinearConstraint, minimize

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.core.weights import (
    BoundedSplit,
    bounded_split,
    distribution_weights,
    validate_q,
    water_fill,
)
from tcopc_ros.errors import ConfigError

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 100
PROPS = settings(max_examples=EXAMPLES, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow])


def random_problem(rng: np.random.Generator, full: bool):
    """A random SPD Q with non-negative weights, bounds (some infinite) and a feasible total."""
    m = int(rng.integers(2, 7))
    while True:
        if full:
            a = rng.normal(size=(m, m))
            q = a @ a.T + 0.2 * np.eye(m)
        else:
            q = np.diag(10.0 ** rng.uniform(-3, 3, m))
        try:
            q = validate_q(q, m)
            distribution_weights(q)
            break
        except ConfigError:
            continue
    bounds = 10.0 ** rng.uniform(-2, 2, m)
    if rng.random() < 0.3:
        bounds[rng.integers(m)] = math.inf
    cap = float(bounds.sum()) if np.all(np.isfinite(bounds)) else 10.0 * float(
        bounds[np.isfinite(bounds)].sum() + 1.0)
    total = cap * float(rng.uniform(0.01, 0.999))
    return q, bounds, total


def kkt_residual(alpha, q, bounds, total) -> float:
    """Largest violation of the optimality conditions, relative to the gradient's scale."""
    g = q @ alpha
    scale = max(1.0, float(np.max(np.abs(g))))
    free = (alpha > 1e-12 * total) & (alpha < bounds * (1 - 1e-12))
    at_zero = alpha <= 1e-12 * total
    at_upper = ~free & ~at_zero
    # ν: the common gradient of the free links (any value in the bound-consistent range)
    nu = float(np.mean(g[free])) if np.any(free) else float(
        np.max(g[at_upper], initial=-np.inf) if np.any(at_upper) else np.min(g[at_zero]))
    worst = abs(float(alpha.sum()) - total) / max(total, 1e-300)
    worst = max(worst, float(np.max(np.abs(g[free] - nu), initial=0.0)) / scale)
    worst = max(worst, float(np.max(nu - g[at_zero], initial=0.0)) / scale)   # g_i - ν ≥ 0
    worst = max(worst, float(np.max(g[at_upper] - nu, initial=0.0)) / scale)  # g_i - ν ≤ 0
    return worst


def enumerated_optimum(q, bounds, total) -> np.ndarray:
    """Optimum by trying every assignment of the links to {0, free, upper bound}."""
    m = len(bounds)
    best, best_alpha = math.inf, None
    for assign in itertools.product((-1, 0, 1), repeat=m):
        assign = np.array(assign)
        if np.any((assign == 1) & np.isinf(bounds)) or not np.any(assign == 0):
            continue
        free = assign == 0
        alpha = np.where(assign == 1, bounds, 0.0)
        n_free = int(free.sum())
        kkt = np.zeros((n_free + 1, n_free + 1))
        kkt[:-1, :-1] = q[np.ix_(free, free)]
        kkt[:-1, -1] = -1.0
        kkt[-1, :-1] = 1.0
        rhs = np.append(-q[np.ix_(free, ~free)] @ alpha[~free], total - alpha[~free].sum())
        alpha[free] = np.linalg.solve(kkt, rhs)[:-1]
        tol = 1e-10 * total
        if np.all(alpha >= -tol) and np.all(alpha <= bounds + tol):
            value = float(alpha @ q @ alpha)
            if value < best:
                best, best_alpha = value, alpha
    return best_alpha


def scipy_split(total, q, bounds):
    """The bounded split by scipy.optimize's trust-region constrained solver."""
    m = len(bounds)
    return minimize(lambda a: a @ q @ a, np.full(m, total / m), jac=lambda a: 2 * q @ a,
                    hess=lambda a: 2 * q, method="trust-constr",
                    bounds=Bounds(np.zeros(m), bounds),
                    constraints=[LinearConstraint(np.ones((1, m)), total, total)],
                    options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})


@pytest.mark.parametrize("full", [False, True])
def test_split_is_the_qp_optimum(full):
    rng = np.random.default_rng(11 if full else 12)
    for _ in range(60):
        q, bounds, total = random_problem(rng, full)
        alpha = bounded_split(total, q, bounds)
        assert np.all(alpha >= 0.0) and np.all(alpha <= bounds)
        assert alpha.sum() == pytest.approx(total, rel=1e-12)
        assert kkt_residual(alpha, q, bounds, total) < 1e-9
        # an independent solver (scipy): never a better feasible point
        ref = scipy_split(total, q, bounds)
        ours, theirs = float(alpha @ q @ alpha), float(ref.x @ q @ ref.x)
        assert ours <= theirs * (1 + 1e-7)
        assert theirs <= ours * (1 + 1e-3)  # and scipy did find (about) the same optimum
        # and the exact optimum by enumeration
        if len(bounds) <= 5:
            np.testing.assert_allclose(alpha, enumerated_optimum(q, bounds, total),
                                       rtol=0, atol=1e-9 * total)


def test_water_fill_keeps_the_ratios_of_the_free_links():
    rng = np.random.default_rng(5)
    for _ in range(200):
        m = int(rng.integers(2, 9))
        w = 10.0 ** rng.uniform(-3, 3, m)
        w = (w / w.sum()).tolist()
        bounds = (10.0 ** rng.uniform(-2, 2, m)).tolist()
        total = sum(bounds) * float(rng.uniform(0.0, 0.999))
        alpha = water_fill(total, w, bounds)
        assert all(0.0 <= a <= b for a, b in zip(alpha, bounds))
        assert sum(alpha) == pytest.approx(total, rel=1e-12, abs=1e-300)
        levels = [a / wi for a, wi, b in zip(alpha, w, bounds) if a < b]
        assert levels and max(levels) == pytest.approx(min(levels), rel=1e-12)
        # a saturated link would take more at the common level
        assert all(b <= levels[0] * wi * (1 + 1e-12) for a, wi, b in zip(alpha, w, bounds)
                   if a == b)


def test_split_fits_then_water_fills_then_saturates():
    q = validate_q([1.0, 1e-4, 1.0], 3)
    w = distribution_weights(q)
    split = BoundedSplit(q, w, np.array([10.0, 1.0, 10.0]))
    assert split.total_max == 21.0
    assert split.split(0.5) == [0.5 * x for x in w]          # fits: c·w, as unbounded
    alpha = split.split(5.0)                                  # node 2 saturates
    assert alpha[1] == 1.0 and alpha[0] == pytest.approx(2.0) and alpha[2] == alpha[0]
    assert split.split(21.0) == [10.0, 1.0, 10.0]
    assert split.split(1e9) == [10.0, 1.0, 10.0]


def make_core(q, bounds, policy, kind="tcopc", solver="exact", dof=1, xi=15.0):
    hub = ImplicitEulerHub(HubModel(0.5, 15.0, 1.0), 1e-3)
    cfg = ControllerConfig.build(kind, solver, q, len(bounds) if bounds is not None else len(q),
                                 xi, bounds, policy)
    return HubCore(hub, cfg, dof)


@st.composite
def bounded_runs(draw):
    m = draw(st.integers(1, 5))
    full = m > 1 and draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if full:
        while True:
            a = rng.normal(size=(m, m))
            q = a @ a.T + 0.3 * np.eye(m)
            if np.all(np.linalg.solve(q, np.ones(m)) > 0):
                break
        q = q.tolist()
    else:
        q = (10.0 ** rng.uniform(-4, 4, m)).tolist()
    bounds = (10.0 ** rng.uniform(-1, 3, m)).tolist()
    dof = draw(st.integers(1, 2))
    solver = draw(st.sampled_from(["exact", "exact", "explicit"]))
    steps = draw(st.integers(5, 60))
    scale = 10.0 ** draw(st.floats(-2, 4))
    return dict(q=q, bounds=bounds, dof=dof, solver=solver, steps=steps, scale=scale,
                seed=draw(st.integers(0, 2**32 - 1)))


@PROPS
@given(run=bounded_runs())
def test_redistribute_in_closed_loop(run):
    """α within [0, α_max], E ≥ 0 until every link saturates, free links share as Q says."""
    m, dof = len(run["bounds"]), run["dof"]
    core = make_core(run["q"], run["bounds"], "redistribute", solver=run["solver"], dof=dof)
    q, bounds = core.config.q, np.asarray(run["bounds"])
    rng = np.random.default_rng(run["seed"])
    all_saturated = False
    scale = 1.0
    forces = np.zeros((m, dof))
    for n in range(run["steps"]):
        f_op = rng.normal(size=dof) * run["scale"] if n % 7 == 0 else np.zeros(dof)
        step = core.step(f_op, forces)
        # active nodes: a delayed, amplified echo of the hub's motion
        forces = -rng.uniform(5, 80, size=(m, 1)) * step.output[None, :]
        alpha = step.alpha
        assert not step.braked
        assert np.all(alpha >= 0.0) and np.all(alpha <= bounds)
        c = float(alpha.sum())
        if c > 0 and not np.all(alpha >= bounds):
            assert kkt_residual(alpha, q, bounds, c) < 1e-7
        all_saturated |= bool(np.all(alpha >= bounds * (1 - 1e-12)))
        scale = max(scale, abs(step.energy_uncontrolled), step.operator_work,
                    float(np.abs(step.dissipated).sum()))
        if not all_saturated and run["solver"] == "exact":
            assert step.energy >= -1e-9 * scale


def test_redistribute_compensates_what_carry_cannot():
    """One tight bound: carry caps the total at its saturation and runs a deficit,
    redistribute keeps E ≥ 0 with the other links taking the rest."""
    results = {}
    for policy in ("carry", "redistribute"):
        core = make_core([1.0, 1.0, 1.0], [0.5, 1e3, 1e3], policy, xi=0.0)
        forces = np.zeros((3, 1))
        energies = []
        for n in range(400):
            step = core.step([100.0 if n == 0 else 0.0], forces)
            forces = np.full((3, 1), -15.0 * step.output[0])
            energies.append(step.energy)
            assert np.all(step.alpha <= [0.5, 1e3, 1e3])
        results[policy] = min(energies)
    assert results["carry"] < -1e-3
    assert results["redistribute"] >= -1e-12


@pytest.mark.parametrize("bounds, force_scales", [
    (None, [0.0, 1.0, 300.0]),            # unbounded: the policies are the same code path
    ([1e6, 1e6, 1e6], [0.0, 1.0, 3.0]),   # bounds that never bind on these signals
])
@pytest.mark.parametrize("solver", ["exact", "explicit"])
@pytest.mark.parametrize("dof", [1, 2])
def test_redistribute_without_binding_bounds_is_carry_bit_for_bit(bounds, force_scales, solver,
                                                                   dof):
    rng = np.random.default_rng(3)
    a = make_core([1.0, 1e-2, 3.0], bounds, "carry", solver=solver, dof=dof)
    b = make_core([1.0, 1e-2, 3.0], bounds, "redistribute", solver=solver, dof=dof)
    for _ in range(300):
        f_op = (rng.normal(size=dof) * 50).tolist()
        rows = (rng.normal(size=(3, dof)) * rng.choice(force_scales)).tolist()
        raw_a, raw_b = a.step_raw(f_op, rows), b.step_raw(f_op, rows)
        assert repr(raw_a) == repr(raw_b)
        if bounds is not None:
            assert max(raw_a[4]) < 0.5 * bounds[0]  # the case is what it claims to be


def test_held_hub_goes_to_the_unbounded_links():
    """Mixed bounds under redistribute: only the unbounded links can hold the hub."""
    core = make_core([1.0, 2.0, 1.0], [1.0, math.inf, math.inf], "redistribute", xi=0.0)
    # a large force the nodes push with while the hub has no budget: only holding helps
    step = core.step([0.0], [[-100.0], [-100.0], [-100.0]])
    assert step.braked
    assert step.alpha[0] == 1.0 and math.isinf(step.alpha[1]) and math.isinf(step.alpha[2])
    damping_force = step.forces_modified - step.forces_received
    assert damping_force[0, 0] == 0.0
    # the unbounded links share as Q restricted to them prescribes: 1/2 : 1/1
    assert damping_force[2, 0] == pytest.approx(2.0 * damping_force[1, 0], rel=1e-12)
    assert step.energy >= 0.0


def test_policy_is_validated(tmp_path):
    with pytest.raises(ConfigError, match=r"^bound_policy: expected one of carry, redistribute"):
        ControllerConfig.build("tcopc", "exact", [1.0], 1, 15.0, None, "spread")
    from tcopc_ros.scenario import load_scenario, parse_scenario

    raw = dict(load_scenario("paper-impulse").source)
    raw["controller"] = dict(raw.get("controller", {}), bound_policy="spread")
    with pytest.raises(ConfigError) as info:
        parse_scenario(raw)
    assert info.value.field == "controller.bound_policy"
    raw["controller"]["bound_policy"] = "redistribute"
    assert parse_scenario(raw).controller.bound_policy == "redistribute"


def test_hub_node_parameters_carry_the_policy():
    from tcopc_ros.scenario import load_scenario, parse_scenario
    from tcopc_ros.wire.hub_driver import hub_core_from_params
    from tcopc_ros.wire.node_params import scenario_to_params

    raw = dict(load_scenario("paper-sine").source)
    raw["controller"] = dict(raw.get("controller", {}), alpha_max=[5.0, 50.0, 500.0],
                             bound_policy="redistribute")
    params = scenario_to_params(parse_scenario(raw))["hub"]
    assert params["bound_policy"] == "redistribute"
    core = hub_core_from_params(params)
    assert core.config.bound_policy == "redistribute"
    assert core.config.total_damping_max == 555.0
    with pytest.raises(ConfigError, match="bound_policy"):
        hub_core_from_params({**params, "bound_policy": "spread"})
