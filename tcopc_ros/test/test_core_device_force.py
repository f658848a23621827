"""``hub.force_max``: the device renders at most a force of what the nodes and the controller ask.

The statements tested (docs/method.md §7.5), on random force sequences, every step:

- the force the device renders, recovered from its motion (implicit Euler:
  ``m (y − v)/ΔT = f_op − F − b y − k (x + ΔT y)``), is the asked force ``Σu_i + damping``
  where that is within the limit and that force scaled to the limit where it is not;
- the observed energy is the energy of the rendered force, ``Σ ΔT (ξ yᵀy + Fᵀy)`` recomputed
  from it, and each tdpa link observer counts its share of it: a deficit the limit forces
  shows in the energy (carried, never claimed compensated);
- a limit never reached changes nothing (to round-off);
- every controller kind runs under it; the configuration names its field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenario_edit import edited, refused

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import summarize
from tcopc_ros.wire.node_params import scenario_to_params

DT = 1e-3
MODEL = HubModel(0.5, 15.0, 1.0)


def _core(kind: str, limit: float, dof: int = 1, solver: str = "exact") -> HubCore:
    config = ControllerConfig.build(kind, solver, [1.0, 2.0, 4.0], 3, 10.0)
    return HubCore(ImplicitEulerHub(MODEL, DT), config, dof, device_force_max=limit)


def _rendered(core: HubCore, seed: int, steps: int = 2000):
    """Drive ``core``; per step the asked force, the rendered one recovered from the motion
    (N) and the observed and recomputed energies (J); and each link's share of the rendered
    force's energy at the end (J)."""
    rng = np.random.default_rng(seed)
    m, dof = core.config.n_nodes, core.dof
    asked, rendered, observed, recomputed = [], [], [], []
    e = 0.0
    link_rendered = np.zeros(m)
    for n in range(steps):
        v, x = core.velocity, core.position
        f_op = (20.0 * math.sin(2.0 * math.pi * n * DT) + rng.normal(0.0, 5.0, dof))
        rows = rng.normal(0.0, 30.0, (m, dof))
        if core.config.ported:      # tdpn: the energy element, cumulative as a node makes it
            rows = np.hstack([rows, np.full((m, 1), 0.05 * n)])
        y, received, gain, direction, *_rest = core.step_raw(f_op.tolist(), rows.tolist())
        y = np.asarray(y)
        per_link = np.asarray(received)[:, :dof] + np.outer(gain, direction)
        force = np.sum(per_link, axis=0)
        size = float(np.linalg.norm(force))
        share = min(1.0, core.params.render_max / size) if size > 0.0 else 1.0
        link_rendered += DT * share * (per_link @ y)
        felt = f_op - MODEL.damping * y - MODEL.stiffness * (x + DT * y) - MODEL.mass * (y - v) / DT
        e += DT * (core.config.xi * float(y @ y) + float(felt @ y))
        asked.append(force)
        rendered.append(felt)
        observed.append(core.energy)
        recomputed.append(e)
    return (np.array(asked), np.array(rendered), np.array(observed), np.array(recomputed),
            link_rendered)


@pytest.mark.parametrize("kind, solver", [("tcopc", "exact"), ("tdpa", "exact"),
                                          ("tdpn", "exact"), ("none", "exact")])
@pytest.mark.parametrize("dof", [1, 2])
def test_the_device_renders_the_asked_force_up_to_its_limit(kind, solver, dof):
    limit = 40.0
    core = _core(kind, limit, dof, solver)
    asked, rendered, observed, recomputed, link_rendered = _rendered(core, 3 + dof)
    size = np.linalg.norm(asked, axis=1)
    within = size <= limit
    assert 0 < core.saturated_steps == int(np.sum(~within))
    assert np.allclose(rendered[within], asked[within], rtol=1e-6, atol=1e-6)
    scaled = asked[~within] * (limit / size[~within])[:, None]
    assert np.allclose(rendered[~within], scaled, rtol=1e-6, atol=1e-6)
    # the observer counts the rendered force
    assert np.allclose(observed, recomputed, rtol=1e-6, atol=1e-6)
    assert core.true_energy == pytest.approx(core.energy)
    if kind == "tdpa":      # every link's observer: its share of the rendered force
        assert np.allclose(core.link_energy, link_rendered, rtol=1e-6, atol=1e-6)
    if kind == "tdpn":      # the hub ports: the energy that entered minus what left
        ports = np.asarray(core.port_energy_in) - np.asarray(core.port_energy_out)
        assert np.allclose(ports, link_rendered, rtol=1e-6, atol=1e-6)


def test_a_limit_never_reached_changes_nothing():
    plain, limited = _core("tcopc", math.inf), _core("tcopc", 1e12)
    a, b = _rendered(plain, 7, 1000), _rendered(limited, 7, 1000)
    assert limited.saturated_steps == 0 and limited.saturation_energy == 0.0
    for got, expected in zip(b, a):
        assert np.allclose(got, expected, rtol=1e-7, atol=1e-7)


def test_the_limit_is_seen_in_the_energy():
    """The shortfall's energy is counted: without a stabilizer an active network's deficit is
    smaller under the limit, but it is there and reported."""
    free = summarize(run(edited(duration=10.0, controller={"kind": "none"})))
    limited = summarize(run(edited(duration=10.0, controller={"kind": "none"},
                                   hub={"force_max": 40.0})))
    assert not limited["diverged"] and not limited["passive"]
    assert 0.0 < limited["uncompensated_deficit"] < free["uncompensated_deficit"]
    assert summarize(run(edited(duration=10.0, hub={"force_max": 40.0})))["passive"]


def test_both_engines_agree_under_the_limit():
    sc = edited(duration=3.0, hub={"force_max": 40.0})
    compiled, reference = summarize(run(sc)), summarize(run(sc, engine="reference"))
    assert compiled["braked_steps"] == reference["braked_steps"]
    assert compiled["min_energy"] == pytest.approx(reference["min_energy"], abs=1e-9)


@pytest.mark.parametrize("value", [0.0, -5.0, "hard", float("inf")])
def test_a_bad_limit_names_the_field(value):
    assert refused(hub={"force_max": value}).field == "hub.force_max"


def test_the_hub_node_renders_the_same_limited_force():
    from tcopc_ros.wire.hub_driver import hub_core_from_params

    sc = edited(hub={"force_max": 40.0})
    params = scenario_to_params(sc)["hub"]
    assert params["device_force_max"] == 40.0
    node = hub_core_from_params(params)
    offline = HubCore(ImplicitEulerHub(sc.hub, sc.dt), sc.controller, sc.dof,
                      device_force_max=40.0)
    a, b = _rendered(node, 11, 500), _rendered(offline, 11, 500)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and node.saturated_steps > 0
    assert scenario_to_params(load_scenario("paper-sine"))["hub"]["device_force_max"] == 0.0
    with pytest.raises(ConfigError) as err:
        hub_core_from_params({**params, "device_force_max": -1.0})
    assert err.value.field == "parameter device_force_max"
