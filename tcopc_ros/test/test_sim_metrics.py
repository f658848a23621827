"""The study metrics (issue 10 §3): definitions on hand-made arrays, and cross-checks.

* each function against a direct computation of its docs/cli.md definition;
* the edge cases: no force (distortion 0 or undefined), a held hub (finite holding
  force), an empty run;
* in a run: the per-node energy flow is the core's own per-link energy (tdpa keeps
  it), no controller means no distortion, ``braked_fraction = braked_steps/steps``,
  and every new key is in ``summary.json`` with a null-with-reason for what a
  recording cannot supply.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcopc_ros.core.hub import ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim import metrics
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import summarize

NEW_KEYS = ("bound_policy", "braked_fraction", "force_distortion", "sync_error_rms",
            "sync_error_worst", "sync_error_worst_node", "transparency_error_rms",
            "transparency_error_relative", "node_energy_final", "node_energy_min",
            "node_power_peak", "metrics_unavailable")


def rms(v: np.ndarray) -> float:
    """√(mean over steps of |v|²), |·| the norm over the last axis (the docs' definition)."""
    return math.sqrt(float(np.mean(np.sum(v * v, axis=-1))))


def test_definitions_on_arrays():
    rng = np.random.default_rng(0)
    n, m, dof = 50, 3, 2
    received = rng.normal(size=(n, m, dof))
    modified = received + rng.normal(size=(n, m, dof)) * np.array([0.1, 1.0, 0.0])[None, :, None]
    distortion = metrics.force_distortion(received, modified)
    for i in range(m):
        assert distortion[i] == pytest.approx(rms(modified[:, i] - received[:, i])
                                              / rms(received[:, i]), rel=1e-12)
    assert distortion[2] == 0.0
    hub = rng.normal(size=(n, dof))
    followers = rng.normal(size=(n, m, dof))
    sync = metrics.sync_error(hub, followers)
    assert sync[1] == pytest.approx(rms(hub - followers[:, 1]), rel=1e-12)
    sent = rng.normal(size=(n, m, dof))
    err, rel = metrics.transparency_error(modified, sent)
    assert err == pytest.approx(rms(modified.sum(axis=1) - sent.sum(axis=1)), rel=1e-12)
    assert rel == pytest.approx(err / rms(sent.sum(axis=1)), rel=1e-12)
    y = rng.normal(size=(n, dof))
    power = metrics.node_power(modified, y)
    assert power[7, 2] == pytest.approx(float(modified[7, 2] @ y[7]), rel=1e-12)
    energy = metrics.node_energy(power, 0.01)
    assert energy[-1, 0] == pytest.approx(0.01 * power[:, 0].sum(), rel=1e-12)
    final, low, peak = metrics.energy_flow_stats(power, 0.01)
    np.testing.assert_array_equal(final, energy[-1])
    np.testing.assert_array_equal(low, energy.min(axis=0))
    np.testing.assert_array_equal(peak, np.abs(power).max(axis=0))


def test_edge_cases():
    zero = np.zeros((10, 2, 1))
    pushed = zero.copy()
    pushed[:, 1] = 1.0
    # no force at all: no distortion; no force but a controller force: undefined
    np.testing.assert_array_equal(metrics.force_distortion(zero, pushed), [0.0, math.nan])
    assert metrics.braked_fraction(0, 0) == 0.0 and metrics.braked_fraction(3, 12) == 0.25
    err, rel = metrics.transparency_error(zero, zero)
    assert err == 0.0 and rel == 0.0
    err, rel = metrics.transparency_error(pushed, zero)
    assert err == 1.0 and math.isnan(rel)
    final, low, peak = metrics.energy_flow_stats(np.zeros((0, 2)), 0.001)
    assert final.tolist() == low.tolist() == peak.tolist() == [0.0, 0.0]


def test_row_dot_sums_left_to_right():
    a = np.array([[1e16, 1.0, -1e16]])
    assert metrics.row_dot(a, np.ones_like(a))[0] == (1e16 + 1.0) - 1e16   # 0.0, not 1.0


@pytest.fixture(scope="module")
def short_runs():
    out = {}
    for kind in ("tcopc", "tdpa", "none"):
        sc = load_scenario("paper-impulse").with_overrides(controller=kind, duration=1.0)
        out[kind] = (sc, run(sc))
    return out


def test_node_energy_is_the_cores_link_energy(short_runs):
    """E_i = Σ ΔT u'_iᵀy is what tdpa's per-link observers book: replay the hub."""
    sc, result = short_runs["tdpa"]
    core = HubCore(ImplicitEulerHub(sc.hub, sc.dt), sc.controller, sc.dof)
    for n in range(result.steps):
        core.step(result.operator_force[n], result.forces_received[n])
    summary = summarize(result)
    scale = max(1.0, float(np.max(np.abs(summary["node_power_peak"]))) * sc.duration)
    np.testing.assert_allclose(summary["node_energy_final"], core.link_energy, rtol=0,
                               atol=1e-9 * scale)


def test_summary_keys_and_values(short_runs):
    for kind, (sc, result) in short_runs.items():
        s = summarize(result)
        assert all(key in s for key in NEW_KEYS), kind
        assert s["metrics_unavailable"] == {}
        assert s["braked_fraction"] == s["braked_steps"] / s["steps"]
        assert len(s["force_distortion"]) == len(s["sync_error_rms"]) == 3
        assert s["sync_error_worst"] == max(s["sync_error_rms"])
        assert s["sync_error_worst_node"] == sc.node_names[int(np.argmax(s["sync_error_rms"]))]
        if kind == "none":
            assert s["force_distortion"] == [0.0, 0.0, 0.0]
        else:
            assert all(d > 0 for d in s["force_distortion"])


def test_a_recording_has_no_follower_positions(short_runs, tmp_path):
    """What a network recording cannot supply is null, with the reason."""
    from dataclasses import replace

    from tcopc_ros.analysis.runsummary import SYNC_UNAVAILABLE
    from tcopc_ros.sim.summary import SYNC_KEYS, write_json

    _sc, result = short_runs["tcopc"]
    nan = np.full_like(result.follower_position, np.nan)
    recorded = replace(result, follower_position=nan, follower_velocity=nan, forces_sent=None,
                       unavailable={key: SYNC_UNAVAILABLE for key in SYNC_KEYS})
    s = summarize(recorded)
    assert all(s[key] is None for key in SYNC_KEYS)
    assert s["transparency_error_rms"] is None
    assert s["metrics_unavailable"]["sync_error_rms"] == SYNC_UNAVAILABLE
    assert "transparency_error_rms" in s["metrics_unavailable"]
    assert s["force_distortion"] == summarize(result)["force_distortion"]
    write_json(tmp_path / "summary.json", s)  # strict JSON: null, never NaN
