"""Q validation, distribution weights and the weighted pseudo-inverse (tcopc_ros.core.weights)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.weights import distribution_weights, validate_q, weighted_pseudo_inverse
from tcopc_ros.errors import ConfigError

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 200
PROPS = settings(max_examples=EXAMPLES, deadline=None)


# -------------------------------------------------------------------- validate_q
@pytest.mark.parametrize("q, size, why", [
    ([1.0, 1.0], 3, "diagonal entries"),
    ([1.0, 1.0, 1.0, 1.0], 3, "diagonal entries"),
    ([[1.0, 0.0], [0.0, 1.0]], 3, "3x3"),
    ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 3, "3x3"),
    (np.ones((3, 3, 1)), 3, "3x3"),
    ([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 3, "symmetric"),
    ([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 3, "positive-definite"),
    ([1.0, -1.0, 1.0], 3, "positive-definite"),
    ([1.0, 0.0, 1.0], 3, "positive-definite"),
    ([1.0, math.nan, 1.0], 3, "finite"),
    ([1.0, math.inf, 1.0], 3, "finite"),
    ([[1.0, math.nan], [math.nan, 1.0]], 2, "finite"),
    ("1,2,3", 3, "3 numbers"),
    ([[1.0, 2.0], [3.0]], 2, "2 numbers"),
    ([1.0, 1e-15], 2, "well-conditioned"),
])
def test_validate_q_rejects(q, size, why):
    with pytest.raises(ConfigError) as info:
        validate_q(q, size, field="controller.q")
    assert info.value.field == "controller.q"
    assert str(info.value).startswith("controller.q: ")
    assert why in str(info.value)


def test_validate_q_default_field_name():
    with pytest.raises(ConfigError, match=r"^q: "):
        validate_q([1.0, 1.0], 3)


def test_validate_q_accepts_diagonal_and_full():
    np.testing.assert_array_equal(validate_q([1.0, 1e-4, 1.0], 3), np.diag([1.0, 1e-4, 1.0]))
    full = [[2.0, 0.5], [0.5, 1.0]]
    np.testing.assert_array_equal(validate_q(full, 2), np.array(full))
    assert validate_q(np.eye(4), 4).shape == (4, 4)


# ---------------------------------------------------------- distribution weights
@pytest.mark.parametrize("q, node2", [
    ([1.0, 1.0, 1.0], 1.0 / 3.0),
    ([1.0, 1e-4, 1.0], 1e4 / (1e4 + 2.0)),   # ≈ 0.9998
    ([1.0, 1e4, 1.0], 1e-4 / (2.0 + 1e-4)),  # ≈ 5e-5
])
def test_paper_weights(q, node2):
    w = distribution_weights(validate_q(q, 3))
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert w[1] == pytest.approx(node2, rel=1e-12)
    assert w[0] == pytest.approx(w[2], rel=1e-15)


def test_paper_weights_rounded_values():
    assert distribution_weights(np.eye(3)) == pytest.approx([1 / 3] * 3, abs=1e-15)
    assert distribution_weights(np.diag([1.0, 1e-4, 1.0]))[1] == pytest.approx(0.9998, abs=1e-4)
    assert distribution_weights(np.diag([1.0, 1e4, 1.0]))[1] == pytest.approx(5e-5, rel=1e-3)


def test_full_q_with_negative_weights_is_refused():
    q = validate_q([[1.0, 0.95], [0.95, 0.92]], 2)  # SPD, but Q⁻¹1 has a negative entry
    with pytest.raises(ConfigError) as info:
        distribution_weights(q)
    assert info.value.field == "q"
    with pytest.raises(ConfigError, match="^q: "):
        ControllerConfig.build("tcopc", "exact", [[1.0, 0.95], [0.95, 0.92]], 2, 0.0)


def spd_matrices(m: int):
    """Random diagonal-dominant SPD matrices with diagonal 1e-4 … 1e4 (positive Q⁻¹1)."""
    return st.lists(st.floats(-4.0, 4.0), min_size=m, max_size=m).map(
        lambda ex: np.diag(10.0 ** np.asarray(ex)))


@PROPS
@given(data=st.data(), m=st.integers(1, 6), y2=st.floats(1e-12, 1e12))
def test_pseudo_inverse_of_broadcast_s_is_weights_over_y2(data, m, y2):
    q = data.draw(spd_matrices(m))
    w = distribution_weights(q)
    s = np.full(m, y2)
    pinv = weighted_pseudo_inverse(s, q)
    np.testing.assert_allclose(pinv, w / y2, rtol=1e-12, atol=0.0)
    # S†ᵀS = 1: the total damping is dissipated exactly.
    assert float(pinv @ s) == pytest.approx(1.0, rel=1e-12)
    # Diagonal Q: share of node i is (1/Q_ii)/Σ(1/Q_jj).
    inv = 1.0 / np.diag(q)
    np.testing.assert_allclose(w, inv / inv.sum(), rtol=1e-12)


def test_pseudo_inverse_full_q_broadcast():
    q = validate_q([[2.0, 0.3, 0.1], [0.3, 1.0, 0.2], [0.1, 0.2, 3.0]], 3)
    y2 = 0.37
    pinv = weighted_pseudo_inverse(np.full(3, y2), q)
    np.testing.assert_allclose(pinv, distribution_weights(q) / y2, rtol=1e-12)


def test_pseudo_inverse_minimises_weighted_norm():
    # A = S†r minimises ½AᵀQA subject to AᵀS = r: compare with a perturbed feasible A.
    q = validate_q([[2.0, 0.3, 0.1], [0.3, 1.0, 0.2], [0.1, 0.2, 3.0]], 3)
    s = np.array([0.5, 1.5, 2.0])  # non-broadcast S (per-link flows)
    a = weighted_pseudo_inverse(s, q) * 4.0
    assert float(a @ s) == pytest.approx(4.0, rel=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(20):
        z = rng.normal(size=3)
        z -= s * (z @ s) / (s @ s)  # keep AᵀS = 4
        b = a + 0.1 * z
        assert float(b @ q @ b) > float(a @ q @ a)


def test_pseudo_inverse_without_flow_is_zero():
    q = np.diag([1.0, 2.0])
    np.testing.assert_array_equal(weighted_pseudo_inverse(np.zeros(2), q), np.zeros(2))


# ---------------------------------------------------------------- configuration
def test_controller_config_validation():
    cfg = ControllerConfig.build("tcopc", "exact", [1.0, 1e-4, 1.0], 3, 15.0)
    assert cfg.n_nodes == 3
    assert cfg.total_damping_max == math.inf
    cfg = ControllerConfig.build("tcopc", "exact", [1.0, 1.0], 2, 15.0, alpha_max=[2.0, 1.0])
    assert cfg.total_damping_max == pytest.approx(2.0)  # the second link binds: 1/(1/2)
    for kwargs, field in [(dict(kind="pid"), "controller"), (dict(solver="rk4"), "solver"),
                          (dict(xi=-1.0), "hub.xi"), (dict(xi=math.nan), "hub.xi"),
                          (dict(alpha_max=[1.0, 0.0]), "alpha_max"),
                          (dict(alpha_max=[1.0, 2.0, 3.0]), "alpha_max"),
                          (dict(alpha_max="big"), "alpha_max"),
                          (dict(q=[1.0]), "q")]:
        args = dict(kind="tcopc", solver="exact", q=[1.0, 1.0], n_nodes=2, xi=1.0)
        args.update(kwargs)
        with pytest.raises(ConfigError) as info:
            ControllerConfig.build(**args)
        assert info.value.field == field, kwargs
