"""The paper's claims, reproduced by the offline simulator (issue 2, §4)."""

from __future__ import annotations

import numpy as np
import pytest

from tcopc_ros.core.weights import distribution_weights, validate_q
from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import energy_tolerance, summarize


@pytest.fixture(scope="module")
def impulse_tcopc():
    return summarize(run(load_scenario("paper-impulse")))


def test_impulse_without_stabilizer_diverges():
    s = summarize(run(load_scenario("paper-impulse").with_overrides(controller="none")))
    assert s["diverged"]
    assert s["min_energy"] < -1.0
    assert s["hub_energy_max"] > 100 * s["injected_energy"]


def test_impulse_with_tcopc_is_passive_bounded_and_settles(impulse_tcopc):
    s = impulse_tcopc
    tol = energy_tolerance(s["injected_energy"])
    assert not s["diverged"]
    assert s["steps"] == s["steps_planned"] == 20000
    assert s["min_energy"] >= -tol
    assert s["hub_energy_max"] <= s["injected_energy"] + tol
    assert s["hub_speed_final"] <= 0.01 * s["hub_speed_peak"]
    assert s["settling_time"] is not None and s["settling_time"] < 1.0


@pytest.mark.parametrize("q", [[1.0, 1.0, 1.0], [1.0, 1e-4, 1.0], [1.0, 1e4, 1.0]])
def test_sine_dissipation_split_follows_q(q):
    s = summarize(run(load_scenario("paper-sine").with_overrides(q=q)))
    expected = distribution_weights(validate_q(q, 3))
    assert not s["diverged"]
    assert s["min_energy"] >= -energy_tolerance(s["injected_energy"])
    assert s["dissipated_total"] > 0
    np.testing.assert_allclose(s["dissipation_share"], expected, rtol=0, atol=1e-6)
    assert abs(sum(s["dissipation_share"]) - 1.0) < 1e-12


def test_sine_q_cases_match_the_paper_qualitatively():
    shares = {}
    for label, q in (("even", [1, 1, 1]), ("load2", [1, 1e-4, 1]), ("spare2", [1, 1e4, 1])):
        shares[label] = summarize(run(load_scenario("paper-sine").with_overrides(q=q)))[
            "dissipation_share"]
    assert max(shares["even"]) - min(shares["even"]) < 1e-9
    assert shares["load2"][1] > 0.999
    assert shares["spare2"][1] < 1e-4


@pytest.mark.parametrize("name", ["paper-impulse", "paper-sine"])
def test_explicit_solver_diverges_on_the_paper_scenarios(name):
    # The paper's rule applied to a measured (strictly proper) hub output: the
    # observer reports E >= 0 while the hub's real energy grows without bound.
    s = summarize(run(load_scenario(name).with_overrides(solver="explicit")))
    assert s["diverged"]
    assert s["min_energy"] > -1e-6          # the observer believes it is passive...
    assert s["hub_energy_max"] > 1e3 * max(1.0, s["injected_energy"])   # ...it is not


@pytest.mark.parametrize("name", ["paper-impulse", "paper-sine"])
def test_tdpa_exact_is_stable_but_ignores_q(name):
    s = summarize(run(load_scenario(name).with_overrides(controller="tdpa")))
    assert not s["diverged"]
    assert s["hub_energy_max"] <= s["injected_energy"] + energy_tolerance(s["injected_energy"])
    # Each link fixes its own deficit: the split is set by the nodes, not by a designer's Q.
    assert max(s["dissipation_share"]) - min(s["dissipation_share"]) > 0.1


def test_damping_bound_reports_the_deficit_instead_of_claiming_passivity():
    scenario = load_scenario("paper-impulse").with_overrides(duration=3.0)
    raw = dict(scenario.source)
    raw["controller"] = dict(raw["controller"], alpha_max=50.0)
    from tcopc_ros.scenario import parse_scenario

    bounded = parse_scenario(raw)
    result = run(bounded)
    s = summarize(result)
    assert np.all(result.alpha[np.isfinite(result.alpha)] <= 50.0 + 1e-12)
    assert not s["passive"]
    assert s["uncompensated_deficit"] > 0.0
    unbounded = summarize(run(scenario))
    assert unbounded["passive"] and unbounded["uncompensated_deficit"] < 1e-9
