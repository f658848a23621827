"""The device port offline: a simulated leader device ticking at its own rate (docs/device.md).

:func:`port_run` builds what both offline engines put at the hub's device port: the device of
:mod:`tcopc_ros.core.device` (its true model ``hub.model``, force limit, velocity sensor)
ticking at ``device.rate``, rendering the newest command that has arrived
(``device.latency``) and publishing its state, which the hub sees from its stamp on
(:func:`~tcopc_ros.core.device.advance_port`, the same source in both engines).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.device import (
    DeviceParams,
    DeviceState,
    PortRun,
    device_params,
    new_device_state,
    port_schedule,
)
from ..core.sensing import noise_sequence
from ..scenario import Scenario

__all__ = ["device_ticks", "port_run"]


def device_ticks(scenario: Scenario) -> int:
    """Ticks of the device over the run (one past the last hub step's time)."""
    return int(math.floor(scenario.steps * scenario.dt / scenario.device_port.dt + 1e-9)) + 1


def port_run(scenario: Scenario) -> tuple[DeviceParams, DeviceState, PortRun]:
    """The simulated device of a scenario with a ``device:`` section, at rest, and its run."""
    port, dof = scenario.device_port, scenario.dof
    ticks = device_ticks(scenario)
    noise = noise_sequence(scenario.fault_seed, ticks, dof, scenario.velocity_noise) \
        if scenario.velocity_noise else None
    params = device_params(scenario.hub, port.dt, dof, scenario.device_force_max, noise,
                           scenario.velocity_resolution)
    operator = scenario.operator_input.forces(ticks, port.dt)
    tick_command, step_state = port_schedule(scenario.dt, scenario.steps, port.dt, ticks,
                                             port.latency)
    run = PortRun(np.repeat(operator[:, None], dof, axis=1),
                  tick_command, step_state, np.zeros((scenario.steps, dof)), float(scenario.dt),
                  float(port.watchdog), bool(port.operator_measured),
                  np.full(1, -1, dtype=np.int64), np.full(1, -1, dtype=np.int64))
    return params, new_device_state(dof), run
