"""Property tests of HubCore with the exact solver and the consistent hub (issue §4).

For arbitrary finite sequences of operator forces and received forces (M = 1…5
nodes, 1…3 DOF, magnitudes 0 and 1e-12 … 1e6, sign flips), random diagonal Q
(1e-4 … 1e4) and random positive hub parameters:

* closed-loop observed energy ≥ −1e-9·max(1, scale) after every step;
* every α ≥ 0 (inf only while braked);
* dissipated energy is shared exactly as distribution_weights(Q);
* the hub's stored energy never exceeds the operator's work: summing
  H⁺ − H ≤ ΔT(F_totalᵀy − b yᵀy) (notes §5.2) with F_total = f_op − Σ(u_i + α_i y)
  gives H[N] ≤ W_op[N] − E[N] + (ξ − b)ΔTΣ yᵀy ≤ W_op[N] for E ≥ 0 and ξ ≤ b.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.core.weights import distribution_weights

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 120
PROPS = settings(max_examples=EXAMPLES, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: Per-step signal magnitudes: exactly 0, tiny, ordinary and large.
MAGNITUDE = st.one_of(st.just(0.0), st.sampled_from([1e-12, 1e-6, 1.0, 1e3, 1e6]),
                      st.floats(-12.0, 6.0).map(lambda x: 10.0 ** x))
#: How a row of forces evolves: fresh random, sign flip of the previous, zero, repeat.
PATTERN = st.sampled_from(["fresh", "fresh", "flip", "zero", "hold"])
#: Received rows may also be lost (NaN: the hub holds the link's last valid value).
ROW_PATTERN = st.sampled_from(["fresh", "fresh", "flip", "zero", "hold", "lost"])


def evolve(pattern, previous, rng, draw):
    """Next value of a force vector following one of the PATTERN rules."""
    if pattern == "fresh":
        return rng.normal(size=previous.shape) * draw(MAGNITUDE)
    if pattern == "flip":
        return -previous
    if pattern == "zero":
        return np.zeros_like(previous)
    return previous.copy()


@st.composite
def scenarios(draw, kind="tcopc"):
    m_nodes = draw(st.integers(1, 5))
    dof = draw(st.integers(1, 3))
    mass = 10.0 ** draw(st.floats(-3.0, 2.0))
    damping = 10.0 ** draw(st.floats(-3.0, 3.0))
    stiffness = draw(st.one_of(st.just(0.0), st.floats(-3.0, 4.0).map(lambda x: 10.0 ** x)))
    dt = draw(st.sampled_from([1e-4, 1e-3, 1e-2, 0.05]))
    xi = damping * draw(st.sampled_from([1.0, 1.0, 0.5, 0.0]))  # ξ ≤ b: the model's index or less
    q = [10.0 ** draw(st.floats(-4.0, 4.0)) for _ in range(m_nodes)]
    n_steps = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    ops, forces = [], []
    prev_op, prev_f = np.zeros(dof), np.zeros((m_nodes, dof))
    for _ in range(n_steps):
        pattern = draw(PATTERN)
        f_op = evolve(pattern, prev_op, rng, draw)
        rows = np.empty((m_nodes, dof))
        sent = prev_f.copy()
        for i in range(m_nodes):
            pattern = draw(ROW_PATTERN)
            if pattern == "lost":
                rows[i] = np.nan
                continue
            rows[i] = evolve(pattern, prev_f[i], rng, draw)
            sent[i] = rows[i]
        ops.append(f_op)
        forces.append(rows)
        prev_op, prev_f = f_op, sent
    return dict(kind=kind, m_nodes=m_nodes, dof=dof, mbk=(mass, damping, stiffness), dt=dt,
                xi=xi, q=q, ops=ops, forces=forces)


def build(sc, solver="exact", kind=None):
    hub = ImplicitEulerHub(HubModel(*sc["mbk"]), sc["dt"])
    cfg = ControllerConfig.build(kind or sc["kind"], solver, sc["q"], sc["m_nodes"], sc["xi"])
    return HubCore(hub, cfg, sc["dof"])


@PROPS
@given(sc=scenarios())
def test_exact_tcopc_invariants(sc):
    core = build(sc)
    dt, b, xi = sc["dt"], sc["mbk"][1], sc["xi"]
    weights = distribution_weights(core.config.q)
    energy_prev, hub_prev = 0.0, 0.0
    exchanged = 0.0  # Σ ΔT·|power terms|: the scale of the round-off in E
    held = np.zeros((sc["m_nodes"], sc["dof"]))
    for f_op, forces in zip(sc["ops"], sc["forces"]):
        step = core.step(f_op, forces)
        lost = np.any(~np.isfinite(forces), axis=1)
        held[~lost] = forces[~lost]
        np.testing.assert_array_equal(step.forces_received, held)  # zero-order hold
        y = step.output
        damping_forces = step.forces_modified - step.forces_received
        exchanged += dt * (xi * float(y @ y) + float(np.abs(step.forces_received @ y).sum())
                           + float(np.abs(damping_forces @ y).sum())
                           + abs(float(f_op @ y)))
        scale = max(1.0, exchanged, step.operator_work, step.hub_energy)
        tol = 1e-9 * scale

        # α ≥ 0; infinite only while the hub is held (then y = 0).
        assert np.all(step.alpha >= 0.0)
        if step.braked:
            assert np.all(np.isinf(step.alpha))
            np.testing.assert_array_equal(y, np.zeros(sc["dof"]))
        else:
            assert np.all(np.isfinite(step.alpha))
            np.testing.assert_allclose(damping_forces, np.outer(step.alpha, y),
                                       rtol=1e-9, atol=1e-12 * float(np.abs(held).max() + 1))

        # The observer's bookkeeping, recomputed independently.
        observed = energy_prev + dt * (xi * float(y @ y)
                                       + float(step.forces_modified.sum(axis=0) @ y))
        assert step.energy == pytest.approx(observed, abs=tol)
        # The guarantee.
        assert step.energy >= -tol, (step.energy, scale)

        # The hub's energy: one-step inequality and the bound by the operator's work.
        f_total = f_op - step.forces_modified.sum(axis=0)
        assert step.hub_energy - hub_prev <= dt * (float(f_total @ y) - b * float(y @ y)) + tol
        assert step.hub_energy <= step.operator_work + tol, (step.hub_energy, step.operator_work)
        energy_prev, hub_prev = step.energy, step.hub_energy

    total = float(step.dissipated.sum())
    assert np.all(step.dissipated >= -1e-9 * max(1.0, exchanged))
    if total > 1e-250:
        np.testing.assert_allclose(step.dissipated / total, weights, rtol=0, atol=1e-9)


@PROPS
@given(sc=scenarios(kind="tdpa"))
def test_exact_tdpa_keeps_every_link_passive(sc):
    core = build(sc)
    dt = sc["dt"]
    exchanged = np.zeros(sc["m_nodes"])
    for f_op, forces in zip(sc["ops"], sc["forces"]):
        step = core.step(f_op, forces)
        y = step.output
        exchanged += dt * np.abs(step.forces_modified @ y) + dt * np.abs(step.forces_received @ y)
        assert np.all(step.alpha >= 0.0)
        assert np.all(np.isinf(step.alpha)) == step.braked or not step.braked
        assert np.all(core.link_energy >= -1e-9 * np.maximum(1.0, exchanged)), core.link_energy
        assert step.hub_energy <= step.operator_work + 1e-9 * max(1.0, step.operator_work,
                                                                  float(exchanged.sum()))


@PROPS
@given(sc=scenarios())
def test_none_and_explicit_never_produce_negative_alpha(sc):
    for kind, solver in (("none", "exact"), ("tcopc", "explicit"), ("tdpa", "explicit")):
        core = build(sc, solver=solver, kind=kind)
        for f_op, forces in zip(sc["ops"], sc["forces"]):
            step = core.step(f_op, forces)
            assert np.all(step.alpha >= 0.0)
            assert np.all(np.isfinite(step.alpha))
            if kind == "none":
                np.testing.assert_array_equal(step.forces_modified, step.forces_received)


@PROPS
@given(sc=scenarios(), full=st.booleans())
def test_explicit_tcopc_alpha_is_the_weighted_pseudo_inverse(sc, full):
    """The explicit rule is the paper's A = −S†·E_obs/ΔT with S = yᵀy·1."""
    from tcopc_ros.core.weights import weighted_pseudo_inverse
    core = build(sc, solver="explicit")
    dt, xi = sc["dt"], sc["xi"]
    for f_op, forces in zip(sc["ops"], sc["forces"]):
        e_prev = core.energy
        step = core.step(f_op, forces)
        y = step.output
        y2 = float(y @ y)
        e_obs = e_prev / dt + xi * y2 + float(step.forces_received.sum(axis=0) @ y)
        if e_obs >= 0.0 or y2 == 0.0:
            np.testing.assert_array_equal(step.alpha, np.zeros(sc["m_nodes"]))
            continue
        expected = -weighted_pseudo_inverse(np.full(sc["m_nodes"], y2), core.config.q) * e_obs
        np.testing.assert_allclose(step.alpha, expected, rtol=1e-9)


@pytest.mark.parametrize("q, node2", [([1.0, 1.0, 1.0], 1 / 3), ([1.0, 1e-4, 1.0], 0.9998),
                                       ([1.0, 1e4, 1.0], 5e-5)])
def test_exact_tcopc_paper_nodes_q_split(q, node2):
    """The paper's three nodes (one passive, two active) behind constant delays, 3 s of sine."""
    from tcopc_ros.core.delay import ConstantDelay, DelayLine
    from tcopc_ros.core.remote import RemoteNode, RemoteNodeModel
    dt = 1e-3
    hub = ImplicitEulerHub(HubModel(0.5, 15.0, 1.0), dt)
    core = HubCore(hub, ControllerConfig.build("tcopc", "exact", q, 3, 15.0), 1)
    impedances = ("10*s + 5 + 400/s", "-10*s - 5 - 400/s", "-20*s - 10 - 800/s")
    nodes = [RemoteNode(RemoteNodeModel(f"n{i}", z, 100.0), dt) for i, z in enumerate(impedances)]
    round_trip = (0.05, 0.10, 0.15)
    fwd = [DelayLine(ConstantDelay(rt / 2), np.zeros(1)) for rt in round_trip]
    bwd = [DelayLine(ConstantDelay(rt / 2), np.zeros(1)) for rt in round_trip]
    for n in range(3000):
        t = n * dt
        f_op = 20.0 * (math.sin(math.pi * t) + math.sin(0.5 * math.pi * t))
        received = np.array([line.receive(t) for line in bwd])
        step = core.step([f_op], received)
        for i in range(3):
            fwd[i].send(t, step.output)
            bwd[i].send(t, nodes[i].step(fwd[i].receive(t)))
        tol = 1e-9 * max(1.0, step.operator_work)
        assert step.energy >= -tol
        assert step.hub_energy <= step.operator_work + tol
        assert np.all(step.alpha >= 0.0)
    assert step.dissipated.sum() > 1.0  # the active nodes did inject energy
    share = step.dissipated / step.dissipated.sum()
    np.testing.assert_allclose(share, distribution_weights(np.diag(q)), atol=1e-9)
    assert share[1] == pytest.approx(node2, rel=1e-3)


def test_exact_tdpa_tiny_free_motion_does_not_crash():
    # Regression (damping.py solve_link_damping_exact, needs(), reached from
    # HubCore with kind tdpa; fixed in 3f25563): a hub velocity of 2e-151 m/s (a
    # long-decayed motion) and a tiny force against it made s*s*p2 underflow to 0
    # at the bisection's lower end: ZeroDivisionError escaped from step().
    hub = ImplicitEulerHub(HubModel(0.5, 15.0, 1.0), 1e-3)
    core = HubCore(hub, ControllerConfig.build("tdpa", "exact", [1.0], 1, 15.0), 1)
    core.step([1e-148], [[0.0]])
    step = core.step([0.0], [[-1e-160]])
    assert np.all(step.alpha >= 0.0)
    assert core.link_energy[0] >= -1e-300


@PROPS
@given(sc=scenarios(), kind=st.sampled_from(["tcopc", "tdpa", "none"]))
def test_plain_python_step_equals_compiled_step(sc, kind):
    """The one hub step run as plain Python on the records gives HubCore's compiled bits."""
    from tcopc_ros.core.step import hub_step, new_state, new_work

    core = build(sc, kind=kind)
    state, work = new_state(core.params), new_work(core.params)
    for f_op, forces in zip(sc["ops"], sc["forces"]):
        core.step_arrays(f_op, forces)
        hub_step(core.params, state, work, np.asarray(f_op, dtype=float),
                 np.asarray(forces, dtype=float))
        for compiled, python in ((core.state, state), (core.work, work)):
            for name, a, b in zip(compiled._fields, compiled, python):
                np.testing.assert_array_equal(a, b, err_msg=name)


@PROPS
@given(sc=scenarios(), caps=st.lists(st.floats(-2.0, 4.0), min_size=5, max_size=5))
def test_exact_tcopc_with_damping_bounds(sc, caps):
    """With α bounds: α ≤ bound, never braked, and E ≥ 0 as long as no bound was hit."""
    hub = ImplicitEulerHub(HubModel(*sc["mbk"]), sc["dt"])
    bounds = [10.0 ** c for c in caps[:sc["m_nodes"]]]
    cfg = ControllerConfig.build("tcopc", "exact", sc["q"], sc["m_nodes"], sc["xi"], bounds)
    core = HubCore(hub, cfg, sc["dof"])
    saturated = False
    scale = 1.0
    for f_op, forces in zip(sc["ops"], sc["forces"]):
        step = core.step(f_op, forces)
        assert np.all(step.alpha >= 0.0)
        assert np.all(step.alpha <= np.asarray(bounds) * (1 + 1e-12))
        assert not step.braked
        saturated |= bool(np.any(step.alpha >= np.asarray(bounds) * (1 - 1e-9)))
        scale = max(scale, abs(step.energy_uncontrolled), step.operator_work,
                    float(np.abs(step.dissipated).sum()))
        if not saturated:
            assert step.energy >= -1e-9 * scale
