"""Parity: the simulators are drivers of the same core.

- stepping the core objects by hand reproduces the reference engine exactly;
- the compiled engine reproduces the reference engine to round-off (on the paper's
  scenarios to the bit; more in test_sim_kernel.py);
- the scalar hub kernel is bit-identical to the general one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcopc_ros.core.hub import ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.kernel import simulate_compiled
from tcopc_ros.sim.simulator import build_network, simulate

# energy_uncontrolled is left out: on a step where one engine holds the hub (c = ∞) and
# the other applies a finite c just below the hold threshold it differs by ~1e-9 J.
FIELDS = ("output", "hub_position", "forces_received", "forces_modified", "energy",
          "hub_energy", "operator_work", "dissipated", "follower_velocity",
          "follower_position")


def _short(name: str, **overrides):
    return load_scenario(name).with_overrides(duration=2.0, **overrides)


def test_hand_stepping_equals_reference_engine_exactly():
    scenario = _short("paper-impulse")
    result = simulate(scenario)
    hub, nodes, forward, backward = build_network(scenario)
    f_op = scenario.operator_input.forces(scenario.steps, scenario.dt)
    for n in range(scenario.steps):
        t = n * scenario.dt
        for i, node in enumerate(nodes):
            backward[i].send(t, node.step(forward[i].receive(t)))
        received = np.array([line.receive(t) for line in backward])
        step = hub.step(np.array([f_op[n]]), received)
        for line in forward:
            line.send(t, step.output)
        assert np.array_equal(step.output, result.output[n])
        assert step.energy == result.energy[n]
        assert np.array_equal(step.alpha, result.alpha[n])
        assert np.array_equal(step.forces_modified, result.forces_modified[n])
        assert np.array_equal(step.dissipated, result.dissipated[n])
    assert hub.steps == result.steps


@pytest.mark.parametrize("name,controller,solver", [
    ("paper-impulse", "tcopc", "exact"), ("paper-sine", "tcopc", "exact"),
    ("paper-sine", "tdpa", "exact"), ("paper-impulse", "none", "exact"),
    ("paper-impulse", "tcopc", "explicit"), ("paper-sine", "tdpa", "explicit"),
])
def test_compiled_engine_matches_reference_engine(name, controller, solver):
    scenario = _short(name, controller=controller, solver=solver)
    ref = simulate(scenario)
    fast = simulate_compiled(scenario)
    assert fast.steps == ref.steps
    assert fast.diverged == ref.diverged
    # Held (c = ∞) versus a finite c of 1e15 N·s/m can flip on round-off; both give y ≈ 0.
    assert np.mean(fast.braked != ref.braked) < 0.01
    assert fast.stale_dropped == ref.stale_dropped
    for field in FIELDS:
        a, b = getattr(fast, field), getattr(ref, field)
        scale = max(1.0, float(np.max(np.abs(b))))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=field)


def test_compiled_engine_scenario_with_multiple_dof_and_custom_nodes():
    raw = dict(load_scenario("paper-sine").source)
    raw.update(duration=1.0, dof=2)
    raw["nodes"] = [
        {"name": "wall", "impedance": "2*s + 50 + 1000/s", "follower_bandwidth": 60,
         "delay": {"type": "constant", "round_trip": 0.02, "split": 0.3}},
        {"name": "pusher", "impedance": "-5 - 100/s",
         "delay": {"type": "sinusoid", "a": 0.04, "split": 0.5}},
    ]
    raw["controller"] = {"kind": "tcopc", "solver": "exact", "q": [[2.0, 0.5], [0.5, 1.0]]}
    from tcopc_ros.scenario import parse_scenario

    scenario = parse_scenario(raw)
    ref, fast = simulate(scenario), simulate_compiled(scenario)
    for field in FIELDS:
        b = getattr(ref, field)
        np.testing.assert_allclose(getattr(fast, field), b, rtol=0,
                                   atol=1e-9 * max(1.0, float(np.max(np.abs(b)))), err_msg=field)
    assert ref.energy.min() >= -1e-9


def test_scalar_kernel_is_bit_identical_to_general_kernel():
    scenario = load_scenario("paper-impulse")
    rng = np.random.default_rng(7)
    for kind in ("tcopc", "none"):
        config = scenario.with_overrides(controller=kind).controller
        fast = HubCore(ImplicitEulerHub(scenario.hub, scenario.dt), config, 1)
        general = HubCore(ImplicitEulerHub(scenario.hub, scenario.dt), config, 1)
        general._scalar = False
        assert fast._scalar
        for n in range(3000):
            f_op = [float(rng.normal() * 30)]
            rows = [[float(x)] for x in rng.normal(size=3) * rng.choice([0.0, 1.0, 300.0])]
            if n % 53 == 0:
                rows[n % 3] = [math.nan]
            assert repr(fast.step_raw(f_op, rows)) == repr(general.step_raw(f_op, rows))
        assert fast.energy == general.energy
        assert fast.operator_work == general.operator_work
