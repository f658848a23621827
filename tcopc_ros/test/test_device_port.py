"""The device port offline (issue 25): a device the hub does not simulate.

* the two offline engines step the device port bit for bit alike (rates, latency, measured or
  estimated operator force, model error, the robust solve, sensing, a force limit, kinds);
* the hub's observer at the port is the device's true energy when it knows the device exactly;
* with 20 % model error the robust solve keeps the device's true energy ≥ 0 at every step,
  the plain solve carries a deficit (reported in ``true_min_energy``);
* the energy is integrated over the states' stamps: a slower device is accounted per interval;
* the watchdog: no state recent enough → no force, links sent zero, and it resumes;
* the scenario's ``device:`` section is validated field by field.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.device import (
    advance_port,
    device_params,
    device_tick,
    new_device_state,
    port_schedule,
)
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.sim.device_port import port_run
from tcopc_ros.sim.kernel import simulate_compiled, stats_compiled
from tcopc_ros.sim.simulator import simulate
from tcopc_ros.sim.summary import summarize, summary_from_stats

FIELDS = ("output", "hub_position", "forces_received", "forces_modified", "alpha", "energy",
          "energy_uncontrolled", "hub_energy", "operator_work", "dissipated", "braked",
          "true_energy", "follower_position", "node_command")


def port_scenario(name="paper-sine", device=None, hub=None, controller=None, duration=2.0,
                  dof=1):
    raw = copy.deepcopy(load_scenario(name).source)
    raw.update(duration=duration, dof=dof, device=device if device is not None else {})
    raw["hub"].update(hub or {})
    raw["controller"].update(controller or {})
    return parse_scenario(raw)


CASES = [
    ({}, None, None, 1),
    ({"rate": 500, "latency": 0.0007}, None, None, 1),
    ({"rate": 2000, "operator_force": "measured"}, None, None, 2),
    ({}, {"model_error": 0.2, "model_error_bound": 0.25, "force_max": 40.0,
          "velocity_noise": 0.005}, None, 1),
    ({"rate": 250}, {"velocity_resolution": 0.001}, {"kind": "tdpa"}, 1),
    ({}, None, {"kind": "none"}, 1),
    ({}, None, {"energy_reserve": 0.5, "reserve_power": 5.0, "tank_capacity": 2.0}, 1),
]


@pytest.mark.parametrize("device, hub, controller, dof", CASES)
def test_engines_step_the_device_port_alike(device, hub, controller, dof):
    sc = port_scenario(device=device, hub=hub, controller=controller, dof=dof)
    reference, compiled = simulate(sc), simulate_compiled(sc)
    assert reference.steps == compiled.steps
    for field in FIELDS:
        assert np.array_equal(getattr(reference, field), getattr(compiled, field),
                              equal_nan=True), field
    a, b = summarize(reference), summary_from_stats(sc, stats_compiled(sc))
    assert a["braked_steps"] == b["braked_steps"]
    assert a["true_min_energy"] == b["true_min_energy"]


def test_the_observer_at_the_port_is_the_true_energy_for_an_exact_model():
    """Knowing the device exactly, with its operator force measured at its own rate, the
    hub's energy at the port is the device's true energy to round-off, at every step."""
    sc = port_scenario(device={"operator_force": "measured"}, duration=4.0)
    result = simulate_compiled(sc)
    scale = max(1.0, float(np.max(np.abs(result.operator_work))))
    assert np.max(np.abs(result.energy - result.true_energy)) < 1e-9 * scale
    # the command takes effect a tick after the state it was solved from: what the operator
    # changed meanwhile leaves deficits of a few mJ (carried), against joules of work
    assert -1e-3 * scale < result.energy.min() < 0.0


def test_the_robust_solve_keeps_the_true_energy_with_a_model_error():
    plain = summarize(simulate_compiled(port_scenario(hub={"model_error": 0.2},
                                                      duration=5.0)))
    robust = simulate_compiled(port_scenario(hub={"model_error": 0.2, "model_error_bound": 0.25},
                                             duration=5.0))
    assert plain["true_min_energy"] < -1.0          # a deficit of joules, reported
    assert plain["passive"] is False
    assert robust.true_energy.min() >= -1e-9 * max(1.0, float(robust.operator_work.max()))
    assert not summarize(robust)["diverged"]


def test_a_slower_device_is_accounted_over_its_intervals():
    """A 500 Hz device with a 1 kHz hub: a fresh state every other step, each interval of
    2 ms accounted once; the hub commands every step, the device renders the newest."""
    sc = port_scenario(device={"rate": 500}, duration=1.0)
    params, state, run = port_run(sc)
    assert np.array_equal(run.step_state[:6], [0, 0, 1, 1, 2, 2])
    assert np.array_equal(run.tick_command[:4], [-1, 1, 3, 5])
    result = simulate_compiled(sc)
    steps = np.flatnonzero(np.diff(result.energy) != 0.0) + 1
    assert steps.size > 0 and np.all(steps % 2 == 0)     # only steps with a fresh state


def test_port_schedule_renders_only_commands_sent_before_a_tick():
    tick_command, step_state = port_schedule(1e-3, 5, 1e-3, 5, latency=0.0)
    assert np.array_equal(tick_command, [-1, 0, 1, 2, 3])     # one tick later
    assert np.array_equal(step_state, [0, 1, 2, 3, 4])
    tick_command, _ = port_schedule(1e-3, 5, 1e-3, 5, latency=1.5e-3)
    assert np.array_equal(tick_command, [-1, -1, 0, 1, 2])


def _port_core(watchdog_steps=3):
    model = HubModel(0.5, 15.0, 1.0)
    config = ControllerConfig.build("tcopc", "exact", [1.0, 1.0], 2, 15.0)
    return HubCore(ImplicitEulerHub(model, 1e-3), config, 1, device_port=True, compiled=False)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_watchdog_commands_a_limp_device_and_resumes(compiled):
    core = _port_core()
    core = HubCore(core.hub, core.config, 1, device_port=True, compiled=compiled)
    rows = [[30.0], [-5.0]]
    core.step_port(rows, 0.0, [0.1], [0.0])
    core.step_port(rows, 1e-3, [0.12], [1e-4])
    assert np.any(core.state.command != 0.0) and core.work.output[0] == 0.12
    energy = core.energy
    for _ in range(3):      # silent device: the watchdog (the driver's) says limp
        core.step_port(rows, fresh=False, limp=True)
        assert core.state.command[0] == 0.0 and core.work.output[0] == 0.0
        assert core.energy == energy            # nothing measured, nothing accounted
    assert core.state.limp_steps[0] == 3
    core.step_port(rows, 5e-3, [0.05], [3e-4])  # resumes: the outage is one interval at 0 N
    assert core.state.command[0] != 0.0 and core.work.output[0] == 0.05
    assert core.energy >= energy + 4e-3 * 15.0 * 0.05 ** 2 - 1e-15


def test_the_device_tick_is_its_implicit_euler_model_and_energy():
    model = HubModel(0.5, 15.0, 1.0)
    p = device_params(model, 2e-3, 1, force_max=10.0)
    s = new_device_state(1)
    s.command[:] = [25.0]       # above the limit: rendered at 10 N
    device_tick(p, s, np.array([3.0]))
    d = 1.0 / (0.5 / 2e-3 + 15.0 + 1.0 * 2e-3)
    assert s.rendered[0] == 10.0 and s.saturated_ticks[0] == 1
    assert s.velocity[0] == pytest.approx(d * (3.0 - 10.0), rel=1e-15)
    assert s.true_energy[0] == pytest.approx(2e-3 * (15.0 * s.velocity[0] ** 2
                                                     + 10.0 * s.velocity[0]), rel=1e-14)
    assert s.operator_work[0] == pytest.approx(2e-3 * 3.0 * s.velocity[0], rel=1e-14)


def test_advance_port_fills_what_the_hub_sees():
    sc = port_scenario(device={"rate": 500, "operator_force": "measured"}, duration=0.02)
    params, state, run = port_run(sc)
    core = HubCore(ImplicitEulerHub(sc.hub, 2e-3), sc.controller, 1, device_port=True,
                   compiled=False)
    advance_port(params, state, run, 0, core.sample)
    assert core.sample.fresh[0] and not core.sample.limp[0] and core.sample.stamp[0] == 0.0
    advance_port(params, state, run, 1, core.sample)
    assert not core.sample.fresh[0] and not core.sample.limp[0]
    advance_port(params, state, run, 2, core.sample)
    assert core.sample.fresh[0] and core.sample.stamp[0] == 2e-3
    assert core.sample.operator_measured[0]
    assert core.sample.operator[0] == run.operator[1, 0]


@pytest.mark.parametrize("device, field, expected", [
    ({"rate": 0}, "device.rate", "a servo rate > 0"),
    ({"latency": -1}, "device.latency", "a command latency >= 0"),
    ({"operator_force": "guessed"}, "device.operator_force", "one of estimated, measured"),
    ({"watchdog": 0}, "device.watchdog", "a time > 0"),
    ({"rat": 500}, "device", "unknown key"),
])
def test_bad_device_sections_are_one_line_errors(device, field, expected):
    with pytest.raises(ConfigError) as info:
        port_scenario(device=device)
    assert info.value.field == field or field in str(info.value)
    assert expected in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("kind", ["tdpn", "wave"])
def test_the_ported_channels_are_refused_at_a_device_port(kind):
    with pytest.raises(ConfigError) as info:
        port_scenario(controller={"kind": kind})
    assert info.value.field == "controller.kind"


def test_a_port_scenario_says_so():
    sc = port_scenario(device={"rate": 500})
    assert sc.device_port.rate == 500.0 and sc.device_port.dt == 0.002
    assert sc.device_port.watchdog == pytest.approx(max(5e-3, 4e-3))
    assert not sc.device_port.operator_measured and sc.true_energy_apart
    assert math.isclose(port_scenario().device_port.rate, 1000.0)
