"""``hub.velocity_noise`` / ``hub.velocity_resolution``: the controller sees a measured velocity.

The true closed-loop energy the hub core reports (``true_energy``) is recomputed here from the
true signals alone — the device's velocity, the forces it was given — and must agree; the
measurement is seeded and rounds to the resolution; the scenario and the node network name
the fields.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_core_model_error import _paper_sine

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.core.sensing import VelocitySensing, measure, noise_sequence
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import parse_scenario
from tcopc_ros.sim.simulator import simulate
from tcopc_ros.sim.summary import summarize
from tcopc_ros.wire.node_params import scenario_to_params

DT = 1e-3


def test_the_noise_is_seeded_and_the_measurement_rounds_half_up():
    a, b = noise_sequence(7, 100, 2, 0.01), noise_sequence(7, 100, 2, 0.01)
    assert np.array_equal(a, b) and a.shape == (100, 2)
    assert not np.array_equal(a, noise_sequence(8, 100, 2, 0.01))
    assert 0.008 < a.std() < 0.012
    assert not noise_sequence(7, 10, 1, 0.0).any()
    assert measure(0.0149, 0.0, 0.01) == pytest.approx(0.01)
    assert measure(0.015, 0.0, 0.01) == pytest.approx(0.02)
    assert measure(-0.015, 0.0, 0.01) == pytest.approx(-0.01)
    assert measure(0.3, 0.05, 0.0) == pytest.approx(0.35)


@pytest.mark.parametrize("kind, solver", [("tcopc", "exact"), ("tcopc", "explicit"),
                                          ("tdpa", "exact"), ("none", "exact")])
def test_the_true_energy_is_the_energy_of_the_true_signals(kind, solver):
    rng = np.random.default_rng(11)
    believed, device = HubModel(0.5, 15.0, 1.0), HubModel(0.55, 13.0, 1.2)
    steps, dof, m = 600, 2, 3
    sensing = VelocitySensing(rng.normal(0.0, 0.02, (steps, dof)), 0.005)
    config = ControllerConfig.build(kind, solver, [1.0, 2.0, 4.0], m, 10.0)
    core = HubCore(ImplicitEulerHub(believed, DT), config, dof,
                   device=ImplicitEulerHub(device, DT), device_xi=device.damping,
                   sensing=sensing)
    truth = 0.0
    previous = np.zeros(dof)            # the device's true velocity before the step
    for _ in range(steps):
        f_op = rng.normal(0.0, 5.0, dof).tolist()
        rows = rng.normal(0.0, 10.0, (m, dof)).tolist()
        y, held, gain, direction, *_ = core.step_raw(f_op, rows)
        true_y = core.velocity if solver == "exact" else previous
        force = np.sum(held, axis=0) + np.sum(gain) * np.asarray(direction)
        truth += DT * (device.damping * true_y @ true_y + force @ true_y)
        previous = core.velocity
        assert not np.allclose(y, core.velocity) or solver == "explicit"   # y is measured
    assert math.isclose(core.true_energy, truth, rel_tol=1e-9, abs_tol=1e-9)


def test_sensing_makes_a_deficit_the_observer_does_not_see():
    sensed = summarize(simulate(parse_scenario(_paper_sine(velocity_resolution=0.01))))
    exact = summarize(simulate(parse_scenario(_paper_sine())))
    assert exact["passive"] and sensed["true_min_energy"] < sensed["min_energy"]


@pytest.mark.parametrize("key, value", [("velocity_noise", -0.1), ("velocity_noise", 2e3),
                                        ("velocity_resolution", "fine"),
                                        ("velocity_resolution", math.nan)])
def test_bad_sensing_names_the_field(key, value):
    with pytest.raises(ConfigError) as err:
        parse_scenario(_paper_sine(**{key: value}))
    assert err.value.field == f"hub.{key}" and "\n" not in str(err.value)


def test_the_node_network_refuses_sensing():
    with pytest.raises(ConfigError) as err:
        scenario_to_params(parse_scenario(_paper_sine(velocity_noise=0.001)))
    assert err.value.field == "hub.velocity_noise"
