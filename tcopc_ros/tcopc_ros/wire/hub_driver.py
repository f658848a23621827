"""What the hub node does each tick, without rclpy: validate inputs, step the core, pack the state.

:class:`HubDriver` is built from the hub node's parameters (the dict
:func:`tcopc_ros.wire.node_params.scenario_to_params` writes), so the parity test can
check that parameters → driver gives exactly the offline simulator's core.
"""

from __future__ import annotations

import math
from math import isfinite
from typing import NamedTuple

import numpy as np

from ..core.controller import ControllerConfig
from ..core.hub import HubModel, ImplicitEulerHub
from ..core.hub_core import HubCore
from ..core.inputs import MAX_FORCE, OperatorInput, input_from_config
from ..errors import ConfigError
from ..scenario import validate_node_names
from .cdr import encode_f64
from .topics import state_size, state_slices

__all__ = ["HubDriver", "LastStep", "hub_core_from_params", "operator_input_from_params",
           "validate_sample", "validate_values"]


#: Highest hub rate, Hz (the hub node's ``rate`` parameter has the same bound).
MAX_RATE = 1e5


def hub_core_from_params(p: dict) -> HubCore:
    """Build the :class:`HubCore` from hub-node parameter values."""
    names = validate_node_names(list(p["node_names"]), "parameter node_names")
    m = len(names)
    dof = int(p["dof"])
    if not 1 <= dof <= 64:
        raise ConfigError("parameter dof", "an integer between 1 and 64", dof)
    rate = float(p["rate"])
    if not (math.isfinite(rate) and 0 < rate <= MAX_RATE):
        raise ConfigError("parameter rate", f"a rate > 0 and <= {MAX_RATE:g} Hz", rate)
    try:
        model = HubModel(float(p["hub_mass"]), float(p["hub_damping"]),
                         float(p["hub_stiffness"]))
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc.field.replace('hub.', 'hub_')}", exc.expected,
                          exc.actual) from None
    xi = float(p["xi"])
    if xi > model.damping * (1 + 1e-9):
        # the implicit-Euler hub's passivity index is its damping b; a larger xi voids the
        # guarantee (the scenario loader refuses it the same way)
        raise ConfigError("parameter xi", f"at most hub_damping = {model.damping:g} N*s/m "
                          "(a larger index voids the guarantee)", xi)
    force_limit = float(p.get("force_limit", 1e9))
    if not 0 < force_limit <= MAX_FORCE:
        raise ConfigError("parameter force_limit", f"a limit > 0 and <= {MAX_FORCE:g} N (the "
                          "energies are quadratic in the forces)", force_limit)
    q = list(p["q"])
    if len(q) == m * m:
        q_arg = np.asarray(q, dtype=float).reshape(m, m)
    else:
        q_arg = q  # a diagonal (M values) or wrong: validate_q names the problem
    alpha_max = _per_link_bound(p, "alpha_max", m, "bounds (0 = unbounded)")
    wave = [float(b) for b in p.get("wave_impedance", [])] or None
    if wave is not None and len(wave) not in (1, m):
        raise ConfigError("parameter wave_impedance", f"{m} wave impedances (N*s/m)", wave)
    force_max = _per_link_bound(p, "damping_force_max", m, "limits (N, 0 = unlimited)")
    tank = _zero_is_none(p, "tank_capacity", "an energy >= 0 J (0: no tank)")
    try:
        config = ControllerConfig.build(str(p["controller"]), str(p["solver"]), q_arg, m,
                                        xi, alpha_max, str(p.get("bound_policy", "carry")),
                                        str(p.get("hub_index", "none")), wave,
                                        float(p.get("tdpn_reserve", 0.01)), force_max,
                                        float(p.get("energy_reserve", 0.0)),
                                        float(p.get("reserve_power", 1.0)),
                                        float(p.get("model_error_bound", 0.0)), tank)
    except ConfigError as exc:
        name = "damping_force_max" if exc.field == "force_max" else exc.field
        raise ConfigError(f"parameter {name}", exc.expected, exc.actual) from None
    credited = model.damping / (1.0 + config.model_error_bound)
    if config.model_error_bound > 0.0 and xi > credited * (1 + 1e-9):
        # the robust solve credits the least damping within the bound (docs/method.md §7.2)
        raise ConfigError("parameter xi", f"at most hub_damping/(1 + model_error_bound) = "
                          f"{credited:g} N*s/m", xi)
    return HubCore(ImplicitEulerHub(model, 1.0 / rate), config, dof,
                   device_force_max=_zero_is_none(p, "device_force_max",
                                                  "a finite force >= 0 N (0: unlimited)"),
                   compiled=bool(p.get("compiled_step", False)))


def _zero_is_none(p: dict, name: str, expected: str) -> float:
    """A scalar limit parameter whose 0 (the default) means none: the value, or ``inf``."""
    value = float(p.get(name, 0.0))
    if not math.isfinite(value) or value < 0.0:
        raise ConfigError(f"parameter {name}", expected, value)
    return value if value > 0.0 else math.inf


def _per_link_bound(p: dict, name: str, m: int, what: str) -> list[float] | None:
    """A per-link bound parameter (one value or ``m``; 0 or less: none) as floats with
    ``inf`` for none; None when the parameter is empty."""
    values = [math.inf if v <= 0 else float(v) for v in p.get(name, [])] or None
    if values is not None and len(values) not in (1, m):
        raise ConfigError(f"parameter {name}", f"{m} {what}", values)
    return values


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


def validate_values(values: list[float], dof: int, limit: float) -> str | None:
    """Why a received sample (a plain list, N or m/s) is rejected, or None if it is valid.

    The per-message check of the nodes: plain floats, no numpy (a few µs at 1 kHz).
    """
    if len(values) != dof:
        return f"wrong length {len(values)} (expected {dof})"
    for v in values:
        if not isfinite(v):
            return "non-finite value"
        if abs(v) > limit:
            return f"magnitude above the limit {limit:g}"
    return None


def validate_sample(values: np.ndarray, dof: int, limit: float) -> str | None:
    """:func:`validate_values` for an array (any shape; it must be ``(dof,)``)."""
    values = np.asarray(values)
    if values.shape != (dof,):
        return f"wrong length {values.size} (expected {dof})"
    return validate_values(values.tolist(), dof, limit)


class LastStep(NamedTuple):
    """What the hub node reports of the latest step (plain floats and lists)."""

    output: list[float]       # y, m/s
    energy: float             # closed-loop observed energy, J
    alpha: list[float]        # N*s/m per link
    dissipated: list[float]   # cumulative J per link


class HubDriver:
    """Core + operator input + state packing for the hub node.

    Parameters
    ----------
    p : dict
        Hub-node parameter values (see :func:`tcopc_ros.wire.node_params.scenario_to_params`).

    Notes
    -----
    :meth:`step_rows` is the node's per-tick path: it calls the same kernel as
    :meth:`HubCore.step` (``step_raw``) on plain lists and packs the ``hub/state``
    vector as a list, so one tick costs tens of microseconds, not hundreds.
    """

    def __init__(self, p: dict) -> None:
        self.core = hub_core_from_params(p)
        self.names = list(p["node_names"])
        self.m = len(self.names)
        self.dof = int(p["dof"])
        self.dt = self.core.hub.dt
        self.operator_input = operator_input_from_params(p)
        self.speed_limit = float(p.get("speed_limit", 1000.0))
        #: the controller's messages carry an energy element (tdpn, wave): hub/state has the
        #: port fields, and every link gets its own message (:meth:`payloads`)
        self.ported = self.core.config.ported
        #: values per link message: dof, or dof + 1 with the energy element
        self.width = self.core.message_width
        self.slices = state_slices(self.m, self.dof, self.ported)
        self.size = state_size(self.m, self.dof, self.ported)
        #: the message each link's core holds (the same hold rule): values and energy (J)
        self.port_held = [[0.0] * self.dof for _ in range(self.m)]
        self.port_received = [0.0] * self.m
        self.rejected = [0.0] * self.m
        #: samples rejected because an unexpected publisher sent them, per link (hub/state)
        self.foreign = [0.0] * self.m
        #: unexpected publishers seen on each link's topics (hub/state)
        self.intruders = [0.0] * self.m
        self.fresh_count = [0] * self.m
        self.diverged = False
        self.diverged_step: int | None = None
        self.min_energy = math.inf
        self.last: LastStep | None = None
        # Fault injection for tests of the analysis tool (a hub whose reports lie):
        # from step fault_step on, the *reported* energy is off by fault_energy_offset J.
        # The control itself is unaffected. Off (0.0) by default.
        self.fault_energy_offset = float(p.get("fault_energy_offset", 0.0))
        self.fault_step = int(round(float(p.get("fault_after", 0.0)) / self.dt))

    def operator_force(self, n: int) -> list[float]:
        """Operator force of step ``n`` from the configured input, N (one value per DOF)."""
        return [self.operator_input.force(n, self.dt)] * self.dof

    def step_rows(self, n: int, rows: list[list[float]], fresh: list[float], wall_time: float,
                  operator_force: list[float] | None = None) -> list[float]:
        """Run step ``n``; return the flat ``hub/state`` vector (see :mod:`.topics`).

        Parameters
        ----------
        n : int
            Step index (the hub's own discrete time, t = n·dt).
        rows : list of M lists of width floats
            Newest valid message per link (the force, N; for ``tdpn``/``wave`` the whole
            message, :attr:`width` values); a row of NaN means no new sample (held).
        fresh : list of M floats
            1.0 where a new valid sample arrived for this step.
        wall_time : float
            Monotonic s since the run start (recorded for jitter analysis only).
        operator_force : list of dof floats, optional
            Operator force, N; default: the configured input at step ``n``.
        """
        f_op = self.operator_force(n) if operator_force is None else operator_force
        core = self.core
        y, held, gain, direction, alpha, energy, energy_unc, braked = core.step_raw(f_op, rows)
        for i, f in enumerate(fresh):
            if f:
                self.fresh_count[i] += 1
        if energy < self.min_energy:
            self.min_energy = energy
        speed2 = sum(v * v for v in y)
        hub_energy = core.hub_energy()
        dissipated = core.dissipated_list()
        bad = (not (speed2 <= self.speed_limit ** 2) or not isfinite(energy)
               or not isfinite(hub_energy))
        if bad and not self.diverged:
            self.diverged = True
            self.diverged_step = n
        self.last = LastStep(list(y), energy, list(alpha), dissipated)
        reported = energy
        if self.fault_energy_offset and n >= self.fault_step:
            reported += self.fault_energy_offset
        out = [float(n), n * self.dt, wall_time, *f_op, *y, *core.position_list()]
        for row in held:
            out += row
        for g, row in zip(gain, held):
            out += [f + g * u for f, u in zip(row, direction)]
        out += alpha
        out += [reported, energy_unc, hub_energy, core.operator_work]
        out += dissipated
        out.append(1.0 if braked else 0.0)
        out += fresh
        out += self.rejected
        out += self.foreign
        out += self.intruders
        out.append(1.0 if bad else 0.0)
        if self.ported:
            width = self.width
            for i, row in enumerate(rows):
                if isfinite(sum(row)):     # the core's hold rule: a finite row is taken
                    self.port_held[i] = row[:width - 1]
                    self.port_received[i] = row[width - 1]
            for row in self.port_held:
                out += row
            out += self.port_received
            out += [message[width - 1] for message in core.outgoing()]
        return out

    def read_message(self, raw: bytes, limit: float) -> tuple[list[float] | None, str | None]:
        """Decode and validate one ``force_in`` message of this run's width (:attr:`width`).

        ``(values, None)``, or ``(None, why)``: undecodable, a wrong width (e.g. a force of
        ``dof`` values in a ``tdpn`` run), non-finite, or a force above ``limit``.
        """
        from .node_port import read_message

        return read_message(raw, self.width, self.dof, limit)

    def payloads(self) -> list[bytes]:
        """CDR bytes of each link's message after the last step (one per link).

        ``y`` for the broadcast kinds (one encoding, the same bytes on every link); each
        link's own ``[y or wave, energy element]`` (:meth:`HubCore.outgoing`) for ``tdpn``
        and ``wave``.
        """
        if not self.ported:
            return [encode_f64(self.last.output)] * self.m
        return [encode_f64(message) for message in self.core.outgoing()]

    def hold_payloads(self) -> list[bytes]:
        """What each link is sent to hold the followers (y = 0) after an intrusion stop.

        The ported kinds keep their energy element (the cumulative energy already sent),
        with zero flow: ``tdpn`` ``[0, E_in]``; ``wave`` ``[0, E_u]`` (a zero wave).
        """
        zero = [0.0] * self.dof
        if not self.ported:
            return [encode_f64(zero)] * self.m
        return [encode_f64(zero + [message[-1]]) for message in self.core.outgoing()]

    def step(self, n: int, forces: np.ndarray, fresh: np.ndarray, wall_time: float,
             operator_force: np.ndarray | None = None) -> np.ndarray:
        """:meth:`step_rows` on arrays: ``forces`` (M, dof; NaN rows = no new valid sample)."""
        rows = np.asarray(forces, dtype=float).reshape(self.m, self.width).tolist()
        f_op = None if operator_force is None else \
            np.asarray(operator_force, dtype=float).reshape(self.dof).tolist()
        fresh_list = [float(f) for f in np.asarray(fresh).reshape(self.m)]
        return np.array(self.step_rows(n, rows, fresh_list, wall_time, f_op))
