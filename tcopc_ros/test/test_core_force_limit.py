"""Damping force limits and the energy reserve (issue 17).

``controller.force_max``, N per link:

* on random signal sequences, every damping force the controller adds stays within its
  link's limit at every step — ``|α_i·y|`` on a free step, the link's share of the holding
  force ``w_i·|p_F|/d`` on a held one — for ``tcopc``, ``tdpa`` and ``tdpn``;
* the limits bind (the tests see limited steps and a carried deficit), damping stays ≥ 0,
  TCoPC still splits by Q (``α = c·w``), and a limit that never binds changes nothing, bit
  for bit;
* where no limit binds the invariants of the unlimited controller hold (closed-loop energy
  ≥ 0); a deficit a limit forces shows in the energy and in ``uncompensated_deficit``;
* the step bounds are the largest that keep the force within the limit;
* configurations that cannot honour a limit are refused with a one-line error.

``controller.energy_reserve`` (tcopc's dissipation ahead of a deficit):

* never less damping than the plain solve (energy ≥ 0 at every step), never a held hub
  the plain solve would not hold, and the target energy reached where it can be;
* on the paper's sine it keeps the guarantee and dissipates less, with a smaller peak
  damping force, than the plain solve; under a force limit it stays within it;
* a reserve of 0 is the plain solve, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenario_edit import edited
from test_core_ports import seeded

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.damping import (
    BRAKE,
    FORCE_MARGIN,
    energy_after,
    force_bound_link,
    force_bound_total,
    force_limited_links,
    reserve_target,
    solve_exact_total_damping,
    solve_reserve_damping,
)
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import summarize


def damping_forces(core: HubCore, step) -> np.ndarray:
    """Norm of the damping force each link added in a ``step_raw`` result, N."""
    _y, _received, gain, direction, _alpha, _e, _eu, _braked = step
    return np.abs(np.asarray(gain)) * math.sqrt(sum(u * u for u in direction))


def carries_deficit(core: HubCore) -> bool:
    """Whether an observer is negative after the step (only a limit can make it so)."""
    if core.config.kind == "tcopc":
        return core.energy < 0.0
    return float(np.min(core.link_observer_energy)) < 0.0


def drive(kind: str, seed: str, force_max, steps: int = 1500, dof: int = 1, **options):
    """Run a HubCore on random forces; yields ``(core, step)`` per step."""
    rng = seeded(seed)
    m = 3
    model = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                     float(rng.choice([0.0, 30.0])))
    q = (10.0 ** rng.uniform(-2, 2, m)).tolist()
    config = ControllerConfig.build(kind, "exact", q, m, model.damping * rng.random(),
                                    force_max=force_max, **options)
    core = HubCore(ImplicitEulerHub(model, 1e-3), config, dof)
    width = core.message_width
    energy_element = np.zeros(m)
    for n in range(steps):
        f_op = [float(rng.normal(0, 20))] * dof if n % 7 == 0 else [0.0] * dof
        # active nodes: forces that push energy into the hub (sign flips now and then)
        rows = rng.normal(0, 30, (m, width))
        if width > dof:
            energy_element += np.abs(rng.normal(0, 1e-3, m))
            rows[:, dof] = energy_element
        yield core, core.step_raw(f_op, rows.tolist())


@pytest.mark.parametrize("kind", ["tcopc", "tdpa", "tdpn"])
@pytest.mark.parametrize("dof", [1, 2])
def test_every_damping_force_within_its_limit(kind, dof):
    limits = [2.0, 15.0, 60.0]
    limited = 0
    for core, step in drive(kind, f"within-{kind}-{dof}", limits, dof=dof):
        forces = damping_forces(core, step)
        assert np.all(forces <= np.asarray(limits) * (1.0 + 1e-12)), (core.steps, forces)
        alpha = np.asarray(step[4])
        assert np.all(alpha >= 0.0)
        limited += bool(np.any(forces >= np.asarray(limits) * (1.0 - 1e-6))) or \
            carries_deficit(core)
    assert limited > 20     # the limits bind: the test can fail


def test_tcopc_limited_steps_keep_the_q_split_and_carry_the_deficit():
    limits = [3.0, 3.0, 3.0]
    carried = 0
    for core, step in drive("tcopc", "split", limits):
        alpha, energy, braked = np.asarray(step[4]), step[5], step[7]
        if not braked and alpha.sum() > 0:
            assert np.allclose(alpha / alpha.sum(), core.config.weights, rtol=1e-12)
        carried += energy < 0.0
    assert carried > 0      # a limit forced a deficit, and the energy shows it


def test_unlimited_steps_keep_the_energy_non_negative():
    """Until a limit first binds the controller is the unlimited one: E ≥ 0 at every step."""
    limits = [40.0, 40.0, 40.0]
    for core, step in drive("tcopc", "until-bound", limits):
        forces = damping_forces(core, step)
        if np.any(forces >= np.asarray(limits) * (1.0 - 1e-6)):
            break
        assert step[5] >= -1e-12 * max(1.0, core.operator_work)   # round-off of the sums
    assert core.steps > 1


@pytest.mark.parametrize("kind", ["tcopc", "tdpa", "tdpn"])
def test_a_limit_that_never_binds_changes_nothing(kind):
    free = list(drive(kind, f"same-{kind}", None, steps=600))
    huge = list(drive(kind, f"same-{kind}", [1e30] * 3, steps=600))
    for (_, a), (_, b) in zip(free, huge):
        assert a[0] == b[0] and a[4] == b[4] and a[5] == b[5]


def test_tdpa_with_every_link_limited_never_holds_the_hub_beyond_the_limits():
    held = 0
    for core, step in drive("tdpa", "tdpa-hold", [1.0, 1.0, 1.0]):
        if step[7]:     # held: only where every link's share of the holding force fits
            held += 1
            assert np.all(damping_forces(core, step) <= 1.0 * (1.0 + 1e-12))
    assert held > 0     # the sequence has held steps: the test can fail


# ---------------------------------------------------------------- the step bounds
def test_force_bound_total_is_the_largest_total_within_the_limits():
    rng = seeded("bound-total")
    for _ in range(5000):
        m = int(rng.integers(1, 6))
        w = rng.random(m) + 1e-3
        w = (w / w.sum()).tolist()
        limits = (10.0 ** rng.uniform(-2, 3, m)).tolist()
        p, d = float(10 ** rng.uniform(-4, 1)), float(10 ** rng.uniform(-4, 0))
        c = force_bound_total(math.inf, p, d, w, limits)
        if c == math.inf:   # holding the hub is within every limit
            assert all(wi * p / d <= f for wi, f in zip(w, limits))
            continue
        force = [c * wi * p / (1.0 + d * c) for wi in w]
        assert all(fi <= f for fi, f in zip(force, limits))
        # the largest: a little more damping breaks the tightest limit
        more = c * (1.0 + 10 * FORCE_MARGIN)
        assert any(more * wi * p / (1.0 + d * more) > f for wi, f in zip(w, limits))
        assert force_bound_total(0.5 * c, p, d, w, limits) == 0.5 * c


def test_force_bound_link_and_the_held_hub():
    assert force_bound_link(7.0, 1.0, 0.1, 100.0) == 7.0      # |p| ≤ dF: no bound
    b = force_bound_link(math.inf, 2.0, 0.1, 10.0)           # 10/(2 − 1)
    assert b == pytest.approx(10.0) and b < 10.0
    assert 7.0 == force_bound_link(7.0, 2.0, 0.1, 10.0)
    # held by the solve: the bounded links take their bound and no share of the holding force
    alphas, c, shares = force_limited_links([0.0, 0.0, 0.0], BRAKE, [2.0, math.inf, math.inf])
    assert c == BRAKE and alphas == [2.0, math.inf, math.inf] and shares == [0.0, 0.5, 0.5]
    alphas, c, shares = force_limited_links([0.0, 0.0], BRAKE, [2.0, 3.0])
    assert c == 5.0 and alphas == [2.0, 3.0]
    alphas, c, shares = force_limited_links([0.0, 0.0], BRAKE, [math.inf, math.inf])
    assert c == BRAKE and alphas == [math.inf, math.inf] and shares == [0.5, 0.5]
    assert force_limited_links([1.0, 2.0], 3.0, [2.0, 3.0])[:2] == ([1.0, 2.0], 3.0)


# ---------------------------------------------------------------- scenarios and errors
def scenario(**controller):
    return edited(duration=3.0, controller=controller)


def test_a_binding_limit_is_reported_as_an_uncompensated_deficit():
    free = summarize(run(scenario(kind="tcopc")))
    limited = summarize(run(scenario(kind="tcopc", force_max=0.5)))
    assert free["uncompensated_deficit"] < 1e-12        # round-off
    assert limited["uncompensated_deficit"] > 1e-3
    assert limited["peak_force_modification"] <= free["peak_force_modification"]


@pytest.mark.parametrize("controller, expected", [
    (dict(kind="wave", force_max=10.0), "no limit with kind wave"),
    (dict(kind="tcopc", solver="explicit", force_max=10.0), "no limit unless solver is exact"),
    (dict(kind="tcopc", bound_policy="redistribute", force_max=10.0), "bound_policy is carry"),
    (dict(kind="tcopc", force_max=0.0), "force limits > 0 N"),
    (dict(kind="tcopc", force_max=[1.0, 2.0]), "a number or 3 numbers"),
    (dict(kind="tcopc", force_max="strong"), "a number or 3 numbers"),
])
def test_limits_that_cannot_be_honoured_are_refused(controller, expected):
    with pytest.raises(ConfigError) as info:
        scenario(**controller)
    assert info.value.field == "controller.force_max"
    assert expected in str(info.value)


# ---------------------------------------------------------------- the energy reserve
def test_reserve_solve_is_at_least_the_plain_one_and_reaches_its_target():
    rng = seeded("reserve-solve")
    reached = 0
    for _ in range(20000):
        e = float(rng.choice([0.0, 1.0]) * 10 ** rng.uniform(-6, 2))
        p2 = float(10 ** rng.uniform(-6, 1))
        g = float(rng.normal(0, 1) * 10 ** rng.uniform(-4, 2))
        d, xi = float(10 ** rng.uniform(-3, 0)), float(10 ** rng.uniform(-2, 1))
        cap = float(rng.choice([math.inf, 10 ** rng.uniform(0, 4)]))
        target = float(rng.choice([0.0, 1.0]) * 10 ** rng.uniform(-3, 2))
        plain = solve_exact_total_damping(e, p2, g, d, xi, cap)
        c = solve_reserve_damping(e, p2, g, d, xi, cap, target)
        assert c >= plain and c <= cap
        assert c != BRAKE or plain == BRAKE            # never held for the reserve's sake
        if c > plain:                                   # the target set the damping: reached
            reached += 1
            assert energy_after(e - target, p2, g, d, xi, c) >= 0.0
    assert reached > 1000


def test_reserve_target():
    assert reserve_target(5.0, 0.0, 1.0, 1e-3) == 0.0
    assert reserve_target(0.0, 2.0, 100.0, 1e-3) == pytest.approx(0.1)
    assert reserve_target(1.99, 2.0, 100.0, 1e-3) == 2.0
    assert reserve_target(5.0, 2.0, 100.0, 1e-3) == 2.0
    assert reserve_target(-1.0, 2.0, 100.0, 1e-3) == 0.0      # a carried deficit: aim at 0


def test_reserve_keeps_the_guarantee_and_dissipates_ahead_of_the_deficits():
    """Paper-sine, 3 s: passive as the plain solve, with less energy dissipated and a smaller
    peak damping force (the deficits are paid ahead, not all in the step they arrive)."""
    plain = summarize(run(scenario(kind="tcopc")))
    ahead = summarize(run(scenario(kind="tcopc", energy_reserve=5.0, reserve_power=50.0)))
    assert plain["passive"] and ahead["passive"]
    assert ahead["dissipated_total"] < 0.5 * plain["dissipated_total"]
    assert ahead["peak_force_modification"] < 0.9 * plain["peak_force_modification"]
    # the reference engine agrees (both engines run the same solve)
    reference = summarize(run(scenario(kind="tcopc", energy_reserve=5.0, reserve_power=50.0),
                              engine="reference"))
    assert reference["dissipated_total"] == pytest.approx(ahead["dissipated_total"], rel=1e-9)


def test_reserve_under_a_force_limit_stays_within_it():
    limited = summarize(run(scenario(kind="tcopc", force_max=300.0, energy_reserve=5.0,
                                     reserve_power=50.0)))
    assert limited["peak_force_modification"] <= 300.0


def test_a_zero_reserve_is_the_plain_solve():
    a = list(drive("tcopc", "reserve-zero", [5.0] * 3, steps=600))
    b = list(drive("tcopc", "reserve-zero", [5.0] * 3, steps=600, energy_reserve=0.0,
                   reserve_power=7.0))
    for (_, x), (_, y) in zip(a, b):
        assert x[0] == y[0] and x[4] == y[4] and x[5] == y[5]


@pytest.mark.parametrize("controller, field, expected", [
    (dict(kind="tdpa", energy_reserve=1.0), "energy_reserve", "0 unless kind is tcopc"),
    (dict(kind="tcopc", solver="explicit", energy_reserve=1.0), "energy_reserve",
     "0 unless kind is tcopc with solver exact"),
    (dict(kind="tcopc", energy_reserve=-1.0), "energy_reserve", "a finite energy >= 0 J"),
    (dict(kind="tcopc", energy_reserve="big"), "energy_reserve", "a finite energy >= 0 J"),
    (dict(kind="tcopc", energy_reserve=1.0, reserve_power=0.0), "reserve_power",
     "a finite power > 0 W"),
])
def test_bad_reserves_are_refused(controller, field, expected):
    with pytest.raises(ConfigError) as info:
        scenario(**controller)
    assert info.value.field == f"controller.{field}"
    assert expected in str(info.value)
