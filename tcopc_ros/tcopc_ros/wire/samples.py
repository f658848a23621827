"""One received message → a validated sample, and a remote node's command → its force reply.

The per-message paths of the nodes, without rclpy, so the fuzz tests drive exactly
what the nodes run: ``hub_node`` calls :func:`read_sample` for every force it takes,
``remote_node`` calls :func:`remote_command` for every velocity command.
"""

from __future__ import annotations

import math

from ..core.remote import RemoteNode
from .cdr import DecodeError, decode_values, encode_f64
from .hub_driver import validate_values

__all__ = ["read_sample", "remote_command"]


def read_sample(raw: bytes, dof: int, limit: float) -> tuple[list[float] | None, str | None]:
    """Decode and validate one Float64MultiArray sample.

    Parameters
    ----------
    raw : bytes
        CDR bytes as taken from a raw subscription.
    dof : int
        Expected number of elements.
    limit : float
        Largest accepted magnitude (N for forces, m/s for commands).

    Returns
    -------
    (values, reason)
        ``(list of dof floats, None)`` for a valid sample, ``(None, why)`` otherwise.
    """
    try:
        values = decode_values(raw)
    except DecodeError as exc:
        return None, f"undecodable ({exc})"
    why = validate_values(values, dof, limit)
    return (values, None) if why is None else (None, why)


def remote_command(core: RemoteNode, raw: bytes, dof: int,
                   limit: float) -> tuple[bytes | None, str | None]:
    """A remote node's reply to one velocity command (one hub period of held input).

    Returns
    -------
    (payload, reason)
        ``(CDR bytes of the force, N, None)`` after one model step, or ``(None, why)``
        when the command is rejected (then the model is not stepped) or the model
        produced a non-finite force (then nothing is sent).
    """
    command, why = read_sample(raw, dof, limit)
    if command is None:
        return None, why
    force = core.step_list(command)
    if not all(math.isfinite(f) for f in force):
        return None, "model produced a non-finite force"
    return encode_f64(force), None
