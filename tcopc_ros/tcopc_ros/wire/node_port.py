"""A remote node's per-command path with its channel port (no rclpy).

``remote_node`` runs :meth:`NodeEnd.handle` for every command it takes: validate the
message (its width is the run's: ``dof``, or ``dof + 1`` with the energy element of
``tdpn``/``wave``), turn it into the follower's velocity command with the link's port
(:func:`tcopc_ros.core.ports.node_port`), step the model, and build the reply — the
same sequence as the reference engine (:func:`tcopc_ros.sim.simulator.simulate`):

    g = node.free_force(); v = port.command(msg, g, D); node.step(v)
    force = g + D·v; reply = port.reply(force, v)

For the broadcast kinds (``tcopc``, ``tdpa``, ``none``) the port is the identity and the
node's path is the one it always had (:func:`tcopc_ros.wire.samples.remote_command`).
Each handled command leaves a :data:`~tcopc_ros.wire.topics.port_state_fields` row
(:attr:`NodeEnd.last_row`): what the analysis needs for the channel-energy statement.
"""

from __future__ import annotations

import math
from math import isfinite

import numpy as np

from ..core.controller import CONTROLLERS, PORTED_KINDS
from ..core.ports import PlainPort, TdpnNodePort, WaveNodePort
from ..core.remote import RemoteNode
from ..errors import ConfigError
from .cdr import DecodeError, decode_values, encode_f64

__all__ = ["NodeEnd", "check_port_params", "validate_message", "port_for"]

_NAN = math.nan


def check_port_params(p: dict) -> None:
    """The remote node's start-up check of ``controller`` and ``wave_impedance``."""
    kind = p.get("controller", "tcopc")
    if kind not in CONTROLLERS:
        raise ConfigError("parameter controller", "one of " + ", ".join(CONTROLLERS), kind)
    b = p.get("wave_impedance", 10.0)
    if isinstance(b, bool) or not isinstance(b, (int, float)) or not (isfinite(b) and b > 0):
        raise ConfigError("parameter wave_impedance", "a finite wave impedance > 0 N*s/m", b)


def port_for(kind: str, wave_impedance: float, core: RemoteNode,
             reserve: float = 0.01) -> PlainPort:
    """The node end of the link's channel for a controller kind (core/ports.py);
    ``reserve``: tdpn's ``E_0``, J."""
    check_port_params({"controller": kind, "wave_impedance": wave_impedance})
    if kind == "tdpn":
        return TdpnNodePort(core.dof, core.dt, float(reserve))
    if kind == "wave":
        return WaveNodePort(core.dof, core.dt, float(wave_impedance), core.feedthrough)
    return PlainPort(core.dof)


def validate_message(values: list[float], width: int, dof: int, limit: float) -> str | None:
    """Why a received link message is rejected, or None.

    ``width`` values; the first ``dof`` finite and at most ``limit`` in magnitude; an
    energy element (``width > dof``) finite (it is a cumulative energy, not bounded by
    the limit of the flow or force values).
    """
    if len(values) != width:
        return f"wrong length {len(values)} (expected {width})"
    for k, v in enumerate(values):
        if not isfinite(v):
            return "non-finite value"
        if k < dof and abs(v) > limit:
            return f"magnitude above the limit {limit:g}"
    return None


def read_message(raw: bytes, width: int, dof: int,
                 limit: float) -> tuple[list[float] | None, str | None]:
    """Decode and validate one link message: ``(values, None)`` or ``(None, why)``."""
    try:
        values = decode_values(raw)
    except DecodeError as exc:
        return None, f"undecodable ({exc})"
    why = validate_message(values, width, dof, limit)
    return (values, None) if why is None else (None, why)


class NodeEnd:
    """A remote node's model with its channel port.

    Parameters
    ----------
    core : RemoteNode
        The node's discrete model.
    kind : str
        The run's controller kind (``tdpn`` and ``wave`` have a port with an energy element).
    wave_impedance : float
        The link's wave impedance, N·s/m (``wave`` only).
    """

    def __init__(self, core: RemoteNode, kind: str = "tcopc", wave_impedance: float = 10.0,
                 reserve: float = 0.01):
        self.core = core
        self.kind = kind
        self.dof = core.dof
        self.ported = kind in PORTED_KINDS
        self.width = self.dof + 1 if self.ported else self.dof
        self.port = port_for(kind, wave_impedance, core, reserve)
        #: the last handled command's ``port_state`` row without ``t_command``:
        #: command (dof), force (dof), energy received, energy sent
        self.last_row: list[float] = []

    def handle(self, raw: bytes, limit: float) -> tuple[bytes | None, str | None]:
        """One command message → the reply's CDR bytes, or ``(None, why)``.

        A rejected message (wrong width, non-finite, above ``limit``, undecodable) does not
        step the model; a non-finite reply is not sent (the model has stepped).
        """
        msg, why = read_message(raw, self.width, self.dof, limit)
        if msg is None:
            return None, why
        core = self.core
        if not self.ported:
            force = core.step_list(msg)
            reply = force
            self.last_row = [*msg, *force, _NAN, _NAN]
        else:
            free, feedthrough = core.free_force(), core.feedthrough
            command = self.port.command(msg, free, feedthrough)
            core.step(np.array(command))
            force = [f + feedthrough * u for f, u in zip(free, command)]
            reply = self.port.reply(force, command)
            self.last_row = [*command, *force, msg[self.dof], reply[self.dof]]
        if not all(isfinite(v) for v in reply):
            return None, "model produced a non-finite force"
        return encode_f64(reply), None

    def status(self) -> dict:
        """The port's state for diagnostics and the summary (energies in J)."""
        port = self.port
        out = {"controller": self.kind, "message_width": self.width,
               "port_dissipated": float(port.dissipated)}
        if isinstance(port, TdpnNodePort):
            out.update(observer=float(port.observer), energy_in=float(port.energy_in),
                       energy_out=float(port.energy_out), scale=float(port.scale))
        elif isinstance(port, WaveNodePort):
            out.update(energy_used=float(port.energy_used),
                       energy_sent=float(port.energy_sent))
        return out
