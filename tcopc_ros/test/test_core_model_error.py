"""``hub.model_error``: the controller solves with a hub model the simulated hub does not have.

The statements tested: with a device equal to the model the hub core computes what it does
without one; the device's true closed-loop energy differs from the observed one only by the
index the observer credits (``Σ ΔT (ξ_dev − ξ) yᵀy``), so an observer whose ξ is at most the
device's never over-counts (``true_energy ≥ energy`` at every step); the summary's verdict
(``passive``, the deficit) is the true one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenario_edit import edited_raw, refused

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import parse_scenario
from tcopc_ros.sim.simulator import simulate
from tcopc_ros.sim.summary import summarize
from tcopc_ros.wire.node_params import scenario_to_params

DT = 1e-3


def _drive(core: HubCore, rng, steps: int = 800):
    """Random operator and node forces; yields after every step."""
    m, dof = core.config.n_nodes, core.dof
    for _ in range(steps):
        f_op = rng.normal(0.0, 5.0, dof).tolist()
        rows = rng.normal(0.0, 10.0, (m, dof)).tolist()
        yield core.step_raw(f_op, rows)


def _config(kind: str, m: int, xi: float, solver: str = "exact") -> ControllerConfig:
    return ControllerConfig.build(kind, solver, [1.0, 2.0, 4.0][:m], m, xi)


@pytest.mark.parametrize("kind", ["tcopc", "tdpa", "none"])
def test_a_device_equal_to_the_model_changes_nothing(kind):
    model = HubModel(0.5, 15.0, 1.0)
    plain = HubCore(ImplicitEulerHub(model, DT), _config(kind, 3, 10.0), 1)
    twin = HubCore(ImplicitEulerHub(model, DT), _config(kind, 3, 10.0), 1,
                   device=ImplicitEulerHub(model, DT))
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    flips = 0
    for a, b in zip(_drive(plain, rng_a), _drive(twin, rng_b)):
        # y = p/(1 + d·c) there, p − d·c·y′ here: equal to round-off, and a hold decided at
        # its threshold may flip on it (then y is ~0 either way)
        assert np.allclose(a[0], b[0], rtol=1e-7, atol=1e-9)
        flips += a[7] != b[7]
    assert flips <= 40                  # of 800 steps
    assert math.isclose(plain.energy, twin.energy, rel_tol=1e-6, abs_tol=1e-6)
    assert twin.index_gap_energy == 0.0 and twin.true_energy == twin.energy


@pytest.mark.parametrize("solver", ["exact", "explicit"])
@pytest.mark.parametrize("seed", range(6))
def test_an_observer_that_credits_at_most_the_devices_index_never_over_counts(seed, solver):
    rng = np.random.default_rng(seed)
    believed = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                        float(rng.choice([0.0, 1.0, 30.0])))
    errors = rng.uniform(-0.4, 0.4, 3)
    device = HubModel(believed.mass * (1 + errors[0]), believed.damping * (1 + errors[1]),
                      believed.stiffness * (1 + errors[2]))
    # the robust setting of docs/usable.md: ξ = the least damping within the error bound
    xi = min(believed.damping / 1.4, device.damping)
    core = HubCore(ImplicitEulerHub(believed, DT), _config("tcopc", 3, xi, solver), 2,
                   device=ImplicitEulerHub(device, DT), device_xi=device.damping)
    for _step in _drive(core, rng):
        assert core.index_gap_energy >= 0.0
        assert core.true_energy >= core.energy


def test_the_device_moves_under_the_commanded_damping_force():
    """One exact step by hand: the damping force is α·y′ with the believed prediction y′,
    the device's velocity its own implicit-Euler response to it."""
    believed, device = HubModel(0.5, 15.0, 1.0), HubModel(0.6, 12.0, 1.5)
    core = HubCore(ImplicitEulerHub(believed, DT), _config("tcopc", 1, 15.0), 1,
                   device=ImplicitEulerHub(device, DT), device_xi=12.0)
    core.energy = 1e-6          # a small budget: the solve must add damping to keep E ≥ 0
    y, _held, gain, direction, alpha, *_ = core.step_raw([2.0], [[-30.0]])
    d_b = 1.0 / (believed.mass / DT + believed.damping + believed.stiffness * DT)
    d_d = 1.0 / (device.mass / DT + device.damping + device.stiffness * DT)
    c = alpha[0]
    assert c > 0.0
    predicted = d_b * (2.0 + 30.0) / (1.0 + d_b * c)
    assert math.isclose(direction[0], predicted, rel_tol=1e-12)
    assert math.isclose(y[0], d_d * (2.0 + 30.0) - d_d * c * predicted, rel_tol=1e-12)
    assert core.velocity.tolist() == list(y)


# ------------------------------------------------------------------ scenario and summary
def _paper_sine(**hub):
    return edited_raw(duration=2.0, hub=hub)


def test_model_error_builds_the_believed_model():
    sc = parse_scenario(_paper_sine(model_error={"mass": 0.2, "damping": -0.5}))
    true = sc.hub
    assert sc.hub_believed.mass == pytest.approx(1.2 * true.mass)
    assert sc.hub_believed.damping == pytest.approx(0.5 * true.damping)
    assert sc.hub_believed.stiffness == true.stiffness
    assert sc.xi == pytest.approx(0.5 * true.damping)         # the believed index
    assert sc.device_xi == pytest.approx(true.damping)
    exact = parse_scenario(_paper_sine(model_error=0.0))
    assert exact.hub_believed is None and exact.device_xi is None


@pytest.mark.parametrize("value, field", [
    (-1.0, "hub.model_error"), (10.5, "hub.model_error"), ("0.2", "hub.model_error"),
    (True, "hub.model_error"), (math.nan, "hub.model_error"),
    ({"mass": -2.0}, "hub.model_error.mass"), ({"inertia": 0.1}, "hub.model_error.inertia")])
def test_a_bad_model_error_names_the_field(value, field):
    assert refused(hub={"model_error": value}).field == field


def test_the_verdict_is_the_true_networks():
    """+20 % on every parameter: the observer credits 20 % more damping than the hub has; its
    own energy stays near zero while the true one is deeply negative."""
    over = summarize(simulate(parse_scenario(_paper_sine(model_error=0.2))))
    assert over["true_min_energy"] < over["min_energy"] - 1.0
    assert not over["passive"]
    assert over["uncompensated_deficit"] == pytest.approx(-over["true_min_energy"])
    exact = summarize(simulate(parse_scenario(_paper_sine())))
    assert exact["true_min_energy"] == exact["min_energy"] and exact["passive"]


def test_the_node_network_refuses_a_model_error():
    with pytest.raises(ConfigError) as err:
        scenario_to_params(parse_scenario(_paper_sine(model_error=0.1)))
    assert err.value.field == "hub.model_error"


def test_the_hub_node_runs_the_robust_solve():
    from tcopc_ros.wire.hub_driver import hub_core_from_params

    sc = parse_scenario(_paper_sine(model_error_bound=0.2))
    params = scenario_to_params(sc)["hub"]
    assert params["model_error_bound"] == 0.2
    core = hub_core_from_params(params)
    assert core.config.robust and core.config.xi == pytest.approx(sc.hub.damping / 1.2)
    offline = HubCore(ImplicitEulerHub(sc.hub, sc.dt), sc.controller, sc.dof)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    for a, b in zip(_drive(core, rng_a, 300), _drive(offline, rng_b, 300)):
        assert a[0] == b[0] and a[5] == b[5]          # the same solve, bit for bit
    with pytest.raises(ConfigError) as err:         # more than the bound lets it credit
        hub_core_from_params({**params, "xi": sc.hub.damping})
    assert err.value.field == "parameter xi"
    with pytest.raises(ConfigError) as err:
        hub_core_from_params({**params, "model_error_bound": 1.0})
    assert err.value.field == "parameter model_error_bound"


def test_the_error_bound_credits_the_least_index_within_it():
    sc = parse_scenario(_paper_sine(model_error={"damping": 0.2}, model_error_bound=0.25))
    assert sc.xi == pytest.approx(1.2 * sc.hub.damping / 1.25)
    assert sc.xi <= sc.device_xi
    robust = summarize(simulate(parse_scenario(_paper_sine(model_error=0.2,
                                                           model_error_bound=0.2))))
    plain = summarize(simulate(parse_scenario(_paper_sine(model_error=0.2))))
    assert robust["true_min_energy"] > plain["true_min_energy"]
    for bad in (-0.1, 1.0, math.inf, "x"):
        assert refused(hub={"model_error_bound": bad}).field == "hub.model_error_bound"
    assert refused(hub={"model_error_bound": 0.1, "xi": 5.0}).field == "hub.xi"


# ------------------------------------------------------------------ the robust exact solve
def _robust_pair(rng, bound: float, dof: int, **extra):
    """(robust core, believed-only core) on the same device within the error box (``extra``:
    more controller options, for both)."""
    believed = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                        float(rng.choice([0.0, 1.0, 30.0])))
    e = rng.uniform(-bound, bound, 3)       # believed = true × (1 + e)
    device = HubModel(believed.mass / (1 + e[0]), believed.damping / (1 + e[1]),
                      believed.stiffness / (1 + e[2]))
    xi = believed.damping / (1 + bound)
    cores = []
    for robust_bound in (bound, 0.0):
        config = ControllerConfig.build("tcopc", "exact", [1.0, 2.0, 4.0], 3, xi,
                                        model_error_bound=robust_bound, **extra)
        cores.append(HubCore(ImplicitEulerHub(believed, DT), config, dof,
                             device=ImplicitEulerHub(device, DT), device_xi=device.damping))
    return cores


@pytest.mark.parametrize("dof, extra", [
    (1, {}), (2, {}),
    (1, {"energy_reserve": 0.5, "reserve_power": 0.05}),
])
def test_the_robust_solve_keeps_the_energy_for_every_hub_within_the_bound(dof, extra):
    steps = plain_short = misses = 0
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        robust, plain = _robust_pair(rng, 0.3, dof, **extra)
        rng_a, rng_b = np.random.default_rng(seed), np.random.default_rng(seed)
        for _step in zip(_drive(robust, rng_a), _drive(plain, rng_b)):
            steps += 1
            # every step: where no damping keeps the worst hub's energy the robust hold does
            assert robust.energy >= -1e-9 * max(1.0, robust.operator_work), seed
            assert robust.true_energy >= robust.energy
            plain_short += plain.energy < -1e-9 * max(1.0, plain.operator_work)
        misses += robust.robust_misses
    assert robust.config.robust and not plain.config.robust
    # random forces of 10 N on a hub in a 30 % box: about a third of the steps need the hold
    assert misses > 0.1 * steps, (misses, steps)
    assert plain_short > 0          # the believed solve alone does not keep it
    if extra:       # the search starts from the reserve's damping: another run
        changed = 0
        for seed in range(8):
            runs = []
            for options in (extra, {}):
                core, _ = _robust_pair(np.random.default_rng(100 + seed), 0.3, dof, **options)
                runs.append([core.energy for _step in _drive(core, np.random.default_rng(seed))])
            changed += int(np.sum(np.array(runs[0]) != np.array(runs[1])))
        assert changed > 0.25 * steps, (changed, steps)


def test_no_hub_in_the_box_takes_energy_from_the_robust_hold():
    from tcopc_ros.core.robust import error_box, robust_hold_force

    rng = np.random.default_rng(77)
    for _ in range(2000):
        believed = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                            float(rng.choice([0.0, 1.0, 30.0])))
        bound = float(rng.uniform(0.0, 0.5))
        box = error_box(believed.mass, believed.damping, believed.stiffness, DT, bound)
        dof = int(rng.integers(1, 3))
        v, x, f_op = rng.normal(0, 1, dof), rng.normal(0, 0.2, dof), rng.normal(0, 20, dof)
        hold = np.empty(dof)
        robust_hold_force(v, x, f_op, box, hold)
        xi = believed.damping / (1 + bound)
        for _hub in range(5):       # hubs within the box, its corners included
            pick = rng.integers(0, 2, 3) if rng.random() < 0.3 else rng.random(3)
            m_dt, b, k = (box[r, 0] + pick[r] * (box[r, 1] - box[r, 0]) for r in range(3))
            y = (m_dt * v - k * x + f_op - hold) / (m_dt + b + k * DT)
            power = xi * float(y @ y) + float(hold @ y)
            assert power >= -1e-9 * max(1.0, float(np.abs(hold).max()) * float(np.abs(y).max()))
    # the exact model (ε = 0) holds its hub exactly
    box = error_box(0.5, 15.0, 1.0, DT, 0.0)
    robust_hold_force(np.array([0.3]), np.array([0.1]), np.array([5.0]), box, hold := np.empty(1))
    assert hold[0] == pytest.approx(0.5 / DT * 0.3 - 1.0 * 0.1 + 5.0)


def test_the_robust_solve_is_the_believed_one_where_that_already_holds():
    from tcopc_ros.core.robust import error_box, robust_energy_rate, solve_robust_damping

    box = error_box(0.5, 15.0, 1.0, DT, 0.2)
    assert box[0].tolist() == pytest.approx([0.5 / DT / 1.2, 0.5 / DT / 0.8])
    v, x = np.array([0.1]), np.array([0.0])
    args = (v, x, np.array([1.0]), np.array([0.0]), np.array([0.2]), 1.0 / 520.0, box, DT,
            12.5)
    assert solve_robust_damping(10.0, 0.0, *args, math.inf) == (0.0, True)  # plenty of energy
    c, passed = solve_robust_damping(-0.2, 0.0, *args, math.inf)      # a deficit to pay
    assert passed
    assert 0.0 < c < math.inf
    assert robust_energy_rate(-0.2, c, *args) >= 0.0 > robust_energy_rate(-0.2, 0.99 * c, *args)
    # the bound is not monotone: too much damping over-brakes the lightest hub in the box
    assert robust_energy_rate(-0.2, 1000.0, *args) < 0.0
    assert solve_robust_damping(-0.2, 0.0, *args, 1.0) == (1.0, False)  # the cap binds
    # nothing keeps a large deficit: the damping with the best bound, not the held hub
    best, passed = solve_robust_damping(-50.0, 0.0, *args, math.inf)
    assert not passed
    assert 0.0 < best < math.inf
    tried = [robust_energy_rate(-50.0, c, *args) for c in 10.0 ** np.arange(-3.0, 9.0)]
    assert robust_energy_rate(-50.0, best, *args) >= max(tried) - 1e-9


def test_a_bound_of_one_or_more_is_refused():
    with pytest.raises(ConfigError) as err:
        ControllerConfig.build("tcopc", "exact", [1.0], 1, 1.0, model_error_bound=1.0)
    assert err.value.field == "model_error_bound"


def test_a_held_start_that_passes_is_kept_where_no_damping_does():
    """The believed solve holds the hub, the held hub's bound is ≥ 0 and no damping within
    the cap passes: the hold is returned, and it passed."""
    from tcopc_ros.core.robust import error_box, robust_energy_rate, solve_robust_damping

    box = error_box(0.5, 15.0, 1.0, DT, 0.2)
    d = 1.0 / (0.5 / DT + 15.0 + DT)
    args = (np.array([-0.6388]), np.array([0.06304]), np.array([11.623]), np.array([25.891]),
            np.array([-0.3773]), d, box, DT, 12.5)
    e, cap = 3.378, 0.5e-6 / d
    assert robust_energy_rate(e, math.inf, *args) >= 0.0 > robust_energy_rate(e, cap, *args)
    c, passed = solve_robust_damping(e, math.inf, *args, cap)
    assert c == math.inf and passed is True


def test_the_robust_solve_never_ends_below_the_believed_solves_bound():
    """Its best effort includes the damping it started from (a review found a capped search
    returning the cap, with a bound below the start's)."""
    from tcopc_ros.core.robust import error_box, robust_energy_rate, solve_robust_damping

    rng = np.random.default_rng(42)
    box = error_box(0.5, 15.0, 1.0, DT, 0.3)
    for _ in range(400):
        v, x = rng.normal(0, 1, 1), rng.normal(0, 0.1, 1)
        args = (v, x, rng.normal(0, 30, 1), rng.normal(0, 30, 1), rng.normal(0, 1, 1),
                1.0 / 520.0, box, DT, 10.0)
        e, c_start = rng.normal(0, 5), float(abs(rng.normal(0, 2000)))
        cap = float(c_start * rng.uniform(1.0, 2.0)) if rng.random() < 0.5 else math.inf
        c, passed = solve_robust_damping(e, c_start, *args, cap)
        assert c == math.inf or c <= cap
        rate = robust_energy_rate(e, c, *args)
        assert rate >= robust_energy_rate(e, c_start, *args) - 1e-9
        if passed and c < math.inf:         # the verdict is the returned damping's bound
            assert rate >= 0.0
        elif not passed and c < math.inf:
            assert rate < 0.0


@pytest.mark.parametrize("limit", ["alpha_max", "force_max"])
def test_the_robust_hold_keeps_the_controllers_limits(limit):
    """With a damping bound the hub is never held (its α would be ∞): the deficit is carried;
    with a damping force limit the robust hold is used only where its force fits."""
    rng = np.random.default_rng(9)
    believed = HubModel(0.5, 15.0, 1.0)
    device = HubModel(0.5 / 1.2, 15.0 / 0.9, 1.0)
    extra = {"alpha_max": [50.0, 50.0, 50.0]} if limit == "alpha_max" else \
        {"force_max": [20.0, 40.0, 80.0]}
    config = ControllerConfig.build("tcopc", "exact", [1.0, 2.0, 4.0], 3, 15.0 / 1.3,
                                    model_error_bound=0.3, **extra)
    core = HubCore(ImplicitEulerHub(believed, DT), config, 1,
                   device=ImplicitEulerHub(device, DT), device_xi=device.damping)
    held_moving = 0
    for y, _received, gain, direction, alpha, _e, _unc, held in _drive(core, rng, 1500):
        forces = np.abs(np.asarray(gain) * float(np.linalg.norm(direction)))
        if limit == "alpha_max":
            assert not held and np.all(np.asarray(alpha) <= 50.0 + 1e-9)
        else:
            assert np.all(forces <= np.asarray(config.force_max) * (1 + 1e-9))
            held_moving += held and abs(y[0]) > 0.0
    assert core.robust_misses > 0
    if limit == "force_max":
        assert held_moving > 0          # the robust hold, where it fits
