"""The batch engine is the single-run engine, many runs at a time (issue 10 §1).

* the vectorized solver twins give the scalar solvers' bits on random inputs
  (every branch: no damping, the quadratic's roots, holding the hub, bounded
  deficits, the per-link TDPA solve, water-filling);
* :class:`HubBatch` gives :class:`HubCore`'s bits step by step, for every
  controller, solver, bound policy, DOF and Q shape, with lost samples;
* ``run_batch`` summaries equal ``summarize(run(scenario))`` to 1e-9 (relative)
  on randomized batches — every key, runs that diverge or brake at different
  steps, nodes of different model orders.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcopc_ros.core import damping as D
from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.core.weights import water_fill, water_fill_many
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.sim.batch import group_by_structure, run_batch, structure_key
from tcopc_ros.sim.batch_hub import HubBatch
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import summarize


def same_bits(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def signals(rng, size):
    """Random signals over many decades, with exact zeros and signs."""
    mag = 10.0 ** rng.uniform(-8, 4, size)
    return rng.choice([-1.0, 1.0, 0.0], size, p=[0.45, 0.45, 0.1]) * mag


# ------------------------------------------------------------------ solver twins
def test_exact_solver_twin_is_bit_identical():
    rng = np.random.default_rng(1)
    n = 20000
    e = np.where(rng.random(n) < 0.2, -np.abs(signals(rng, n)), np.abs(signals(rng, n)))
    e[:50] = 0.0
    p2 = np.abs(signals(rng, n))
    g = signals(rng, n)
    d = 10.0 ** rng.uniform(-4, 0, n)
    xi = np.where(rng.random(n) < 0.5, 0.0, 10.0 ** rng.uniform(-2, 2, n))
    c_max = np.where(rng.random(n) < 0.5, math.inf, 10.0 ** rng.uniform(-2, 6, n))
    many = D.solve_exact_total_damping_many(e, p2, g, d, xi, c_max)
    one = [D.solve_exact_total_damping(*args) for args in zip(e, p2, g, d, xi, c_max)]
    assert same_bits(many, one)
    kinds = {"zero": np.sum(many == 0.0), "held": np.sum(np.isinf(many)),
             "capped": np.sum(many == c_max), "carried": np.sum(e < 0.0)}
    assert all(count > 50 for count in kinds.values()), kinds


def test_link_solver_twin_is_bit_identical():
    rng = np.random.default_rng(2)
    for m in (1, 3, 5):
        n = 4000
        e = np.abs(signals(rng, (m, n))) * rng.choice([1.0, -1e-3], (m, n), p=[0.9, 0.1])
        g = signals(rng, (m, n))
        p2 = np.abs(signals(rng, n))
        d = 10.0 ** rng.uniform(-4, -1, n)
        bounds = np.where(rng.random((m, n)) < 0.5, math.inf, 10.0 ** rng.uniform(-1, 5, (m, n)))
        alphas, c = D.solve_link_damping_exact_many(e, g, p2, d, bounds)
        for j in range(n):
            a1, c1 = D.solve_link_damping_exact(e[:, j].tolist(), g[:, j].tolist(), float(p2[j]),
                                                float(d[j]), bounds[:, j].tolist())
            assert same_bits(alphas[:, j], a1) and same_bits(c[j], c1), j
        assert np.sum(np.isinf(c)) > 20 and np.sum((c > 0) & np.isfinite(c)) > 200


def test_explicit_and_water_fill_twins_are_bit_identical():
    rng = np.random.default_rng(3)
    e, y2 = signals(rng, 5000), np.abs(signals(rng, 5000))
    assert same_bits(D.solve_explicit_total_damping_many(e, y2),
                     [D.solve_explicit_total_damping(a, b) for a, b in zip(e, y2)])
    m, n = 5, 3000
    w = 10.0 ** rng.uniform(-3, 3, (m, n))
    w /= w.sum(axis=0)
    bounds = np.where(rng.random((m, n)) < 0.2, math.inf, 10.0 ** rng.uniform(-2, 2, (m, n)))
    total = np.where(np.isinf(bounds).any(axis=0), 50.0, bounds.sum(axis=0)) * rng.random(n)
    many = water_fill_many(total, w, bounds)
    for j in range(n):
        assert same_bits(many[:, j], water_fill(float(total[j]), w[:, j].tolist(),
                                                bounds[:, j].tolist())), j


# ------------------------------------------------------------ the hub, step by step
CASES = [
    ("tcopc", "exact", "carry", "diag", 1), ("tcopc", "exact", "carry", "full", 2),
    ("tcopc", "exact", "redistribute", "diag", 1), ("tcopc", "exact", "redistribute", "full", 1),
    ("tcopc", "explicit", "carry", "diag", 1), ("tcopc", "explicit", "redistribute", "diag", 2),
    ("tdpa", "exact", "carry", "diag", 1), ("tdpa", "exact", "carry", "diag", 2),
    ("tdpa", "explicit", "carry", "diag", 1), ("none", "exact", "carry", "diag", 1),
    ("none", "explicit", "carry", "diag", 2),
]


@pytest.mark.parametrize("kind, solver, policy, q_shape, dof", CASES)
def test_hub_batch_is_hub_core_bit_for_bit(kind, solver, policy, q_shape, dof):
    rng = np.random.default_rng(abs(hash((kind, solver, policy, q_shape, dof))) % 2**32)
    k, m = 12, 3
    hubs, configs = [], []
    for r in range(k):
        model = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                         float(rng.choice([0.0, 1.0, 30.0])))
        if q_shape == "full":
            q = [[2.0, 0.4, 0.0], [0.4, 1.0, 0.1], [0.0, 0.1, 1.5]]
        else:
            q = (10.0 ** rng.uniform(-3, 3, m)).tolist()
        bounds = None if r % 3 == 0 else [float(b) if r % 3 == 1 or i else math.inf
                                           for i, b in enumerate(10.0 ** rng.uniform(-1, 3, m))]
        hubs.append(ImplicitEulerHub(model, 1e-3))
        configs.append(ControllerConfig.build(kind, solver, q, m, model.damping * rng.random(),
                                              bounds, policy))
    cores = [HubCore(h, c, dof) for h, c in zip(hubs, configs)]
    batch = HubBatch(hubs, configs, dof)
    for n in range(400):
        f_op = signals(rng, (k, dof)) if n % 5 == 0 else np.zeros((k, dof))
        rows = -rng.uniform(0, 60, (k, m, 1)) * batch.v[:, None, :] + signals(rng, (k, m, dof))
        rows[rng.random((k, m)) < 0.05] = math.nan
        y, gain, direction, alpha, braked = batch.step(f_op, rows)
        for r, core in enumerate(cores):
            ry, _, rgain, rdir, ralpha, energy, _, rbraked = core.step_raw(f_op[r].tolist(),
                                                                          rows[r].tolist())
            ok = (same_bits(y[r], ry) and same_bits(gain[r], rgain)
                  and same_bits(direction[r], rdir) and same_bits(alpha[r], ralpha)
                  and bool(braked[r]) == rbraked and same_bits(batch.energy[r], energy)
                  and same_bits(batch.x[r], core._x) and same_bits(batch.v[r], core._v)
                  and same_bits(batch.dissipated[r], core._dissipated)
                  and same_bits(batch.operator_work[r], core.operator_work))
            assert ok, (n, r)


# --------------------------------------------------------------- whole runs
def close(a, b, tol=1e-9) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k], tol) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b or abs(a - b) <= tol * max(abs(a), abs(b))
    return a == b


def random_network(rng, base: str, duration: float, **controller):
    raw = dict(load_scenario(base).source, duration=duration)
    raw["controller"] = dict(raw.get("controller", {}), **controller)
    nodes = []
    for node in raw["nodes"]:
        shape = rng.integers(3) if controller.get("mixed") else 0
        impedance = [f"{rng.uniform(-20, 20):.6g}*s + {rng.uniform(-10, 10):.6g} + "
                     f"{rng.uniform(-900, 900):.6g}/s",
                     f"{rng.uniform(1, 20):.6g} + {rng.uniform(-900, 900):.6g}/s",
                     f"{rng.uniform(-40, 40):.6g}"][shape]
        nodes.append(dict(node, impedance=impedance, follower_bandwidth=float(
            rng.choice([30.0, 100.0])), delay={"type": "sinusoid", "a": float(
                rng.uniform(0.01, 0.3)), "split": float(rng.uniform(0.2, 0.8))}))
    raw["nodes"] = nodes
    raw["controller"].pop("mixed", None)
    return parse_scenario(raw)


BATCHES = [
    ("paper-impulse", dict(kind="tcopc")),
    ("paper-sine", dict(kind="tcopc", alpha_max=[40.0, 400.0, 4000.0])),
    ("paper-sine", dict(kind="tcopc", alpha_max=[40.0, 400.0, 4000.0],
                        bound_policy="redistribute", mixed=True)),
    ("paper-sine", dict(kind="tcopc", solver="explicit")),
    ("paper-impulse", dict(kind="tdpa")),
    ("paper-sine", dict(kind="tdpa", solver="explicit")),
    ("paper-sine", dict(kind="none")),
]


@pytest.mark.parametrize("base, controller", BATCHES)
def test_batch_summaries_equal_single_runs(base, controller):
    rng = np.random.default_rng(len(str(controller)) * 7 + len(base))
    scenarios = [random_network(rng, base, 0.8, **controller) for _ in range(5)]
    batch = run_batch(scenarios, max_batch=4)   # two sub-batches
    for sc, summary in zip(scenarios, batch):
        single = summarize(run(sc))
        assert close(single, summary), [k for k in single if not close(single[k], summary[k])]


def test_one_batch_holds_diverging_braking_and_mixed_runs():
    rng = np.random.default_rng(17)
    scenarios = [random_network(rng, "paper-sine", 1.0, kind=kind) for kind in
                 ("none", "tcopc", "none", "tcopc", "tdpa", "none")]
    progress = []
    batch = run_batch(scenarios, progress=lambda done, total: progress.append((done, total)))
    singles = [summarize(run(sc)) for sc in scenarios]
    assert all(close(a, b) for a, b in zip(singles, batch))
    steps = {s["steps"] for s in singles if s["diverged"]}
    assert len(steps) >= 2                                   # diverged at different steps
    assert any(s["braked_steps"] for s in singles)
    assert progress[-1] == (6 * scenarios[0].steps,) * 2
    assert all(b[0] <= b[1] for b in progress)


def test_structures_must_match():
    a = load_scenario("paper-impulse").with_overrides(duration=0.1)
    b = a.with_overrides(dt=0.002)
    with pytest.raises(ConfigError) as info:
        run_batch([a, b])
    assert info.value.field == "scenarios" and "\n" not in str(info.value)
    assert group_by_structure([a, b, a]) == [[0, 2], [1]]
    assert structure_key(a) == (3, 1, 0.001, 100)
    assert run_batch([]) == []
