"""The decentralized baselines' channels (issue 16): tdpn, wave and tdpa with the hub index.

* the node-side solves: ``tdpn_node_scale`` gives the largest feasible scale in [0, 1];
  ``energy_limited_scale`` never lets a receiver output more than was sent;
* for arbitrary delivery — any delay, variation, loss (skipped samples) and reordering
  (a late sample older than one already delivered is dropped, as the delay line does) —
  and random passive or active nodes, every ``tdpn`` and ``wave`` channel stays passive at
  every step: ΔT·Σ(u'_i·y − f_i·v_i) ≥ −tol, and each end's own observer ≥ −tol;
* with one link ``tdpn`` equals a separate, straightforward two-port TDPA sample for sample;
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
from tcopc_ros.sim.simulator import simulate
from tcopc_ros.sim.summary import summarize


def seeded(name: str) -> np.random.Generator:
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


def run_channels(kind: str, seed: str, steps: int = 400):
    rng = seeded(seed)
    m = int(rng.integers(1, 4))
    dof = int(rng.integers(1, 3))
    dt = float(rng.choice([1e-3, 2e-3]))
    hub_model = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                         float(rng.choice([0.0, 1.0, 30.0])))
    extra = {"wave_impedance": (10.0 ** rng.uniform(0, 2.5, m)).tolist()} if kind == "wave" \
        else {}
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
    for state in run_channels("tdpn", f"tdpn-{case}"):
        hub, ports, tol = state["hub"], state["ports"], state["tol"]
        assert np.all(state["channel"] >= -tol), (state["n"], state["channel"])
        held_in = np.array([row[-1] for row in hub._held])
        assert np.all(held_in - np.array(hub.port_energy_out) >= -tol)      # hub observer
        assert all(p.observer >= -t for p, t in zip(ports, tol))            # node observers
        assert np.all(state["step"].alpha >= 0.0)
        assert all(0.0 <= p.scale <= 1.0 for p in ports)


@pytest.mark.parametrize("case", range(24))
def test_wave_channels_are_passive_for_any_delivery(case):
    for state in run_channels("wave", f"wave-{case}"):
        hub, ports, tol = state["hub"], state["ports"], state["tol"]
        assert np.all(state["channel"] >= -tol), (state["n"], state["channel"])
        sent_to_hub = np.array([row[-1] for row in hub._held])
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
def two_port_tdpa(op, node_matrices, m, b, k, dt, k_fwd, k_bwd, steps):
    """The two-port TDPA of one link written out plainly (1 DOF, integer delays).

    Hub: implicit Euler, admittance-type PC ``F' = F + α·v`` with the least α ≥ 0 that keeps
    ``E_in,node(received) − E_out,hub ≥ 0`` (solved with the hub's feedthrough: a quadratic
    in α). Node: impedance-type PC ``v = λ·v_received``, the largest λ ∈ [0, 1] that keeps
    ``E_in,hub(received) − E_out,node ≥ 0`` with the node's force ``f = g + D·v``.
    """
    a_n, b_n, c_n, d_n = (np.asarray(node_matrices[key], dtype=float) for key in "abcd")
    state = np.zeros(a_n.shape[0])
    D = float(d_n[0])
    d = 1.0 / (m / dt + b + k * dt)
    v = x = 0.0
    hub_in = hub_out = node_in = node_out = 0.0
    out_v, out_e = np.zeros(steps), np.zeros(steps)       # hub -> node messages
    back_f, back_e = np.zeros(steps), np.zeros(steps)     # node -> hub messages
    ys, alphas, commands = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    for n in range(steps):
        j = n - k_fwd
        r, e_hub = (out_v[j], out_e[j]) if j >= 0 else (0.0, 0.0)
        g = float(c_n[0] @ state)
        budget = (e_hub - node_out) / dt
        lam = 1.0
        if g * r + D * r * r > budget:                     # the largest feasible λ
            roots = np.roots([D * r * r, g * r, -budget]) if D != 0.0 else \
                np.array([budget / (g * r)])
            real = [z.real for z in roots if abs(z.imag) < 1e-12 and -1e-12 <= z.real <= 1.0]
            lam = max(0.0, min(real)) if real else 0.0
        u = lam * r
        f = g + D * u
        state = a_n @ state + b_n * u
        if f * u > 0.0:
            node_out += dt * f * u
        else:
            node_in -= dt * f * u
        back_f[n], back_e[n], commands[n] = f, node_in, u
        j = n - k_bwd
        force, e_node = (back_f[j], back_e[j]) if j >= 0 else (0.0, 0.0)
        p = d * (m / dt * v - k * x + op[n] - force)
        w = (e_node - hub_out) / dt
        alpha = 0.0
        if w + force * p < 0.0:     # w(1+dα)² + F·p(1+dα) + α p² = 0, the positive root
            qa, qb, qc = w * d * d, 2 * w * d + force * p * d + p * p, w + force * p
            alpha = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa) if qa > 0 else -qc / qb
        y = p / (1.0 + d * alpha)
        power = (force + alpha * y) * y
        if power > 0.0:
            hub_in += dt * power
        else:
            hub_out -= dt * power
        out_v[n], out_e[n] = y, hub_in
        ys[n], alphas[n] = y, alpha
        x += dt * y
        v = y
    return ys, alphas, commands


@pytest.mark.parametrize("impedance", ["10*s + 5 + 400/s", "-10*s - 5 - 400/s",
                                       "3*s + 40 + 100/s"])
def test_single_link_tdpn_equals_a_plain_two_port_tdpa(impedance):
    raw = dict(load_scenario("paper-sine").source, duration=4.0)
    raw["controller"] = {"kind": "tdpn"}
    raw["nodes"] = [{"name": "n", "impedance": impedance,
                     "delay": {"type": "constant", "round_trip": 0.07, "split": 0.4}}]
    sc = parse_scenario(raw)
    result = simulate(sc)
    node = RemoteNode(sc.nodes[0].model, sc.dt)
    m, b, k = sc.hub.mass, sc.hub.damping, sc.hub.stiffness
    steps = result.steps
    op = sc.operator_input.forces(sc.steps, sc.dt)[:steps]
    # the delay line's release rule for a constant delay: the newest step n' with
    # n'·ΔT + T <= n·ΔT (the same floats as core.delay), as integer lags
    lags = []
    for profile in (sc.nodes[0].forward, sc.nodes[0].backward):
        lag = 0
        while not (100 - lag) * sc.dt + profile.delay(0.0) <= 100 * sc.dt:
            lag += 1
        lags.append(lag)
    ys, alphas, commands = two_port_tdpa(op, node.discrete_model(), m, b, k, sc.dt, *lags,
                                         steps)
    scale = max(1.0, np.max(np.abs(ys)))
    np.testing.assert_allclose(result.output[:, 0], ys, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(result.node_command[:, 0, 0], commands, rtol=0,
                               atol=1e-9 * scale)
    held = np.isinf(result.alpha[:, 0])     # the library's held hub: d·α beyond HOLD_RATIO
    d = 1.0 / (m / sc.dt + b + k * sc.dt)
    assert np.all(d * alphas[held] > 1e11)
    np.testing.assert_allclose(result.alpha[~held, 0], alphas[~held], rtol=1e-7,
                               atol=1e-9 * max(1.0, np.max(alphas[~held], initial=0.0)))
    assert summarize(result)["channel_passive"]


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
