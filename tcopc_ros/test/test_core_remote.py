"""Remote node (follower velocity loop + environment impedance) and tf_parse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from tcopc_ros.core.remote import DEFAULT_FOLLOWER_BANDWIDTH, RemoteNode, RemoteNodeModel
from tcopc_ros.core.tf_parse import parse_tf, relative_degree, tf_coefficients
from tcopc_ros.errors import ConfigError

DT = 1e-3


def run(node, commands):
    return np.array([node.step(np.atleast_1d(u)).copy() for u in commands])


# ------------------------------------------------------------------ remote node
def test_pure_damper_steady_force():
    node = RemoteNode(RemoteNodeModel("n", "5", follower_bandwidth=1e4), DT)
    forces = run(node, [0.3] * 500)
    assert forces[-1, 0] == pytest.approx(5.0 * 0.3, rel=1e-9)
    assert node.follower_velocity[0] == pytest.approx(0.3, rel=1e-9)


def test_pure_damper_default_bandwidth_steady_force():
    node = RemoteNode(RemoteNodeModel("n", "5"), DT)
    assert node.model.follower_bandwidth == DEFAULT_FOLLOWER_BANDWIDTH
    forces = run(node, [-2.0] * 2000)
    assert forces[-1, 0] == pytest.approx(-10.0, rel=1e-9)


def test_improper_by_one_impedance():
    # Z = 10 s + 5 + 400/s on a constant command: F → 5 v + 400 x_f (the mass term vanishes).
    node = RemoteNode(RemoteNodeModel("n", "10*s + 5 + 400/s", 100.0), DT, dof=2)
    v = np.array([0.1, -0.2])
    for _ in range(1000):
        force = node.step(v)
    np.testing.assert_allclose(node.follower_velocity, v, rtol=1e-9)
    np.testing.assert_allclose(force, 5.0 * v + 400.0 * node.follower_position, rtol=1e-6)
    # The position is the integral of the follower velocity: v·(t − (1 − e^{−ω t})/ω),
    # sampled before the last update (t = 999 ΔT).
    t = 999 * DT
    np.testing.assert_allclose(node.follower_position, v * (t - (1 - math.exp(-100.0 * t)) / 100.0),
                               rtol=1e-9)


def test_mass_term_acts_on_follower_acceleration():
    # Z = 2 s: F = 2·dv_f/dt; for a step command v_f = 1 − e^{−ω t}, dv_f/dt = ω e^{−ω t}.
    wf = 50.0
    node = RemoteNode(RemoteNodeModel("n", "2*s", wf), DT)
    forces = run(node, [1.0] * 200)[:, 0]
    t = np.arange(200) * DT
    expected = 2.0 * wf * np.exp(-wf * t)
    np.testing.assert_allclose(forces[1:], expected[1:], rtol=0.05)  # ZOH sampling of v_cmd


@pytest.mark.parametrize("wf", [30.0, 100.0])
def test_follower_tracks_a_step_with_time_constant(wf):
    node = RemoteNode(RemoteNodeModel("n", "5", wf), DT)
    v = []
    for _ in range(400):
        node.step([1.0])
        v.append(node.follower_velocity[0])
    v = np.array(v)
    # ZOH-exact first-order loop: v_f[n] = 1 − exp(−ω_f·n·ΔT) (output before the update).
    expected = 1.0 - np.exp(-wf * np.arange(400) * DT)
    np.testing.assert_allclose(v, expected, atol=1e-9)
    # One time constant 1/ω_f after the step the follower is at 1 − 1/e (to one sample).
    n_tau = int(round(1.0 / wf / DT))
    assert v[n_tau] == pytest.approx(1.0 - math.exp(-1.0), abs=wf * DT)
    assert v[n_tau - 1] < 1.0 - math.exp(-1.0) <= v[n_tau + 1]


def test_nodes_of_several_dof_are_independent_copies():
    multi = RemoteNode(RemoteNodeModel("n", "10*s + 5 + 400/s", 30.0), DT, dof=3)
    singles = [RemoteNode(RemoteNodeModel("n", "10*s + 5 + 400/s", 30.0), DT) for _ in range(3)]
    rng = np.random.default_rng(5)
    for _ in range(100):
        u = rng.normal(size=3)
        f = multi.step(u)
        for i in range(3):
            assert f[i] == pytest.approx(singles[i].step([u[i]])[0], rel=1e-12, abs=1e-12)


def test_active_node_is_the_negative_of_the_passive_one():
    pos = RemoteNode(RemoteNodeModel("a", "10*s + 5 + 400/s"), DT)
    neg = RemoteNode(RemoteNodeModel("b", "-10*s - 5 - 400/s"), DT)
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = rng.normal(size=1)
        assert neg.step(u)[0] == pytest.approx(-pos.step(u)[0], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("text, why", [
    ("s^2", "relative degree"), ("s**2 + 1", "relative degree"), ("s^3/(s+1)", "relative degree"),
    ("garbage text", "parsable"), ("10*s +", "parsable"), ("x + 1", "Laplace variable"),
    ("0", "non-zero"), ("", "transfer-function text"),
])
def test_remote_rejects(text, why):
    with pytest.raises(ConfigError) as info:
        RemoteNodeModel("arm", text)
    assert info.value.field == "nodes[arm].impedance"
    assert why in str(info.value)


def test_remote_zero_denominator_is_a_config_error():
    # Regression (tf_parse.py, fixed in 3f25563): division by a polynomial that is
    # identically zero ('1/(s-s)') used to escape as python-control's ValueError
    # ("Input 1, output 1 has a zero denominator.") instead of a ConfigError.
    with pytest.raises(ConfigError) as info:
        RemoteNodeModel("arm", "1/(s-s)")
    assert info.value.field == "nodes[arm].impedance"


@pytest.mark.parametrize("wf", [0.0, -1.0, math.nan, math.inf, "100"])
def test_remote_rejects_bad_bandwidth(wf):
    with pytest.raises(ConfigError) as info:
        RemoteNodeModel("arm", "5", wf)
    assert info.value.field == "nodes[arm].follower_bandwidth"


# --------------------------------------------------------------------- tf_parse
@pytest.mark.parametrize("text", [
    '__import__("os")', '__import__("os").system("true")', "a.b", "s.real", "lambda: 1",
    "lambda s: s", "x", "os", "open('f')", "s[0]", "[s]", "(s, 1)", "{s}", "'a'", "b'a'",
    "s if s else 1", "1 < s", "s % 2", "s // 2", "s @ s", "s ^ 1.5", "s ** -1", "s ** s",
    "s ** (1 + 1)", "s ** 9", "True", "None", "1e400", "1/0", "(s+1)/0.0", "f(s)", "abs(s)",
    "s; 1", "s = 1", "", "   ", "(", "s" * 600,
])
def test_parse_tf_rejects_unsafe_or_invalid(text):
    with pytest.raises(ConfigError) as info:
        parse_tf(text, field="nodes[0].impedance")
    assert info.value.field == "nodes[0].impedance"
    assert str(info.value).startswith("nodes[0].impedance: expected ")


@pytest.mark.parametrize("value", [None, 5, 1.5, ["s"]])
def test_parse_tf_rejects_non_text(value):
    with pytest.raises(ConfigError):
        parse_tf(value)


@pytest.mark.parametrize("text, num, den", [
    ("s^2/(s+1)", [1, 0, 0], [1, 1]),
    ("s**2/(s+1)", [1, 0, 0], [1, 1]),
    ("10*s + 5 + 400/s", [10, 5, 400], [1, 0]),
    ("s/(0.5*s^2+15*s+1)", [1, 0], [0.5, 15, 1]),
    ("(s+1)^2", [1, 2, 1], [1]),
    ("2^3", [8], [1]),                      # '^' is a power, not XOR
    ("-(s)", [-1, 0], [1]),
    ("+5", [5], [1]),
    ("1/(s**0)", [1], [1]),
])
def test_parse_tf_values(text, num, den):
    sys = parse_tf(text)
    n, d = tf_coefficients(sys)
    # Compare the rational function (coefficients up to a common scale).
    scale = d[0] / den[0]
    np.testing.assert_allclose(n / scale, num, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d / scale, den, rtol=1e-12, atol=1e-12)


def test_relative_degree():
    assert relative_degree(parse_tf("10*s + 5 + 400/s")) == -1
    assert relative_degree(parse_tf("s^2")) == -2
    assert relative_degree(parse_tf("5")) == 0
    assert relative_degree(parse_tf("s/(0.5*s^2+15*s+1)")) == 1


def test_parse_tf_zero_denominator_is_a_config_error():
    # Regression (see test_remote_zero_denominator_is_a_config_error).
    with pytest.raises(ConfigError):
        parse_tf("s/(s-s)", field="z")


# The analysis evaluates transfer-function text without python-control (the same
# evaluator over numpy coefficient pairs): it must give python-control's coefficients.
_LEAVES = st.one_of(st.just("s"), st.sampled_from(["1", "2", "0.5", "15", "400", "1e-3", "3.7"]))
_EXPRESSIONS = st.recursive(_LEAVES, lambda inner: st.one_of(
    st.tuples(inner, st.sampled_from(["+", "-", "*", "/"]), inner).map(
        lambda t: f"({t[0]} {t[1]} {t[2]})"),
    st.tuples(inner, st.integers(0, 3)).map(lambda t: f"{t[0]}^{t[1]}"),
    inner.map(lambda e: f"-{e}")), max_leaves=8)


def _python_control_coefficients(text: str):
    """The coefficients python-control computes for ``text`` (the models' path)."""
    import ast

    import control as ct

    from tcopc_ros.core.tf_parse import _evaluate

    tree = ast.parse(text.replace("^", "**"), mode="eval")
    value = _evaluate(tree, ct.tf("s"), "z", text)
    return tf_coefficients(ct.tf([value], [1.0]) if isinstance(value, float) else value)


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(text=_EXPRESSIONS)
@example(text="((s / s) - (s / s)) + 1")      # a zero numerator gets the denominator 1
@example(text="(1 / (s - s)) + 1")             # a zero denominator is an error
@example(text="2 - (s^2 / (0.5 * s)) ^ 3")
def test_rational_coefficients_equal_python_control_to_the_bit(text):
    from tcopc_ros.core.tf_parse import rational_coefficients

    try:
        expected = _python_control_coefficients(text)
    except (ValueError, ZeroDivisionError, ConfigError):
        with pytest.raises(ConfigError):
            rational_coefficients(text, "z")
        return
    try:
        num, den = rational_coefficients(text, "z")
    except ConfigError:
        # refused by the checks after the evaluation: python-control's values fail them too
        coefs = np.abs(np.concatenate(expected))
        coefs = coefs[coefs != 0.0]
        assert (not np.any(expected[0]) or max(c.size for c in expected) > 17
                or np.any(coefs < 1e-100) or np.any(coefs > 1e100)), text
        return
    assert np.array_equal(num, expected[0]) and np.array_equal(den, expected[1]), text


@pytest.mark.parametrize("text", ["10*s + 5 + 400/s", "-20*s - 10 - 800/s", "5", "2*s",
                                  "-5 - 100/s", "s*(s+30)/(s+30)", "1/(s^2+2*s+5)",
                                  "(s+1)^2/(s+3)", "37.3*s - 12.9 + 1234.5/s"])
@pytest.mark.parametrize("wf", [30.0, 100.0, 1e4])
def test_discretization_is_python_controls_to_the_bit(text, wf, monkeypatch, tmp_path):
    """The node's ZOH model without python-control objects equals c2d of the
    python-control model bit for bit (and the memo returns exactly what it stored)."""
    import control as ct

    from tcopc_ros.core import model_cache
    from tcopc_ros.core.remote import discrete_matrices

    monkeypatch.setenv("TCOPC_MODEL_CACHE", str(tmp_path))
    model_cache.clear_memory()
    model = RemoteNodeModel("n", text, wf)
    sysd = ct.c2d(model.continuous_system(), DT, "zoh")
    expected = {"a": np.asarray(sysd.A), "b": np.asarray(sysd.B)[:, 0],
                "c": np.asarray(sysd.C), "d": np.asarray(sysd.D)[:, 0]}
    for _ in range(2):                       # computed, then read back from the disk memo
        got = discrete_matrices(model, DT)
        for key, value in expected.items():
            array = np.asarray(got[key], dtype=float)
            assert array.shape == value.shape and np.array_equal(array, value), key
        model_cache.clear_memory()
    assert len(list(tmp_path.glob("node-zoh-*.json"))) == 1
