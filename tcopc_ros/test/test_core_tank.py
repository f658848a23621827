"""``controller.tank_capacity``: the observers' energy kept in a tank of capacity ``E_max``.

The statements tested (docs/method.md §7.4), on random force sequences, every step:

- tcopc: the observed energy (the tank) stays in ``[0, E_max]``; tank plus vented energy is
  the network's energy recomputed from the signals the step returns (``ΔT Σ (ξ yᵀy + Σ u'ᵢᵀy)``);
  so over any window of steps the network generates at most ``E_max`` (the energy it had
  stored before the window cannot be spent), which the same run without a tank violates;
- tdpa: each link's observer stays in ``[0, w_i·E_max]``;
- a tank never filled changes nothing (bit for bit);
- the configuration names its field when the tank is refused.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scenario_edit import edited, edited_file, refused

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.simulator import simulate
from tcopc_ros.sim.summary import summarize
from tcopc_ros.wire.node_params import scenario_to_params

DT = 1e-3
MODEL = HubModel(0.5, 15.0, 1.0)
TOL = 1e-9


def _core(kind: str, tank: float, dof: int = 1, solver: str = "exact", **extra) -> HubCore:
    config = ControllerConfig.build(kind, solver, [1.0, 2.0, 4.0], 3, 10.0,
                                    tank_capacity=tank, **extra)
    return HubCore(ImplicitEulerHub(MODEL, DT), config, dof)


def _run(core: HubCore, seed: int, steps: int = 3000, check=None):
    """Drive ``core`` with random operator and node forces in passive and active phases; the
    network energy per step, recomputed from the
    returned signals, and the observed energy per step (``check(core)`` after each)."""
    rng = np.random.default_rng(seed)
    m, dof = core.config.n_nodes, core.dof
    net, observed, e_net = [], [], 0.0
    y = [0.0] * dof
    for n in range(steps):
        f_op = (20.0 * math.sin(2.0 * math.pi * n * DT) + rng.normal(0.0, 5.0, dof)).tolist()
        rows = rng.normal(0.0, 3.0, (m, dof))
        # passive phases (the nodes damp the motion: the network stores energy) and active
        # ones (the nodes push along it)
        rows += (-30.0 if (n // 300) % 2 else 30.0) * np.asarray(y)
        y, received, gain, direction, _alpha, energy, _unc, _held = core.step_raw(
            f_op, rows.tolist())
        modified = np.asarray(received) + np.outer(gain, direction)
        e_net += DT * (core.config.xi * float(np.dot(y, y)) + float(np.sum(modified @ y)))
        net.append(e_net)
        observed.append(energy)
        if check is not None:
            check(core)
    return np.array(net), np.array(observed)


def _largest_release(net: np.ndarray) -> float:
    """``max over n1 ≤ n2 of E[n1] − E[n2]``: the most the network generated over a window, J."""
    return float(np.max(np.maximum.accumulate(net) - net))


@pytest.mark.parametrize("dof", [1, 2])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_tank_bounds_what_the_network_can_release(dof, seed):
    tank = 0.05
    core = _core("tcopc", tank, dof)
    net, observed = _run(core, seed)
    assert np.all(observed >= -TOL) and np.all(observed <= tank + TOL)
    assert core.tank_vented > 0.0
    # the tank and what it vented are the network's energy
    assert core.energy + core.tank_vented == pytest.approx(net[-1], rel=1e-9, abs=1e-9)
    assert core.true_energy == pytest.approx(net[-1], rel=1e-9, abs=1e-9)
    assert _largest_release(net) <= tank + 1e-9
    # without the tank the stored surplus is spent: more than E_max in some window
    free_net, _ = _run(_core("tcopc", math.inf, dof), seed)
    assert _largest_release(free_net) > 2.0 * tank


@pytest.mark.parametrize("solver", ["exact", "explicit"])
def test_either_rule_keeps_the_tank_at_most_its_capacity(solver):
    core = _core("tcopc", 0.05, 1, solver)
    _net, observed = _run(core, 4, 1000)
    assert np.all(observed <= 0.05 + TOL) and core.tank_vented > 0.0     # and it binds


@pytest.mark.parametrize("dof", [1, 2])
def test_every_tdpa_link_keeps_its_share_of_the_tank(dof):
    tank = 0.05
    core = _core("tdpa", tank, dof)
    caps = tank * np.asarray(core.config.weights)
    lowest, highest = [], []

    def check(c: HubCore) -> None:
        lowest.append(float(np.min(c.link_energy)))
        highest.append(float(np.max(c.link_energy - caps)))

    _run(core, 8, 2000, check)
    assert min(lowest) >= -TOL and max(highest) <= TOL
    assert core.tank_vented > 0.0


@pytest.mark.parametrize("kind", ["tcopc", "tdpa"])
def test_a_tank_never_filled_changes_nothing(kind):
    plain, tanked = _core(kind, math.inf), _core(kind, 1e12)
    a, b = _run(plain, 6, 1500), _run(tanked, 6, 1500)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert tanked.tank_vented == 0.0


def test_a_reserve_in_a_tank():
    core = _core("tcopc", 0.2, energy_reserve=0.1, reserve_power=5.0)
    _net, observed = _run(core, 9, 2000)
    assert np.all(observed >= -TOL) and np.all(observed <= 0.2 + TOL)
    assert core.tank_vented > 0.0
    # the reserve keeps the energy at E_r far more often than the tank alone does
    _net, alone = _run(_core("tcopc", 0.2), 9, 2000)
    assert np.mean(observed >= 0.1 - TOL) > np.mean(alone >= 0.1 - TOL) + 0.2


@pytest.mark.parametrize("kind, extra, field", [
    ("tdpn", {}, "tank_capacity"), ("wave", {}, "tank_capacity"), ("none", {}, "tank_capacity"),
    ("tcopc", {"energy_reserve": 1.0}, "energy_reserve"),
])
def test_a_tank_is_refused_where_it_has_no_observer(kind, extra, field):
    with pytest.raises(ConfigError) as err:
        _core(kind, 0.5, **extra)
    assert err.value.field == field


@pytest.mark.parametrize("value", [0.0, -1.0, "full", float("nan")])
def test_a_bad_capacity_names_the_field(value):
    assert refused(controller={"tank_capacity": value}).field == "controller.tank_capacity"


def test_paper_sine_in_a_tank_stays_passive():
    # without a tank the observed energy peaks at 0.34 J: a 0.1 J tank binds
    result = simulate(edited(duration=5.0, controller={"tank_capacity": 0.1}))
    summary = summarize(result)
    assert summary["passive"] and not summary["diverged"]
    assert float(np.max(result.energy)) == pytest.approx(0.1, abs=TOL)
    assert summary["tank_vented"] > 0.0


def test_the_hub_node_keeps_the_same_tank():
    from tcopc_ros.wire.hub_driver import hub_core_from_params

    sc = edited(controller={"tank_capacity": 0.05})
    params = scenario_to_params(sc)["hub"]
    assert params["tank_capacity"] == 0.05
    node = hub_core_from_params(params)
    offline = HubCore(ImplicitEulerHub(sc.hub, sc.dt), sc.controller, sc.dof)
    a, b = _run(node, 12, 1500), _run(offline, 12, 1500)
    assert np.array_equal(a[1], b[1]) and node.tank_vented > 0.0
    assert scenario_to_params(load_scenario("paper-sine"))["hub"]["tank_capacity"] == 0.0
    assert not hub_core_from_params({**params, "tank_capacity": 0.0}).config.tanked
    with pytest.raises(ConfigError) as err:
        hub_core_from_params({**params, "tank_capacity": -1.0})
    assert err.value.field == "parameter tank_capacity"


def test_the_analysis_recomputes_the_tank(tmp_path):
    from tcopc_ros.analysis import analyze
    from tcopc_ros.analysis.synthetic import synthesize

    path = edited_file(tmp_path / "tank.yaml", controller={"tank_capacity": 0.05})
    synthesize(tmp_path / "bag", path, duration=1.0)
    assert analyze([tmp_path / "bag"], tmp_path / "out", quiet=True) == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    checks = {c["name"]: c for c in report["invariants"]["checks"]}
    assert checks["energy_matches_report"]["status"] == "pass"
    assert "= 0 J" in checks["energy_matches_report"]["detail"]       # bit for bit
    from tcopc_ros.analysis.api import load_recordings

    energy = load_recordings([tmp_path / "bag"])[0].state["energy"][:, 0]
    assert energy.max() == 0.05             # the tank was full at some step
