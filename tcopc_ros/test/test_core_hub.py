"""Hub model, implicit-Euler hub, HubCore basics and the classical cross-check (notes §5.5)."""

from __future__ import annotations

import math
import os

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub, output_feedback_passivity_index
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.errors import ConfigError

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 100
PROPS = settings(max_examples=EXAMPLES, deadline=None)

PAPER_HUB = "s/(0.5*s^2+15*s+1)"


# -------------------------------------------------------------------- HubModel
@pytest.mark.parametrize("text, mbk", [
    (PAPER_HUB, (0.5, 15.0, 1.0)),
    ("s/(0.5*s**2 + 15*s + 1)", (0.5, 15.0, 1.0)),
    ("2*s/(s^2+30*s+2)", (0.5, 15.0, 1.0)),         # common scale factor
    ("s/(0.5*s^2+15*s)", (0.5, 15.0, 0.0)),          # no spring (cancels to 1/(ms+b))
    ("2/(s+30)", (0.5, 15.0, 0.0)),                  # 1/(m s + b) scaled
    ("1/(0.5*s+15)", (0.5, 15.0, 0.0)),
    ("1/(4*s)", (4.0, 0.0, 0.0)),                    # a pure mass
])
def test_hub_from_text(text, mbk):
    hub = HubModel.from_text(text)
    assert (hub.mass, hub.damping, hub.stiffness) == pytest.approx(mbk, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("text", [
    "s", "5", "s^2/(s+1)", "1/(s^2+s+1)", "(s+2)/(s^2+3*s+1)",
    "s/(s^2-15*s+1)",          # negative damping
    "-s/(0.5*s^2+15*s+1)",     # negative mass
    "s/(0.5*s^2+15*s-1)",      # negative stiffness
    "s/(s^3+s^2+s+1)", "hello", "s/(", "",
])
def test_hub_from_text_rejects_non_msd(text):
    with pytest.raises(ConfigError) as info:
        HubModel.from_text(text, field="hub.model")
    assert info.value.field == "hub.model"
    assert str(info.value).startswith("hub.model: ")


def test_hub_from_text_zero_denominator_is_a_config_error():
    # Regression (tf_parse.py, fixed in 3f25563): 's/(s-s)' divides by the zero
    # polynomial; python-control's bare ValueError("... has a zero denominator")
    # used to escape instead of a ConfigError naming the field.
    with pytest.raises(ConfigError) as info:
        HubModel.from_text("s/(s-s)", field="hub.model")
    assert info.value.field == "hub.model"


@pytest.mark.parametrize("kwargs, field", [
    (dict(mass=0.0, damping=1.0, stiffness=1.0), "hub.mass"),
    (dict(mass=-1.0, damping=1.0, stiffness=1.0), "hub.mass"),
    (dict(mass=1.0, damping=-1.0, stiffness=1.0), "hub.damping"),
    (dict(mass=1.0, damping=1.0, stiffness=math.nan), "hub.stiffness"),
    (dict(mass=math.inf, damping=1.0, stiffness=1.0), "hub.mass"),
    (dict(mass="1", damping=1.0, stiffness=1.0), "hub.mass"),
])
def test_hub_model_rejects_bad_parameters(kwargs, field):
    with pytest.raises(ConfigError) as info:
        HubModel(**kwargs)
    assert info.value.field == field


def test_passivity_index_of_paper_hub():
    hub = HubModel.from_text(PAPER_HUB)
    assert output_feedback_passivity_index(hub) == pytest.approx(15.0, abs=1e-9)
    # python-control's own LMI value (needs cvxopt), independently of the fallback.
    assert float(ct.get_output_fb_index(hub.admittance())) == pytest.approx(15.0, rel=1e-6)
    assert output_feedback_passivity_index(HubModel(2.0, 3.0, 0.5)) == pytest.approx(3.0, rel=1e-6)


def test_admittance_is_the_model():
    sys = HubModel(0.5, 15.0, 1.0).admittance()
    w = 7.0
    expected = 1j * w / (0.5 * (1j * w) ** 2 + 15.0 * 1j * w + 1.0)
    assert complex(sys(1j * w)) == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------- implicit-Euler hub
@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf])
def test_hub_rejects_bad_dt(dt):
    with pytest.raises(ConfigError) as info:
        ImplicitEulerHub(HubModel(0.5, 15.0, 1.0), dt)
    assert info.value.field == "dt"


vec3 = st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3)


@PROPS
@given(m=st.floats(1e-3, 1e3), b=st.floats(0.0, 1e3), k=st.floats(0.0, 1e4),
       dt=st.floats(1e-5, 0.1), dof=st.integers(1, 3), x=vec3, v=vec3, f=vec3)
def test_implicit_euler_energy_inequality(m, b, k, dt, dof, x, v, f):
    hub = ImplicitEulerHub(HubModel(m, b, k), dt)
    x, v, f = (np.asarray(a[:dof]) for a in (x, v, f))
    d = hub.feedthrough
    assert d == pytest.approx(1.0 / (m / dt + b + k * dt), rel=1e-15)
    y = hub.prediction(x, v) + d * f
    x_new, v_new = hub.advance(x, y)
    # The defining backward-Euler equations.
    np.testing.assert_allclose(m * (v_new - v) / dt + b * v_new + k * x_new, f,
                               rtol=1e-7, atol=1e-7 * (np.abs(f).max() + m * np.abs(v).max() / dt
                                                       + k * np.abs(x).max() + 1.0))
    h0, h1 = hub.energy(x, v), hub.energy(x_new, v_new)
    supplied = dt * (float(f @ y) - b * float(y @ y))
    scale = h0 + h1 + dt * (abs(float(f @ y)) + b * float(y @ y))
    assert h1 - h0 <= supplied + 1e-12 * max(1.0, scale)


def test_hub_energy_formula():
    hub = ImplicitEulerHub(HubModel(0.5, 15.0, 2.0), 1e-3)
    assert hub.energy(np.array([3.0]), np.array([4.0])) == pytest.approx(0.25 * 16 + 9.0)


def test_heavy_damping_brakes_the_hub():
    # L-stability: a huge damper takes the velocity to ~0 in one step, no chatter.
    hub = ImplicitEulerHub(HubModel(0.5, 1e9, 0.0), 1e-3)
    y = hub.prediction(np.zeros(1), np.array([1.0]))
    assert 0.0 < y[0] < 1e-6


# ------------------------------------------------------------- HubCore basics
def make_core(kind="tcopc", solver="exact", q=(1.0, 1.0, 1.0), xi=15.0, dof=1,
              mbk=(0.5, 15.0, 1.0), dt=1e-3, alpha_max=None):
    hub = ImplicitEulerHub(HubModel(*mbk), dt)
    cfg = ControllerConfig.build(kind, solver, list(q), len(q), xi, alpha_max)
    return HubCore(hub, cfg, dof)


def test_core_none_is_the_open_loop_hub():
    core = make_core(kind="none")
    ref = ImplicitEulerHub(HubModel(0.5, 15.0, 1.0), 1e-3)
    x = v = np.zeros(1)
    rng = np.random.default_rng(3)
    for _ in range(50):
        f_op, forces = rng.normal(size=1) * 10, rng.normal(size=(3, 1)) * 10
        step = core.step(f_op, forces)
        y = ref.prediction(x, v) + ref.feedthrough * (f_op - forces.sum(axis=0))
        x, v = ref.advance(x, y)
        np.testing.assert_allclose(step.output, y, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(step.alpha, np.zeros(3))
        np.testing.assert_array_equal(step.forces_modified, forces)
        assert step.hub_energy == pytest.approx(ref.energy(x, v), rel=1e-12)


def test_core_holds_missing_samples():
    core = make_core(kind="none", q=(1.0, 1.0))
    core.step([0.0], [[1.0], [2.0]])
    step = core.step([0.0], [[math.nan], [5.0]])
    np.testing.assert_array_equal(step.forces_received, [[1.0], [5.0]])
    step = core.step([0.0], [[math.nan], [math.inf]])
    np.testing.assert_array_equal(step.forces_received, [[1.0], [5.0]])


def test_core_bounds_an_active_node_on_the_paper_hub():
    # One strongly active node (-40 N·s/m, one step late) pushing on the hub:
    # without control the loop diverges; with TCoPC-exact the observed energy
    # stays >= 0 and the hub's energy, hence its speed, stays bounded by the
    # operator's work (|v| <= sqrt(2 W/m)). (It need not settle: the just-needed
    # damping makes the loop lossless, not dissipative.)
    results = {}
    for kind in ("none", "tcopc"):
        core = make_core(kind=kind, q=(1.0,), xi=15.0)
        f_node = np.zeros(1)
        peak = 0.0
        for n in range(3000):
            step = core.step([1000.0 if n == 0 else 0.0], f_node)
            f_node = -40.0 * step.output
            peak = max(peak, abs(step.output[0]))
            if kind == "tcopc":
                assert step.energy >= -1e-12
                assert step.hub_energy <= step.operator_work * (1 + 1e-12)
                assert abs(step.output[0]) <= math.sqrt(2 * step.operator_work / 0.5) * (1 + 1e-9)
        results[kind] = abs(step.output[0])
    assert results["none"] > 1e6  # diverged
    assert results["tcopc"] < 10.0


def test_core_alpha_bound_reports_the_deficit():
    # With a cap on α the guarantee becomes "deficit carried forward": the energy
    # may go negative, but α never exceeds the bound.
    core = make_core(q=(1.0,), xi=0.0, alpha_max=0.5)
    f_node = np.zeros(1)
    energies = []
    for n in range(500):
        step = core.step([100.0 if n == 0 else 0.0], f_node)
        f_node = -40.0 * step.output
        assert np.all(step.alpha <= 0.5)
        assert np.all(step.alpha >= 0.0)
        energies.append(step.energy)
    assert min(energies) < 0.0


# -------------------------------------------- classical cross-check (notes §5.5)
def hannaford_ryu(op_forces, node_forces, m, b, k, dt):
    """Independent single-port time-domain passivity observer/controller.

    The controller acts on the measured hub velocity (the previous step's
    output); the hub is integrated with backward Euler.
    """
    x = v = 0.0
    energy = 0.0
    out = []
    for f_op, f in zip(op_forces, node_forces):
        y = v                                   # measured flow sent to the node
        energy += dt * f * y                    # passivity observer
        alpha = 0.0
        if energy < 0.0 and y * y > 0.0:        # passivity controller
            alpha = -energy / (dt * y * y)
            energy = 0.0
        f_mod = f + alpha * y
        v = (m * v / dt - k * x + f_op - f_mod) / (m / dt + b + k * dt)
        x += dt * v
        out.append((y, alpha, f_mod, energy))
    return out


forces_seq = st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
                      min_size=1, max_size=60)


def run_single(kind, pairs, mbk, dt):
    core = make_core(kind=kind, solver="explicit", q=(1.0,), xi=0.0, mbk=mbk, dt=dt)
    return [core.step([fo], [[fn]]) for fo, fn in pairs]


def assert_steps_agree(a, b, d, dt, rtol=1e-9):
    """Same trajectory to round-off: outputs, forces, energies and dissipated power.

    (Not bit for bit: the centralized observer sums Python floats while the
    per-link observer accumulates with numpy; the explicit rule leaves a
    round-off residual energy that the next step corrects with a tiny α.)
    """
    assert len(a) == len(b)
    f_scale = max([1.0] + [float(np.abs(s.forces_received).max()) for s in a]
                  + [float(np.abs(s.forces_modified).max()) for s in a])
    y_scale = max([1e-300] + [float(np.abs(s.output).max()) for s in a]) + d * f_scale
    e_scale = max([1e-300] + [abs(s.operator_work) + abs(s.energy_uncontrolled) for s in a]) \
        + dt * f_scale * y_scale
    for s, t in zip(a, b):
        np.testing.assert_allclose(s.output, t.output, rtol=rtol, atol=rtol * y_scale)
        np.testing.assert_allclose(s.forces_received, t.forces_received, rtol=rtol,
                                   atol=rtol * f_scale)
        np.testing.assert_allclose(s.forces_modified, t.forces_modified, rtol=rtol,
                                   atol=rtol * f_scale)
        assert s.energy == pytest.approx(t.energy, rel=rtol, abs=rtol * e_scale)
        assert s.hub_energy == pytest.approx(t.hub_energy, rel=rtol, abs=rtol * e_scale)
        assert s.operator_work == pytest.approx(t.operator_work, rel=rtol, abs=rtol * e_scale)
        np.testing.assert_allclose(s.dissipated, t.dissipated, rtol=rtol, atol=rtol * e_scale)
        assert s.braked == t.braked


@PROPS
@given(pairs=forces_seq, m=st.floats(0.01, 10.0), b=st.floats(0.0, 50.0),
       k=st.floats(0.0, 100.0), dt=st.sampled_from([1e-3, 1e-2]))
def test_single_node_tcopc_equals_tdpa_equals_hannaford_ryu(pairs, m, b, k, dt):
    a = run_single("tcopc", pairs, (m, b, k), dt)
    t = run_single("tdpa", pairs, (m, b, k), dt)
    assert_steps_agree(a, t, 1.0 / (m / dt + b + k * dt), dt)
    replay_hannaford_ryu(a, [p[0] for p in pairs], m, b, k, dt)


def replay_hannaford_ryu(steps, op_forces, m, b, k, dt, rtol=1e-9):
    """Check each step against the classical observer/controller and backward Euler.

    Step by step from the core's own measured flow: the explicit controller makes
    α = -E/(ΔT y²), which for a round-off-sized y turns the sign of a round-off
    residual into an O(1) force; comparing whole independent trajectories would
    test that chaos, not the controller.
    """
    d = 1.0 / (m / dt + b + k * dt)
    f_scale = max([1.0] + [abs(s.forces_received[0, 0]) + abs(s.forces_modified[0, 0])
                           for s in steps] + [abs(f) for f in op_forces])
    y_scale = max([1e-300] + [abs(s.output[0]) for s in steps]) + d * f_scale
    e_scale = max([1e-300] + [abs(s.operator_work) + abs(s.energy_uncontrolled)
                              for s in steps]) + dt * f_scale * y_scale
    energy, x, v = 0.0, 0.0, 0.0
    for step, f_op in zip(steps, op_forces):
        y = step.output[0]
        assert y == pytest.approx(v, rel=rtol, abs=rtol * y_scale)   # backward-Euler hub
        f = step.forces_received[0, 0]
        energy += dt * f * y                                          # observer
        alpha = 0.0
        if energy < 0.0 and y * y > 0.0:                              # controller
            alpha = -energy / (dt * y * y)
            energy = 0.0
        assert step.alpha[0] >= 0.0
        assert step.energy == pytest.approx(energy, abs=rtol * e_scale)
        assert step.alpha[0] * y * y == pytest.approx(alpha * y * y, rel=rtol,
                                                      abs=rtol * e_scale / dt)
        if abs(y) > 1e-6 * y_scale:
            assert step.forces_modified[0, 0] == pytest.approx(f + alpha * y, rel=rtol,
                                                                abs=rtol * f_scale)
        energy = step.energy  # follow the core's residual (round-off) from here on
        v = (m * y / dt - k * x + f_op - step.forces_modified[0, 0]) / (m / dt + b + k * dt)
        x += dt * v


def compare_with_reference(steps, ref, dt, d, rtol):
    """Whole-trajectory comparison with the independent reference (realistic signals)."""
    f_scale = max([1.0] + [abs(r[2]) for r in ref] + [abs(s.forces_received[0, 0]) for s in steps])
    y_scale = max([1e-300] + [abs(r[0]) for r in ref]) + d * f_scale
    e_scale = max([1e-300] + [s.operator_work for s in steps]) + dt * f_scale * y_scale
    for step, (y, alpha, f_mod, energy) in zip(steps, ref):
        assert step.alpha[0] >= 0.0
        assert step.output[0] == pytest.approx(y, rel=rtol, abs=rtol * y_scale)
        assert step.energy == pytest.approx(energy, abs=rtol * e_scale)
        assert step.alpha[0] * y * y == pytest.approx(alpha * y * y, rel=rtol,
                                                      abs=rtol * e_scale / dt)
        if abs(y) > 1e-6 * y_scale:
            assert step.forces_modified[0, 0] == pytest.approx(f_mod, rel=rtol,
                                                                abs=rtol * f_scale)


def test_single_node_closed_loop_cross_check():
    # Closed loop with an active, delayed environment: the controller acts often.
    mbk, dt = (0.5, 15.0, 1.0), 1e-3
    cores = {kind: make_core(kind=kind, solver="explicit", q=(1.0,), xi=0.0, mbk=mbk, dt=dt)
             for kind in ("tcopc", "tdpa")}
    steps = {kind: [] for kind in cores}
    for kind, core in cores.items():
        history = [np.zeros(1)] * 20
        for n in range(2000):
            f_op = 20.0 * (math.sin(math.pi * n * dt) + math.sin(0.5 * math.pi * n * dt))
            step = core.step([f_op], [history[-20]])
            history.append(-30.0 * step.output - 500.0 * core.position)  # active, 20 ms late
            steps[kind].append(step)
    assert_steps_agree(steps["tcopc"], steps["tdpa"], cores["tcopc"].hub.feedthrough, dt)
    active = sum(1 for s in steps["tcopc"] if s.alpha[0] > 0.0)
    assert active > 50
    # Re-run the recorded received forces through the independent reference.
    op = [20.0 * (math.sin(math.pi * n * dt) + math.sin(0.5 * math.pi * n * dt))
          for n in range(2000)]
    received = [s.forces_received[0, 0] for s in steps["tcopc"]]
    ref = hannaford_ryu(op, received, *mbk, dt)
    compare_with_reference(steps["tcopc"], ref, dt, d=cores["tcopc"].hub.feedthrough, rtol=1e-7)
