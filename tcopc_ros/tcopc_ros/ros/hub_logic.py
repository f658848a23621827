"""What the hub node does each tick, without rclpy: validate inputs, step the core, pack the state.

:class:`HubDriver` is built from the hub node's parameters (the dict
:func:`tcopc_ros.ros.params.scenario_to_params` writes), so the parity test can
check that parameters → driver gives exactly the offline simulator's core.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.controller import ControllerConfig
from ..core.hub import HubModel, ImplicitEulerHub
from ..core.hub_core import HubCore
from ..core.inputs import OperatorInput, input_from_config
from ..errors import ConfigError
from .topics import state_size, state_slices

__all__ = ["HubDriver", "hub_core_from_params", "operator_input_from_params", "validate_sample"]


def hub_core_from_params(p: dict) -> HubCore:
    """Build the :class:`HubCore` from hub-node parameter values."""
    names = list(p["node_names"])
    m = len(names)
    if m < 1:
        raise ConfigError("parameter node_names", "at least one remote node name", names)
    if len(set(names)) != m:
        raise ConfigError("parameter node_names", "unique node names", names)
    dof = int(p["dof"])
    rate = float(p["rate"])
    if not (math.isfinite(rate) and rate > 0):
        raise ConfigError("parameter rate", "a rate > 0 Hz", rate)
    model = HubModel(float(p["hub_mass"]), float(p["hub_damping"]), float(p["hub_stiffness"]))
    q = list(p["q"])
    if len(q) == m * m:
        q_arg = np.asarray(q, dtype=float).reshape(m, m)
    else:
        q_arg = q  # a diagonal (M values) or wrong: validate_q names the problem
    alpha_max = [math.inf if a <= 0 else float(a) for a in p.get("alpha_max", [])] or None
    if alpha_max is not None and len(alpha_max) not in (1, m):
        raise ConfigError("parameter alpha_max", f"{m} bounds (0 = unbounded)", alpha_max)
    try:
        config = ControllerConfig.build(str(p["controller"]), str(p["solver"]), q_arg, m,
                                        float(p["xi"]), alpha_max)
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc.field}", exc.expected, exc.actual) from None
    return HubCore(ImplicitEulerHub(model, 1.0 / rate), config, dof)


def operator_input_from_params(p: dict) -> OperatorInput:
    kind = p.get("input_type", "impulse")
    cfg: dict = {"type": kind}
    if kind == "impulse":
        cfg.update(magnitude=float(p.get("input_magnitude", 1.0)),
                   time=float(p.get("input_time", 0.0)))
    elif kind == "sine":
        cfg.update(gain=float(p.get("input_gain", 20.0)),
                   omegas=[float(w) for w in p.get("input_omegas", [math.pi, 0.5 * math.pi])])
    elif kind == "trace":
        cfg.update(file=str(p.get("input_file", "")))
    try:
        return input_from_config(cfg)
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc.field.replace('input.', 'input_')}", exc.expected,
                          exc.actual) from None


def validate_sample(values: np.ndarray, dof: int, limit: float) -> str | None:
    """Why a received sample is rejected, or None if it is valid."""
    if values.shape != (dof,):
        return f"wrong length {values.size} (expected {dof})"
    if not np.all(np.isfinite(values)):
        return "non-finite value"
    if np.any(np.abs(values) > limit):
        return f"magnitude above force_limit {limit:g}"
    return None


class HubDriver:
    """Core + operator input + state packing for the hub node.

    Parameters
    ----------
    p : dict
        Hub-node parameter values.
    """

    def __init__(self, p: dict) -> None:
        self.core = hub_core_from_params(p)
        self.names = list(p["node_names"])
        self.m = len(self.names)
        self.dof = int(p["dof"])
        self.dt = self.core.hub.dt
        self.operator_input = operator_input_from_params(p)
        self.speed_limit = float(p.get("speed_limit", 1000.0))
        self.slices = state_slices(self.m, self.dof)
        self.size = state_size(self.m, self.dof)
        self.rejected = np.zeros(self.m)
        self.fresh_count = np.zeros(self.m, dtype=np.int64)
        self.diverged = False
        self.diverged_step: int | None = None
        self.min_energy = math.inf
        self.last: object = None
        # Fault injection for tests of the analysis tool (a hub whose reports lie):
        # from step fault_step on, the *reported* energy is off by fault_energy_offset J.
        # The control itself is unaffected. Off (0.0) by default.
        self.fault_energy_offset = float(p.get("fault_energy_offset", 0.0))
        self.fault_step = int(round(float(p.get("fault_after", 0.0)) / self.dt))

    def operator_force(self, n: int) -> np.ndarray:
        return np.full(self.dof, self.operator_input.force(n, self.dt))

    def step(self, n: int, forces: np.ndarray, fresh: np.ndarray, wall_time: float,
             operator_force: np.ndarray | None = None) -> np.ndarray:
        """Run step ``n`` with ``forces`` (M, dof; NaN rows = no new valid sample).

        Returns the flat ``hub/state`` vector; ``self.last`` is the HubStep.
        """
        f_op = self.operator_force(n) if operator_force is None else operator_force
        st = self.core.step(f_op, forces)
        self.last = st
        self.fresh_count += fresh.astype(np.int64)
        self.min_energy = min(self.min_energy, st.energy)
        speed = math.sqrt(float(st.output @ st.output))
        bad = (not math.isfinite(speed) or speed > self.speed_limit
               or not math.isfinite(st.energy) or not math.isfinite(st.hub_energy))
        if bad and not self.diverged:
            self.diverged = True
            self.diverged_step = n
        s = self.slices
        out = np.empty(self.size)
        out[s["step"]] = n
        out[s["time"]] = n * self.dt
        out[s["wall_time"]] = wall_time
        out[s["operator_force"]] = f_op
        out[s["output"]] = st.output
        out[s["position"]] = self.core.position
        out[s["forces_received"]] = st.forces_received.reshape(-1)
        out[s["forces_modified"]] = st.forces_modified.reshape(-1)
        out[s["alpha"]] = st.alpha
        out[s["energy"]] = st.energy
        if self.fault_energy_offset and n >= self.fault_step:
            out[s["energy"]] += self.fault_energy_offset
        out[s["energy_uncontrolled"]] = st.energy_uncontrolled
        out[s["hub_energy"]] = st.hub_energy
        out[s["operator_work"]] = st.operator_work
        out[s["dissipated"]] = st.dissipated
        out[s["braked"]] = 1.0 if st.braked else 0.0
        out[s["fresh"]] = fresh
        out[s["rejected"]] = self.rejected
        out[s["diverged"]] = 1.0 if bad else 0.0
        return out
