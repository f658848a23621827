"""Damping force limits (issue 17): ``controller.force_max``, N per link.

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
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.damping import (
    BRAKE,
    FORCE_MARGIN,
    force_bound_link,
    force_bound_total,
    force_limited_links,
)
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import summarize


def seeded(name: str) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(name.encode()))


def damping_forces(core: HubCore, step) -> np.ndarray:
    """Norm of the damping force each link added in a ``step_raw`` result, N."""
    _y, _received, gain, direction, _alpha, _e, _eu, _braked = step
    return np.abs(np.asarray(gain)) * math.sqrt(sum(u * u for u in direction))


def carries_deficit(core: HubCore) -> bool:
    """Whether an observer is negative after the step (only a limit can make it so)."""
    if core.config.kind == "tcopc":
        return core.energy < 0.0
    return min(core._link_budgets()) < 0.0


def drive(kind: str, seed: str, force_max, steps: int = 1500, dof: int = 1):
    """Run a HubCore on random forces; yields ``(core, step)`` per step."""
    rng = seeded(seed)
    m = 3
    model = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                     float(rng.choice([0.0, 30.0])))
    q = (10.0 ** rng.uniform(-2, 2, m)).tolist()
    config = ControllerConfig.build(kind, "exact", q, m, model.damping * rng.random(),
                                    force_max=force_max)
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
    raw = load_scenario("paper-sine").source
    raw = dict(raw, duration=3.0, controller=dict(raw.get("controller", {}), **controller))
    return parse_scenario(raw)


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
