"""Parity: the simulators are drivers of the same core.

- stepping the core objects by hand reproduces the reference engine exactly;
- the compiled engine reproduces the reference engine bit for bit (one hub step; more in
  test_sim_kernel.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.kernel import simulate_compiled
from tcopc_ros.sim.simulator import build_network, simulate

FIELDS = ("output", "hub_position", "forces_received", "forces_modified", "alpha", "energy",
          "energy_uncontrolled", "hub_energy", "operator_work", "dissipated",
          "follower_velocity", "follower_position", "braked", "forces_sent", "node_command")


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
    assert fast.stale_dropped == ref.stale_dropped
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(fast, field), getattr(ref, field), err_msg=field)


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
        np.testing.assert_array_equal(getattr(fast, field), getattr(ref, field), err_msg=field)
    assert ref.energy.min() >= -1e-9


