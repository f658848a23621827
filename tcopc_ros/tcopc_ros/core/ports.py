"""The node ends of the decentralized baselines' channels: ``tdpn`` and ``wave``.

The hub end lives in :class:`~tcopc_ros.core.hub_core.HubCore`; this module holds
what a remote node runs between the message it receives from the hub and the
message it sends back (docs/method.md §6, docs/contract.md):

- ``tcopc``, ``tdpa``, ``none``: nothing (:class:`PlainPort`): the node is
  commanded the received flow ``y`` and sends its force.
- ``tdpn`` — the two-port TDPA ("time delay power network", Ryu, Artigas &
  Preusche, "A passive bilateral control scheme for a teleoperator with
  time-varying communication delay"): every message carries, as its last
  element, the cumulative energy that has entered the channel at the sender's
  port. The node's observer ``W = E_in,hub(received) − E_out,node`` must stay
  ≥ 0; an impedance-type controller scales the commanded velocity,
  ``v = λ·y_received`` with the largest ``λ ∈ [0, 1]`` that keeps it
  (:func:`tdpn_node_scale`; in one DOF this is the series damper
  ``v = y − β·F``, ``β ≥ 0``). The node's force depends on ``v`` through its
  feedthrough ``D`` (``F = g + D·v``), and the scale is solved jointly with it,
  so the statement holds for the computed sequence.
- ``wave`` — wave variables (Niemeyer & Slotine, "Stable adaptive teleoperation";
  for time-varying delay the energy bookkeeping of Niemeyer & Slotine, "Towards
  force-reflecting teleoperation over the internet"): with the wave impedance
  ``b`` a port's power is ``F·ẋ = ½u² − ½v²``. The node receives the forward
  wave ``u`` and the cumulative wave energy the hub sent, reconstructs ``u``
  with at most that energy (:func:`energy_limited_scale`: a held, repeated or
  compressed wave is scaled down instead of creating energy), commands
  ``v = (√(2b)·u − g)/(b + D)`` (the wave equations solved with the node's
  feedthrough) and returns ``v_w = √(2b)·v − u`` and its own cumulative wave
  energy.

Both keep the channel passive at every step for any delay, variation, loss or
reordering, as long as the receivers hold the newest sample by send time (the
energies are cumulative, so the newest is the largest). Neither compensates a
non-passive node: the channel is made passive, not the network.

The functions are scalar and written in the subset of Python numba compiles,
so the compiled offline kernel runs these very sources.
"""

from __future__ import annotations

import math

from ..errors import ConfigError
from .controller import ControllerConfig

__all__ = ["tdpn_node_scale", "energy_limited_scale", "PlainPort", "TdpnNodePort",
           "WaveNodePort", "node_port", "message_width", "wave_node_denominator"]

#: Relative size of ``b + D`` below which the wave equations at a node are singular.
WAVE_SINGULAR = 1e-9


def tdpn_node_scale(power_linear: float, power_quadratic: float, budget: float) -> float:
    """Largest ``λ ∈ [0, 1]`` with ``λ·P1 + λ²·P2 ≤ budget`` (the node's ``tdpn`` controller).

    Parameters
    ----------
    power_linear : float
        ``P1 = gᵀy``: the node's force without its feedthrough dotted with the received
        flow, W.
    power_quadratic : float
        ``P2 = D·yᵀy``: the feedthrough's part of the power, W.
    budget : float
        ``W/ΔT``: the node observer's energy divided by ΔT, W (≥ 0).

    Returns
    -------
    float
        ``λ``: the node is commanded ``λ·y``; 1 when no correction is needed, 0 at worst
        (a node at rest takes no energy from the channel).
    """
    p1, p2, c0 = power_linear, power_quadratic, -budget
    if not p1 + p2 + c0 > 0.0:          # λ = 1 keeps the observer >= 0 (also NaN-safe: 0)
        return 1.0 if p1 + p2 + c0 <= 0.0 else 0.0
    if p1 > 0.0:
        disc = max(0.0, p1 * p1 - 4.0 * p2 * c0)
        lam = -2.0 * c0 / (p1 + math.sqrt(disc))
    elif p2 > 0.0:                      # p1 <= 0: the positive root of a convex quadratic
        disc = p1 * p1 - 4.0 * p2 * c0
        lam = (-p1 + math.sqrt(disc)) / (2.0 * p2)
    else:
        return 0.0
    lam = min(1.0, max(0.0, lam))
    for _ in range(6):                  # round-off guard: the computed product must fit
        if lam * p1 + lam * lam * p2 <= budget:
            return lam
        lam = lam * (1.0 - 1e-12)
    return 0.0


#: Round-off slack of the wave reconstruction, relative to the cumulative energy sent.
WAVE_SLACK = 8.0 * 2.220446049250313e-16


def energy_limited_scale(sent: float, used: float, demand: float) -> float:
    """Scale of a received wave so that its energy fits what the sender has sent.

    Parameters
    ----------
    sent : float
        Cumulative wave energy the sender has sent, as received, J.
    used : float
        Wave energy this receiver has already output, J.
    demand : float
        ``½·ΔT·|w|²`` of the received wave ``w``, J.

    Returns
    -------
    float
        1 when ``demand`` fits the energy available, ``sent − used``, else
        ``√(available/demand)`` (0 when nothing is available). ``available`` is a
        difference of two cumulative sums, so a sample that exactly uses up what was
        sent can miss it by an ulp of ``sent``; a slack of a few ulps of ``sent``
        (:data:`WAVE_SLACK`) lets it through. The slack does not accumulate: ``used``
        is compared with ``sent`` at every sample, so the output never exceeds what
        was sent by more than that slack.
    """
    available = (sent - used) + WAVE_SLACK * abs(sent)
    if demand <= available:
        return 1.0
    if not available > 0.0:
        return 0.0
    scale = math.sqrt(available / demand)
    for _ in range(6):
        if scale * scale * demand <= available:
            return scale
        scale = scale * (1.0 - 1e-12)
    return 0.0


def wave_node_denominator(impedance: float, feedthrough: float) -> float:
    """``b + D`` of a node's wave equations; a ConfigError when it is singular."""
    den = impedance + feedthrough
    if not abs(den) > WAVE_SINGULAR * (abs(impedance) + abs(feedthrough)):
        raise ConfigError("controller.wave_impedance",
                          f"a wave impedance other than -D = {-feedthrough:g} N*s/m (the node's "
                          "feedthrough cancels it)", impedance)
    return den


def message_width(config: ControllerConfig, dof: int) -> int:
    """Values per link message: ``dof``, plus the energy element for ``tdpn``/``wave``."""
    return dof + 1 if config.ported else dof


class PlainPort:
    """``tcopc``/``tdpa``/``none``: command the received flow, send the force."""

    def __init__(self, dof: int) -> None:
        self.dof = dof
        #: Energy the node's controller withheld from the channel, J (0 here).
        self.dissipated = 0.0

    def command(self, message: list[float], free_force: list[float],
                feedthrough: float) -> list[float]:  # noqa: ARG002
        """The velocity the follower is commanded, m/s (shape (dof,))."""
        return list(message[:self.dof])

    def reply(self, force: list[float], command: list[float]) -> list[float]:  # noqa: ARG002
        """The message sent back for the node's force ``force`` (N) at ``command``."""
        return list(force)


class TdpnNodePort(PlainPort):
    """The node end of a ``tdpn`` channel (see the module docstring).

    Attributes
    ----------
    energy_in, energy_out : float
        Energy that entered / left the channel at the node's port, J.
    received_hub_energy : float
        Newest hub-port input energy received, J.
    """

    def __init__(self, dof: int, dt: float, reserve: float = 0.0) -> None:
        super().__init__(dof)
        self.dt = dt
        self.reserve = reserve
        self.energy_in = 0.0
        self.energy_out = 0.0
        self.received_hub_energy = 0.0
        self.scale = 1.0

    @property
    def observer(self) -> float:
        """The node's observer ``E_0 + E_in,hub(received) − E_out,node``, J (≥ 0)."""
        return (self.received_hub_energy + self.reserve) - self.energy_out

    def command(self, message, free_force, feedthrough):
        dof = self.dof
        self.received_hub_energy = message[dof]
        p1 = p2 = 0.0
        for k in range(dof):
            p1 = p1 + free_force[k] * message[k]
            p2 = p2 + message[k] * message[k]
        lam = tdpn_node_scale(p1, feedthrough * p2,
                              ((self.received_hub_energy + self.reserve) - self.energy_out)
                              / self.dt)
        self.scale = lam
        if lam < 1.0:   # the energy the node would have taken from the channel
            self.dissipated += self.dt * ((p1 + feedthrough * p2)
                                          - (lam * p1 + lam * lam * feedthrough * p2))
        return [lam * message[k] for k in range(dof)]

    def reply(self, force, command):
        power = 0.0
        for k in range(self.dof):
            power = power + force[k] * command[k]
        if power > 0.0:
            self.energy_out += self.dt * power
        else:
            self.energy_in -= self.dt * power
        return list(force) + [self.energy_in]


class WaveNodePort(PlainPort):
    """The node end of a ``wave`` channel (see the module docstring).

    Attributes
    ----------
    impedance : float
        Wave impedance ``b``, N·s/m.
    energy_used : float
        Forward-wave energy output by the reconstruction, J.
    energy_sent : float
        Cumulative energy of the returned wave, J.
    """

    def __init__(self, dof: int, dt: float, impedance: float, feedthrough: float) -> None:
        super().__init__(dof)
        self.dt = dt
        self.impedance = impedance
        self.root = math.sqrt(2.0 * impedance)
        self._den = wave_node_denominator(impedance, feedthrough)
        self.energy_used = 0.0
        self.energy_sent = 0.0
        self._wave = [0.0] * dof

    def command(self, message, free_force, feedthrough):  # noqa: ARG002 (bound at __init__)
        dof, dt, root, den = self.dof, self.dt, self.root, self._den
        demand = 0.0
        for k in range(dof):
            demand = demand + message[k] * message[k]
        demand = 0.5 * dt * demand
        scale = energy_limited_scale(message[dof], self.energy_used, demand)
        self.energy_used += scale * scale * demand
        self.dissipated += (1.0 - scale * scale) * demand
        wave = [scale * message[k] for k in range(dof)]
        self._wave = wave
        return [(root * wave[k] - free_force[k]) / den for k in range(dof)]

    def reply(self, force, command):
        dof, root = self.dof, self.root
        out = [root * command[k] - self._wave[k] for k in range(dof)]
        energy = 0.0
        for k in range(dof):
            energy = energy + out[k] * out[k]
        self.energy_sent += 0.5 * self.dt * energy
        return out + [self.energy_sent]


def node_port(config: ControllerConfig, link: int, dof: int, dt: float,
              feedthrough: float) -> PlainPort:
    """The node-side port of link ``link`` for a controller configuration.

    ``feedthrough`` is the node's ``D`` (N·s/m, :meth:`RemoteNode.feedthrough`).
    """
    if config.kind == "tdpn":
        return TdpnNodePort(dof, dt, config.tdpn_reserve)
    if config.kind == "wave":
        return WaveNodePort(dof, dt, float(config.wave_impedance[link]), feedthrough)
    return PlainPort(dof)
