"""The decentralized baselines' channels (issue 16): tdpn, wave and tdpa with the hub index.

* the node-side solves: ``tdpn_node_scale`` gives the largest feasible scale in [0, 1];
  ``energy_limited_scale`` never lets a receiver output more than was sent;
* for arbitrary delivery — any delay, variation, loss (skipped samples) and reordering
  (a late sample older than one already delivered is dropped, as the delay line does) —
  and random passive or active nodes, every ``tdpn`` and ``wave`` channel stays passive at
  every step: ΔT·Σ(u'_i·y − f_i·v_i) ≥ −tol, and each end's own observer ≥ −tol;
* with one link ``tdpn`` equals a separate, straightforward two-port TDPA sample for sample
  (step by step from the library's state);
* ``tdpa`` with ``hub_index: share`` credits each link ``w_i·ξ·yᵀy`` and still keeps every
  link observer ≥ 0.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.core.ports import (
    WAVE_SLACK,
    energy_limited_scale,
    node_port,
    tdpn_node_scale,
)
from tcopc_ros.core.remote import RemoteNode, RemoteNodeModel
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, parse_scenario


def seeded(name: str) -> np.random.Generator:
    """A generator seeded by a test's name (the core property tests share it)."""
    return np.random.default_rng(zlib.crc32(name.encode()))


# ---------------------------------------------------------------- the node-side solves
def test_tdpn_node_scale_is_the_largest_feasible_scale():
    rng = seeded("tdpn-scale")
    for _ in range(20000):
        p1 = rng.choice([-1.0, 1.0, 0.0]) * 10.0 ** rng.uniform(-8, 6)
        p2 = rng.choice([-1.0, 1.0, 0.0]) * 10.0 ** rng.uniform(-8, 6)
        budget = rng.choice([0.0, 1.0]) * 10.0 ** rng.uniform(-10, 6)
        lam = tdpn_node_scale(p1, p2, budget)
        assert 0.0 <= lam <= 1.0
        assert lam * p1 + lam * lam * p2 <= budget            # feasible, in floats
        if lam < 1.0:           # nothing between lam and 1 is feasible (up to round-off)
            for bigger in (lam + 1e-6 * (1.0 - lam), 0.5 * (lam + 1.0), 1.0):
                excess = bigger * p1 + bigger * bigger * p2 - budget
                assert excess > -1e-9 * (abs(p1) + abs(p2) + budget), (p1, p2, budget, lam)


def test_tdpn_node_scale_edge_cases():
    assert tdpn_node_scale(1.0, 1.0, 5.0) == 1.0           # enough energy: no correction
    assert tdpn_node_scale(1.0, 0.0, 0.0) == 0.0           # none, power would leave: stop
    assert tdpn_node_scale(-1.0, 0.0, 0.0) == 1.0          # power enters the channel
    assert tdpn_node_scale(0.0, 4.0, 1.0) == pytest.approx(0.5)
    assert tdpn_node_scale(math.nan, 1.0, 1.0) == 0.0      # a bad signal takes nothing


def test_energy_limited_scale_never_outputs_more_than_was_sent():
    rng = seeded("wave-scale")
    for _ in range(20000):
        sent = 10.0 ** rng.uniform(-12, 6)
        used = sent * rng.uniform(0.0, 1.2)
        demand = rng.choice([0.0, 1.0]) * 10.0 ** rng.uniform(-14, 6)
        scale = energy_limited_scale(sent, used, demand)
        assert 0.0 <= scale <= 1.0
        assert scale * scale * demand <= (sent - used) + WAVE_SLACK * sent or scale == 0.0
        if demand <= sent - used:
            assert scale == 1.0


# ------------------------------------------------- channels under arbitrary delivery
def random_node(rng, name: str, dt: float, dof: int) -> RemoteNode:
    sign = rng.choice([1.0, -1.0])
    impedance = (f"{sign * rng.uniform(1, 20):.6g}*s + {sign * rng.uniform(1, 10):.6g} + "
                 f"{sign * rng.uniform(50, 900):.6g}/s")
    model = RemoteNodeModel(name, impedance, float(rng.choice([30.0, 100.0])))
    return RemoteNode(model, dt, dof)


class Channel:
    """One direction of a link: any subset of samples delivered, in any order, newest wins."""

    def __init__(self, rng, width: int, loss: float, max_delay: int):
        self.rng, self.loss, self.max_delay = rng, loss, max_delay
        self.sent: list[np.ndarray] = []
        self.held = np.zeros(width)
        self.newest = -1

    def send(self, message) -> None:
        self.sent.append(np.asarray(message, dtype=float))

    def receive(self) -> np.ndarray:
        """Deliver a random in-flight sample (or none); an older one than held is stale."""
        n = len(self.sent)
        if n and self.rng.random() > self.loss:
            index = n - 1 - int(self.rng.integers(0, min(n, self.max_delay + 1)))
            if index > self.newest:
                self.newest, self.held = index, self.sent[index]
        return self.held


def run_channels(kind: str, seed: str, steps: int = 400, reserve: float = 0.0):
    rng = seeded(seed)
    m = int(rng.integers(1, 4))
    dof = int(rng.integers(1, 3))
    dt = float(rng.choice([1e-3, 2e-3]))
    hub_model = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                         float(rng.choice([0.0, 1.0, 30.0])))
    extra = {"wave_impedance": (10.0 ** rng.uniform(0, 2.5, m)).tolist()} if kind == "wave" \
        else {}
    if kind == "tdpn":
        extra["tdpn_reserve"] = reserve
    cfg = ControllerConfig.build(kind, "exact", [1.0] * m, m, 0.0, **extra)
    hub = HubCore(ImplicitEulerHub(hub_model, dt), cfg, dof)
    nodes = [random_node(rng, f"n{i}", dt, dof) for i in range(m)]
    ports = [node_port(cfg, i, dof, dt, node.feedthrough) for i, node in enumerate(nodes)]
    width = hub.message_width
    loss, max_delay = float(rng.uniform(0, 0.6)), int(rng.integers(0, 80))
    forward = [Channel(rng, width, loss, max_delay) for _ in range(m)]
    backward = [Channel(rng, width, loss, max_delay) for _ in range(m)]
    f_op = rng.normal(size=(steps, dof)) * 10.0 ** rng.uniform(-1, 2)
    f_op[rng.random(steps) < 0.7] = 0.0
    channel, exchanged = np.zeros(m), np.zeros(m)
    for n in range(steps):
        node_power = np.zeros(m)
        for i in range(m):
            message = forward[i].receive().tolist()
            free, feedthrough = nodes[i].free_force(), nodes[i].feedthrough
            command = ports[i].command(message, free, feedthrough)
            nodes[i].step(np.array(command))
            force = [f + feedthrough * u for f, u in zip(free, command)]
            backward[i].send(ports[i].reply(force, command))
            node_power[i] = float(np.dot(force, command))
        received = np.array([backward[i].receive() for i in range(m)])
        step = hub.step(f_op[n], received)
        for i, message in enumerate(hub.outgoing()):
            forward[i].send(message)
        hub_power = step.forces_modified @ step.output
        channel += dt * (hub_power - node_power)
        exchanged += dt * (np.abs(hub_power) + np.abs(node_power))
        tol = 1e-9 * np.maximum(1.0, exchanged)
        yield dict(hub=hub, ports=ports, channel=channel, tol=tol, step=step, n=n)


@pytest.mark.parametrize("case", range(24))
def test_tdpn_channels_are_passive_for_any_delivery(case):
    # with a reserve E_0 at each end the channel is passive w.r.t. that storage: >= -2 E_0
    reserve = [0.0, 0.01, 1.0][case % 3]
    for state in run_channels("tdpn", f"tdpn-{case}", reserve=reserve):
        hub, ports, tol = state["hub"], state["ports"], state["tol"]
        assert np.all(state["channel"] >= -2.0 * reserve - tol), (state["n"], state["channel"])
        held_in = hub.held_messages[:, -1] + reserve
        assert np.all(held_in - np.array(hub.port_energy_out) >= -tol)      # hub observer
        assert all(p.observer >= -t for p, t in zip(ports, tol))            # node observers
        assert np.all(state["step"].alpha >= 0.0)
        assert all(0.0 <= p.scale <= 1.0 for p in ports)


@pytest.mark.parametrize("case", range(24))
def test_wave_channels_are_passive_for_any_delivery(case):
    for state in run_channels("wave", f"wave-{case}"):
        hub, ports, tol = state["hub"], state["ports"], state["tol"]
        assert np.all(state["channel"] >= -tol), (state["n"], state["channel"])
        sent_to_hub = hub.held_messages[:, -1]
        assert np.all(np.array(hub.wave_energy_used) <= sent_to_hub + tol)
        for i, port in enumerate(ports):
            assert port.energy_used <= hub.outgoing()[i][-1] + tol[i]


def test_wave_rejects_an_impedance_the_node_cancels():
    node = RemoteNode(RemoteNodeModel("n", "-10*s - 5 - 400/s", 100.0), 1e-3)
    cfg = ControllerConfig.build("wave", "exact", [1.0], 1, 0.0,
                                 wave_impedance=-node.feedthrough)
    with pytest.raises(ConfigError, match="controller.wave_impedance"):
        node_port(cfg, 0, 1, 1e-3, node.feedthrough)


def test_bad_baseline_settings_are_config_errors():
    raw = load_scenario("paper-sine").source
    for controller, field in ((dict(kind="tcopc", hub_index="share"), "controller.hub_index"),
                              (dict(kind="tdpa", hub_index="half"), "controller.hub_index"),
                              (dict(kind="wave", wave_impedance=[1, 2]),
                               "controller.wave_impedance"),
                              (dict(kind="wave", wave_impedance=-3.0),
                               "controller.wave_impedance")):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            parse_scenario(dict(raw, controller=controller))


# ------------------------------------------- one link: a straightforward two-port TDPA
def plain_node_scale(g: float, feedthrough: float, r: float, budget: float) -> float:
    """The node's PC written out: the largest λ ∈ [0, 1] such that every μ ∈ [0, λ] keeps
    ``h(μ) = μ·g·r + μ²·D·r² − budget ≤ 0`` (np.roots, then the first interval between
    consecutive roots where h turns positive)."""
    def h(mu):
        return mu * g * r + mu * mu * feedthrough * r * r - budget

    if h(1.0) <= 0.0:
        return 1.0
    roots = np.roots([feedthrough * r * r, g * r, -budget])
    points = sorted({0.0, 1.0, *[float(z.real) for z in roots
                                 if abs(z.imag) <= 1e-9 * max(1.0, abs(z.real))
                                 and 0.0 < z.real < 1.0]})
    for left, right in zip(points, points[1:]):
        if h(0.5 * (left + right)) > 0.0:
            return left
    return 1.0


def plain_hub_damping(w: float, force: float, p: float, d: float) -> float:
    """The hub's PC written out: the least α ≥ 0 with ``w + F·q + α·q² ≥ 0``,
    ``q = p/(1 + dα)``: ``w(1+dα)² + F·p(1+dα) + α·p² = 0``, the root that does not
    cancel."""
    if w + force * p >= 0.0:
        return 0.0
    qa, qb, qc = w * d * d, 2 * w * d + force * p * d + p * p, w + force * p
    return -2.0 * qc / (qb + math.sqrt(qb * qb - 4 * qa * qc))


@pytest.mark.parametrize("impedance", ["10*s + 5 + 400/s", "-10*s - 5 - 400/s",
                                       "3*s + 40 + 100/s"])
def test_single_link_tdpn_steps_are_a_plain_two_port_tdpa(impedance):
    """Step by step, from the library's own state (a held/free switch at round-off would
    otherwise make two exact implementations' trajectories part: issue 16 §4): the node's
    scale, the hub's damping and output and all four port energies of a straightforward
    two-port TDPA (hub: admittance-type PC, ``F' = F + α·y``; node: impedance-type PC,
    ``v = λ·y_received``; observers ``E_0 + E_in(received by the other end) − E_out``)."""
    from tcopc_ros.sim.simulator import build_network, build_ports

    reserve = 0.05
    raw = dict(load_scenario("paper-sine").source, duration=4.0)
    raw["controller"] = {"kind": "tdpn", "tdpn_reserve": reserve}
    raw["nodes"] = [{"name": "n", "impedance": impedance,
                     "delay": {"type": "sinusoid", "a": 0.07, "split": 0.4}}]
    sc = parse_scenario(raw)
    hub, nodes, forward, backward = build_network(sc)
    port, node = build_ports(sc, nodes)[0], nodes[0]
    dt, (m, b, k) = sc.dt, (sc.hub.mass, sc.hub.damping, sc.hub.stiffness)
    d = 1.0 / (m / dt + b + k * dt)
    f_op = sc.operator_input.forces(sc.steps, dt)
    hub_in = hub_out = node_in = node_out = 0.0
    moved = 0.0
    for n in range(sc.steps):
        t = n * dt
        # the node end
        y_rcv, e_hub = forward[0].receive(t).tolist()
        g, feedthrough = node.free_force()[0], node.feedthrough
        budget = (e_hub + reserve - node_out) / dt
        lam = plain_node_scale(g, feedthrough, y_rcv, budget)
        command = port.command([y_rcv, e_hub], [g], feedthrough)
        tol = 1e-9 * max(1.0, abs(y_rcv))
        # (at the boundary, where the full command just fits to round-off, either is right)
        need = g * y_rcv + feedthrough * y_rcv * y_rcv
        if abs(need - budget) > 1e-9 * (abs(g * y_rcv) + abs(need) + budget):
            assert command[0] == pytest.approx(lam * y_rcv, rel=1e-9, abs=tol), n
        node.step(np.array(command))
        force = g + feedthrough * command[0]
        power = force * command[0]
        node_out += dt * max(power, 0.0)
        node_in += dt * max(-power, 0.0)
        reply = port.reply([force], command)
        assert reply[1] == pytest.approx(node_in, rel=1e-9, abs=1e-12)
        assert port.energy_out == pytest.approx(node_out, rel=1e-9, abs=1e-12)
        node_out, node_in = port.energy_out, port.energy_in     # carried on from the library
        moved = max(moved, abs(command[0]))
        backward[0].send(t, np.array(reply))
        # the hub end
        f_rcv, e_node = backward[0].receive(t).tolist()
        v, x = hub.velocity[0], hub.position[0]
        p = d * (m / dt * v - k * x + f_op[n] - f_rcv)
        w = (e_node + reserve - hub_out) / dt
        alpha = plain_hub_damping(w, f_rcv, p, d)
        step = hub.step([f_op[n]], [[f_rcv, e_node]])
        y = float(step.output[0])
        scale = max(1.0, abs(p), abs(f_rcv))
        if abs(w + f_rcv * p) <= 1e-9 * (w + abs(f_rcv * p)):
            pass                                # the boundary: damping or none are both right
        elif step.braked:
            assert d * alpha > 1e11 and y == 0.0, n
        else:
            assert y == pytest.approx(p / (1.0 + d * alpha), rel=1e-9, abs=1e-9 * scale), n
            assert step.alpha[0] * y * y == pytest.approx(alpha * y * y, rel=1e-9,
                                                         abs=1e-9 * scale), n
        power = (f_rcv + (0.0 if step.braked else step.alpha[0] * y)) * y
        hub_in += dt * max(power, 0.0)
        hub_out += dt * max(-power, 0.0)
        assert hub.port_energy_in[0] == pytest.approx(hub_in, rel=1e-9, abs=1e-12)
        assert hub.port_energy_out[0] == pytest.approx(hub_out, rel=1e-9, abs=1e-12)
        hub_in, hub_out = hub.port_energy_in[0], hub.port_energy_out[0]
        forward[0].send(t, np.array(hub.outgoing()[0]))
    assert moved > 1e-3                         # the node did move: the check is not vacuous


# -------------------------------------------------------- tdpa with the hub's index
def test_tdpa_share_credits_the_hub_index_by_the_weights():
    rng = seeded("share")
    m, dof, dt = 3, 1, 1e-3
    model = HubModel(0.5, 15.0, 1.0)
    q = [1.0, 4.0, 0.25]
    plain = HubCore(ImplicitEulerHub(model, dt), ControllerConfig.build(
        "tdpa", "exact", q, m, 15.0), dof)
    shared = HubCore(ImplicitEulerHub(model, dt), ControllerConfig.build(
        "tdpa", "exact", q, m, 15.0, hub_index="share"), dof)
    w = shared.config.weights
    credit = np.zeros(m)
    for _ in range(300):
        f_op, forces = rng.normal(size=dof) * 5, rng.normal(size=(m, dof)) * 20
        before = shared.link_energy.copy()
        step = shared.step(f_op, forces)
        y = step.output
        credit_step = dt * w * 15.0 * float(y @ y)
        np.testing.assert_allclose(shared.link_energy - before,
                                   dt * (step.forces_modified @ y) + credit_step,
                                   rtol=1e-9, atol=1e-12)
        credit += credit_step
        assert np.all(shared.link_energy >= -1e-9)
        plain.step(f_op, forces)
    assert np.all(credit > 0.0)
    assert not np.allclose(shared.dissipated, plain.dissipated)
