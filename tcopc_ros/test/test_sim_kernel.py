"""The compiled kernel is the reference engine, compiled (issues 15 and 24).

* the kernel's hub is :meth:`HubCore.step_raw`'s, bit for bit, step by step on random signal
  sequences, for every controller, solver, bound policy, DOF and Q shape, with lost
  samples and bad operator forces (one step, :mod:`tcopc_ros.core.step`, in both);
* the step run as plain Python gives the compiled step's bits;
* the compiled damping solves are core's own functions: the same bits as in Python;
* whole-run summaries of the kernel equal the reference engine's to 1e-9 (relative) on
  randomized scenarios: every controller and bound policy, several DOF, delay traces,
  runs that diverge or brake;
* the kernel's accumulated statistics equal the ones computed from its trajectories;
* the release schedules are the delay line's;
* the kernel's disk cache is keyed by its source.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from tcopc_ros.core import damping as D
from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.delay import DelayLine, SinusoidDelay, TraceDelay
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore
from tcopc_ros.core.sensing import VelocitySensing
from tcopc_ros.core.step import hub_params, hub_step, new_state, new_work
from tcopc_ros.core.step.records import KIND_NONE, KINDS
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.sim import kernel
from tcopc_ros.sim.kernel import cache
from tcopc_ros.sim.kernel.prepare import hub_sequence
from tcopc_ros.sim.kernel.prepare import prepare_inputs as prepare
from tcopc_ros.sim.kernel.schedule import release_schedule
from tcopc_ros.sim.simulator import simulate
from tcopc_ros.sim.summary import stats_from_result, summarize, summary_from_stats


def signals(rng, size):
    """Random signals over many decades, with exact zeros and signs."""
    mag = 10.0 ** rng.uniform(-8, 4, size)
    return rng.choice([-1.0, 1.0, 0.0], size, p=[0.45, 0.45, 0.1]) * mag


def near(a, b, tol=1e-12) -> bool:
    """Equal to ``tol`` of the larger magnitude (NaN equals NaN, inf equals inf)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return False
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    finite = np.isfinite(a) & np.isfinite(b)
    scale = np.maximum(np.abs(a), np.abs(b))
    with np.errstate(invalid="ignore"):      # inf - inf where both are infinite
        return bool(np.all(same | (finite & (np.abs(a - b) <= tol * scale))))


# ------------------------------------------------------------ the hub, step by step
CASES = [
    ("tcopc", "exact", "carry", "diag", 1), ("tcopc", "exact", "carry", "full", 2),
    ("tcopc", "exact", "redistribute", "diag", 1), ("tcopc", "exact", "redistribute", "full", 1),
    ("tcopc", "exact", "redistribute", "full", 2),
    ("tcopc", "explicit", "carry", "diag", 1), ("tcopc", "explicit", "redistribute", "diag", 2),
    ("tdpa", "exact", "carry", "diag", 1), ("tdpa", "exact", "carry", "diag", 2),
    ("tdpa", "explicit", "carry", "diag", 1), ("none", "exact", "carry", "diag", 1),
    ("none", "explicit", "carry", "diag", 2),
    ("tdpa-share", "exact", "carry", "diag", 1), ("tdpa-share", "explicit", "carry", "diag", 2),
    ("tdpn", "exact", "carry", "diag", 1), ("tdpn", "exact", "carry", "diag", 2),
    ("tdpn", "explicit", "carry", "diag", 1), ("wave", "exact", "carry", "diag", 1),
    ("wave", "exact", "carry", "diag", 2), ("wave", "explicit", "carry", "diag", 1),
    ("tcopc-force", "exact", "carry", "diag", 1), ("tcopc-force", "exact", "carry", "full", 2),
    ("tdpa-force", "exact", "carry", "diag", 1), ("tdpa-force", "exact", "carry", "diag", 2),
    ("tdpn-force", "exact", "carry", "diag", 1), ("none-force", "exact", "carry", "diag", 1),
    ("tcopc-reserve", "exact", "carry", "diag", 1), ("tcopc-reserve", "exact", "carry", "full", 2),
    ("tcopc-reserve", "exact", "redistribute", "diag", 1),
    ("tcopc-reserve-force", "exact", "carry", "diag", 1),
    # hub.model_error: the simulated hub is not the model the controller solves with
    ("tcopc-device", "exact", "carry", "diag", 1), ("tcopc-device", "exact", "carry", "full", 2),
    ("tcopc-device", "explicit", "carry", "diag", 1),
    ("tdpa-device", "exact", "carry", "diag", 2), ("tdpn-device", "exact", "carry", "diag", 1),
    ("wave-device", "exact", "carry", "diag", 1), ("none-device", "exact", "carry", "diag", 1),
    # hub.model_error_bound: tcopc's robust solve, with and without a model error
    ("tcopc-robust", "exact", "carry", "diag", 1),
    ("tcopc-robust-device", "exact", "carry", "diag", 1),
    ("tcopc-robust-device", "exact", "carry", "full", 2),
    ("tcopc-robust-force-device", "exact", "carry", "diag", 1),
    ("tcopc-robust-reserve-device", "exact", "carry", "diag", 1),
    # hub.velocity_noise / velocity_resolution: the controller sees a measured velocity
    ("tcopc-sensed", "exact", "carry", "diag", 1),
    ("tcopc-sensed", "explicit", "carry", "diag", 2),
    ("tcopc-robust-sensed-device", "exact", "carry", "diag", 1),
    ("tdpa-sensed", "exact", "carry", "diag", 1),
    ("tdpn-sensed-device", "exact", "carry", "diag", 2),
    ("none-sensed", "exact", "carry", "diag", 1),
    # controller.tank_capacity: the observers' energy kept in a tank
    ("tcopc-tank", "exact", "carry", "diag", 1), ("tcopc-tank", "exact", "carry", "full", 2),
    ("tcopc-tank", "explicit", "carry", "diag", 1),
    ("tcopc-reserve-tank", "exact", "redistribute", "diag", 1),
    ("tcopc-tank-device", "exact", "carry", "diag", 1),
    ("tdpa-tank", "exact", "carry", "diag", 1), ("tdpa-tank", "explicit", "carry", "diag", 2),
    # hub.force_max: the device renders at most a force
    ("tcopc-saturated", "exact", "carry", "diag", 1),
    ("tcopc-saturated", "exact", "carry", "full", 2),
    ("tcopc-saturated", "explicit", "carry", "diag", 1),
    ("tcopc-robust-saturated-device", "exact", "carry", "diag", 1),
    ("tdpa-saturated", "exact", "carry", "diag", 2),
    ("tdpn-saturated", "exact", "carry", "diag", 1),
    ("wave-saturated", "exact", "carry", "diag", 1),
    ("none-saturated", "exact", "carry", "diag", 1),
]


def config_of(kind: str, solver: str, q, m: int, xi: float, bounds, policy: str, rng):
    """A ControllerConfig for a CASES kind (``tdpa-share``: tdpa with the hub index shared)."""
    extra = {}
    kind = kind.removesuffix("-device").removesuffix("-sensed").removesuffix("-saturated")
    tank = None
    if kind.endswith("-tank"):      # a tank of 1 mJ .. 1 J (at least the reserve)
        kind = kind[:-len("-tank")]
        tank = float(10 ** rng.uniform(-3, 0))
    if kind.endswith("-force"):     # damping force limits, one link unlimited
        kind = kind[:-len("-force")]
        limits = 10.0 ** rng.uniform(-1, 2, m)
        limits[rng.integers(m)] = math.inf
        extra = {"force_max": limits.tolist()}
    if kind.endswith("-reserve"):   # an energy reserve (J) and its rebuild power (W)
        kind = kind[:-len("-reserve")]
        extra.update(energy_reserve=float(10 ** rng.uniform(-3, 0)),
                     reserve_power=float(10 ** rng.uniform(-2, 1)))
    if kind.endswith("-robust"):    # the robust solve for a 30 % error box
        kind = kind[:-len("-robust")]
        extra["model_error_bound"] = 0.3
    if kind == "tdpa-share":
        kind, extra = "tdpa", {"hub_index": "share"}
    elif kind == "wave":
        # explicit: b on the measured velocity is unstable once d·Σb > 2 (docs/method.md §6)
        top = 3.0 if solver == "exact" else 1.0
        extra = {"wave_impedance": (10.0 ** rng.uniform(0, top, m)).tolist()}
    if tank is not None:
        extra["tank_capacity"] = max(tank, 2.0 * extra.get("energy_reserve", 0.0))
    return ControllerConfig.build(kind, solver, q, m, xi, bounds, policy, **extra)


def case_hub(kind, solver, policy, q_shape, dof, rng, trial, steps):
    """A random hub of a CASES kind: ``(core, params, f_op (N, dof), rows (N, M, width))``."""
    m = 3
    model = HubModel(float(10 ** rng.uniform(-1, 0.5)), float(10 ** rng.uniform(0, 1.5)),
                     float(rng.choice([0.0, 1.0, 30.0])))
    if q_shape == "full":
        q = [[2.0, 0.4, 0.0], [0.4, 1.0, 0.1], [0.0, 0.1, 1.5]]
    else:
        q = (10.0 ** rng.uniform(-3, 3, m)).tolist()
    bounds = None if trial % 3 == 0 else [
        float(b) if trial % 3 == 1 or i else math.inf
        for i, b in enumerate(10.0 ** rng.uniform(-1, 3, m))]
    hub = ImplicitEulerHub(model, 1e-3)
    config = config_of(kind, solver, q, m, model.damping * rng.random(), bounds, policy, rng)
    device = device_xi = None
    if kind.endswith("-device"):    # the device: each parameter off by up to ±50 %
        errors = rng.uniform(-0.5, 0.5, 3)
        device = ImplicitEulerHub(HubModel(model.mass * (1 + errors[0]),
                                           model.damping * (1 + errors[1]),
                                           model.stiffness * (1 + errors[2])), hub.dt)
        device_xi = device.model.damping
    sensing = None
    if "-sensed" in kind:       # noise of ~1 % of the signals' scale, a coarse resolution
        sensing = VelocitySensing(rng.normal(0.0, 0.05, (steps, dof)),
                                  float(rng.choice([0.0, 0.01])))
    render_max = float(10 ** rng.uniform(0, 2)) if "-saturated" in kind else math.inf
    core = HubCore(hub, config, dof, device=device, device_xi=device_xi, sensing=sensing,
                   device_force_max=render_max)
    params = hub_params(hub, config, dof, device, device_xi, sensing, render_max)
    f_op = np.where(np.arange(steps) % 5 == 0, signals(rng, steps), 0.0)
    f_op[rng.random(steps) < 0.01] = math.inf                    # rejected operator force
    rows = signals(rng, (steps, m, core.message_width))
    if config.ported:   # the energy elements: cumulative, as a sender makes them
        rows[:, :, dof] = np.cumsum(np.abs(rows[:, :, dof]) * 1e-3, axis=0)
    rows[rng.random((steps, m)) < 0.05] = math.nan               # lost samples
    return core, params, np.repeat(f_op[:, None], dof, axis=1), rows


def same(a, b) -> bool:
    """The same bits (NaN equals NaN)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@pytest.mark.parametrize("kind, solver, policy, q_shape, dof", CASES)
def test_kernel_hub_is_hub_core(kind, solver, policy, q_shape, dof):
    """The kernel's loop and HubCore drive one hub step: the same bits at every step."""
    rng = np.random.default_rng(zlib.crc32(f"{kind}-{solver}-{policy}-{q_shape}-{dof}".encode()))
    steps = 600
    # the hub-realism cases (device, robust, sensed) are variations of checked ones: 2 trials
    trials = 2 if any(tag in kind for tag in ("-device", "-robust", "-sensed", "-tank",
                                               "-saturated")) else 4
    vented, saturated, misses = 0.0, 0, 0
    for trial in range(trials):
        core, params, f_op, rows = case_hub(kind, solver, policy, q_shape, dof, rng, trial,
                                            steps)
        run = hub_sequence(params, f_op, rows)
        traj, totals = run.trajectories, run.totals
        assert run.steps == steps
        out = {name: [] for name in ("output", "forces_received", "forces_modified", "alpha",
                                     "energy", "energy_uncontrolled", "braked", "hub_energy",
                                     "hub_position", "true_energy")}
        true_min = math.inf
        for n in range(steps):
            y, got, gain, direction, alpha, e, e_unc, held = core.step_raw(
                f_op[n].tolist(), rows[n].tolist())
            true_min = min(true_min, core.true_energy)
            for name, value in (("output", y), ("forces_received", got),
                                ("forces_modified", np.asarray(got) + np.outer(gain, direction)),
                                ("alpha", alpha), ("energy", e), ("energy_uncontrolled", e_unc),
                                ("braked", held), ("hub_energy", core.hub_energy()),
                                ("hub_position", core.position),
                                ("true_energy", core.true_energy)):
                out[name].append(value)
        for name, values in out.items():
            assert same(getattr(traj, name), values), (trial, name)
        assert same(totals.final_energy, [core.energy])
        assert same(totals.true_min_energy, [true_min])
        if params.noise.shape[0] == 0 and params.tank == math.inf and not params.device_apart:
            assert true_min == totals.min_energy[0]     # the observer counts the rendered force
        hub = run.hub_state
        assert (int(hub.rejected_forces[0]), int(hub.rejected_operator[0])) == (
            core.rejected_forces, core.rejected_operator)
        assert int(hub.saturated_steps[0]) == core.saturated_steps
        assert same(hub.tank_vented, [core.tank_vented])
        assert core.rejected_forces > 0
        vented += core.tank_vented
        saturated += core.saturated_steps
        misses += core.robust_misses
    assert ("-tank" in kind) == (vented > 0.0)      # a tank case exercises the tank
    assert ("-saturated" in kind) == (saturated > 0)
    assert ("-robust" in kind) == (misses > 0)      # and a robust one the robust hold


@pytest.mark.parametrize("kind, solver, policy, q_shape, dof", CASES[::4])
def test_plain_python_step_is_the_compiled_step(kind, solver, policy, q_shape, dof):
    """The step's source run as plain Python (on the named tuples) gives the compiled bits."""
    rng = np.random.default_rng(zlib.crc32(f"python-{kind}-{solver}-{q_shape}-{dof}".encode()))
    core, params, f_op, rows = case_hub(kind, solver, policy, q_shape, dof, rng, 1, 120)
    state, work = new_state(params), new_work(params)
    for n in range(rows.shape[0]):
        core.step_arrays(f_op[n], rows[n])
        hub_step(params, state, work, f_op[n], rows[n])
        for compiled, python in ((core.state, state), (core.work, work)):
            for name, a, b in zip(compiled._fields, compiled, python):
                assert same(a, b), (n, name)


def test_kernel_kinds_cover_the_controllers():
    from tcopc_ros.core.controller import CONTROLLERS

    sc = load_scenario("paper-impulse").with_overrides(duration=0.01, controller="none")
    assert prepare(sc).hub.kind == KIND_NONE
    assert set(CONTROLLERS) == set(KINDS), "a new controller kind goes in core/step"


def test_compiled_solves_are_cores_functions_bit_for_bit():
    """register_jitable compiles core's source: the same bits as its Python run."""
    from numba import njit

    @njit
    def exact_many(e, p2, g, d, xi, c_max):
        out = np.empty(e.shape[0])
        for k in range(e.shape[0]):
            out[k] = D.solve_exact_total_damping(e[k], p2[k], g[k], d[k], xi[k], c_max[k])
        return out

    rng = np.random.default_rng(1)
    n = 5000
    e = np.where(rng.random(n) < 0.2, -np.abs(signals(rng, n)), np.abs(signals(rng, n)))
    p2, g = np.abs(signals(rng, n)), signals(rng, n)
    d = 10.0 ** rng.uniform(-4, 0, n)
    xi = np.where(rng.random(n) < 0.5, 0.0, 10.0 ** rng.uniform(-2, 2, n))
    c_max = np.where(rng.random(n) < 0.5, math.inf, 10.0 ** rng.uniform(-2, 6, n))
    compiled = exact_many(e, p2, g, d, xi, c_max)
    python = np.array([D.solve_exact_total_damping(*a) for a in zip(e, p2, g, d, xi, c_max)])
    assert np.array_equal(compiled.view(np.int64), python.view(np.int64))
    kinds = {"zero": np.sum(python == 0.0), "held": np.sum(np.isinf(python)),
             "capped": np.sum(python == c_max), "carried": np.sum(e < 0.0)}
    assert all(count > 20 for count in kinds.values()), kinds


# --------------------------------------------------------------- whole runs
#: Energies that are round-off zeros in a passive run (the observer's E near 0): compared to
#: the run's energy scale, max(1 J, injected energy), not to their own size.
ENERGY_KEYS = ("min_energy", "true_min_energy", "final_energy", "uncompensated_deficit",
               "node_energy_final", "node_energy_min")



def close(a, b, tol=1e-9, atol=0.0) -> bool:
    """Equal to ``tol`` (relative) or ``atol`` (absolute); summaries key by key."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and not differing(a, b, tol)
    if isinstance(a, (list, tuple)):
        # a per-node list is compared relative to its largest entry (a node whose power is
        # a round-off zero next to the others' is not compared to its own size)
        sizes = [abs(v) for v in (*a, *b) if isinstance(v, float) and math.isfinite(v)]
        atol = max([atol] + [tol * v for v in sizes])
        return len(a) == len(b) and all(close(x, y, tol, atol) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b or abs(a - b) <= max(tol * max(abs(a), abs(b)), atol)
    return a == b


def differing(a: dict, b: dict, tol=1e-9) -> list[str]:
    """The keys of two summaries that differ beyond the tolerances of :func:`close`."""
    scale = max(1.0, abs(a.get("injected_energy") or 0.0))
    out = []
    for k in a:
        if not close(a[k], b[k], tol, tol * scale if k in ENERGY_KEYS else 0.0):
            out.append(k)
    return out


#: What both engines record per step: the same bits (one hub step, the nodes' products in
#: one order), so every decision (a held step, a stale sample) is the same too.
TRAJECTORIES = ("output", "hub_position", "forces_received", "forces_modified", "alpha",
                "energy", "energy_uncontrolled", "hub_energy", "operator_work", "dissipated",
                "follower_velocity", "follower_position", "braked", "forces_sent",
                "node_command", "true_energy")


def same_trajectories(a, b) -> list[str]:
    """The trajectories of two results that are not the same bits."""
    return [name for name in TRAJECTORIES if not same(getattr(a, name), getattr(b, name))]


def random_network(rng, base: str, duration: float, dof: int = 1, trace: bool = False,
                   reorder: bool = False, model_error=None, model_error_bound=None,
                   sensing=None, device_force_max=None, **controller):
    raw = dict(load_scenario(base).source, duration=duration, dof=dof)
    if model_error is not None:
        raw["hub"] = dict(raw["hub"], model_error=model_error)
    if model_error_bound is not None:
        raw["hub"] = dict(raw["hub"], model_error_bound=model_error_bound)
    if device_force_max is not None:
        raw["hub"] = dict(raw["hub"], force_max=device_force_max)
    if sensing is not None:
        raw["hub"] = dict(raw["hub"], velocity_noise=sensing[0], velocity_resolution=sensing[1])
        raw["fault_seed"] = int(rng.integers(1 << 30))
    raw["controller"] = dict(raw.get("controller", {}), **controller)
    mixed = raw["controller"].pop("mixed", False)
    nodes, files = [], {}
    for i, node in enumerate(raw["nodes"]):
        shape = rng.integers(3) if mixed else 0
        impedance = [f"{rng.uniform(-20, 20):.6g}*s + {rng.uniform(-10, 10):.6g} + "
                     f"{rng.uniform(-900, 900):.6g}/s",
                     f"{rng.uniform(1, 20):.6g} + {rng.uniform(-900, 900):.6g}/s",
                     f"{rng.uniform(-40, 40):.6g}"][shape]
        delay = {"type": "sinusoid", "a": float(rng.uniform(0.01, 0.3)),
                 "split": float(rng.uniform(0.2, 0.8))}
        if reorder:     # a fast, deep variation: later samples overtake earlier ones (stale)
            delay = {"type": "sinusoid", "a": float(rng.uniform(0.2, 0.3)), "amplitude": 0.9,
                     "omega": 40.0, "split": 0.9}
        if trace and i == 0:
            times = np.cumsum(rng.uniform(0.01, 0.1, 40))
            values = rng.uniform(0.0, 0.2, 40)
            files["delay.csv"] = "time,delay\n" + "".join(
                f"{t:.6g},{v:.6g}\n" for t, v in zip(times, values))
            delay = {"type": "trace", "file": "delay.csv"}
        nodes.append(dict(node, impedance=impedance, follower_bandwidth=float(
            rng.choice([30.0, 100.0])), delay=delay))
    raw["nodes"] = nodes
    if files:
        raw["files"] = files
    return parse_scenario(raw)


RUNS = [
    ("paper-impulse", {}, dict(kind="tcopc")),
    ("paper-sine", {}, dict(kind="tcopc", alpha_max=[40.0, 400.0, 4000.0])),
    ("paper-sine", {}, dict(kind="tcopc", alpha_max=[40.0, 400.0, 4000.0],
                            bound_policy="redistribute", mixed=True)),
    ("paper-sine", {}, dict(kind="tcopc", alpha_max=[40.0, 400.0, 4000.0],
                            bound_policy="redistribute",
                            q=[[2.0, 0.4, 0.0], [0.4, 1.0, 0.1], [0.0, 0.1, 1.5]])),
    ("paper-sine", {}, dict(kind="tcopc", solver="explicit")),
    ("paper-sine", {"dof": 2}, dict(kind="tcopc")),
    ("paper-sine", {"dof": 3, "trace": True}, dict(kind="tdpa")),
    ("paper-impulse", {"trace": True}, dict(kind="tdpa")),
    ("paper-sine", {}, dict(kind="tdpa", solver="explicit", alpha_max=300.0)),
    ("paper-sine", {}, dict(kind="none")),
    ("paper-sine", {"reorder": True}, dict(kind="none")),          # diverges, with stale samples
    ("paper-sine", {"reorder": True}, dict(kind="tdpa")),
    ("paper-impulse", {"dof": 2}, dict(kind="none", solver="explicit")),
    ("paper-sine", {}, dict(kind="tdpa", hub_index="share")),
    ("paper-sine", {"dof": 2}, dict(kind="tdpa", hub_index="share", solver="explicit")),
    ("paper-sine", {}, dict(kind="tdpn", mixed=True)),
    ("paper-sine", {"dof": 2, "trace": True}, dict(kind="tdpn")),
    ("paper-sine", {"reorder": True}, dict(kind="tdpn")),
    ("paper-sine", {}, dict(kind="tdpn", solver="explicit", alpha_max=300.0)),
    ("paper-sine", {}, dict(kind="wave", wave_impedance=[5.0, 50.0, 500.0], mixed=True)),
    ("paper-sine", {"dof": 3, "trace": True}, dict(kind="wave")),
    ("paper-sine", {"dof": 2, "reorder": True}, dict(kind="wave", wave_impedance=40.0)),
    ("paper-impulse", {}, dict(kind="wave", solver="explicit", wave_impedance=30.0)),
    ("paper-sine", {}, dict(kind="tcopc", force_max=[5.0, 40.0, 400.0], mixed=True)),
    ("paper-impulse", {"dof": 2}, dict(kind="tcopc", force_max=20.0, alpha_max=500.0)),
    ("paper-sine", {}, dict(kind="tdpa", force_max=[5.0, 40.0, 400.0], mixed=True)),
    ("paper-sine", {"dof": 2}, dict(kind="tdpn", force_max=10.0)),
    ("paper-sine", {}, dict(kind="tcopc", energy_reserve=0.5, reserve_power=2.0, mixed=True)),
    ("paper-sine", {"dof": 2}, dict(kind="tcopc", energy_reserve=0.2, force_max=40.0)),
    ("paper-sine", {"model_error": 0.2}, dict(kind="tcopc", mixed=True)),
    ("paper-sine", {"model_error": {"mass": -0.3, "stiffness": 0.5}, "dof": 2},
     dict(kind="tcopc", force_max=40.0)),
    ("paper-impulse", {"model_error": {"damping": -0.2}}, dict(kind="tcopc", solver="explicit")),
    ("paper-sine", {"model_error": 0.3}, dict(kind="tdpa")),
    ("paper-sine", {"model_error": -0.2}, dict(kind="tdpn")),
    ("paper-sine", {"model_error": 0.2, "model_error_bound": 0.25}, dict(kind="tcopc")),
    ("paper-impulse", {"model_error": {"mass": -0.2}, "model_error_bound": 0.2, "dof": 2},
     dict(kind="tcopc", force_max=100.0)),
    ("paper-sine", {"sensing": (0.01, 0.001)}, dict(kind="tcopc")),
    ("paper-sine", {"sensing": (0.0, 0.005), "model_error": 0.1, "dof": 2},
     dict(kind="tdpa")),
    ("paper-impulse", {"sensing": (0.02, 0.0), "model_error_bound": 0.2}, dict(kind="tcopc")),
    ("paper-sine", {"model_error": -0.1, "model_error_bound": 0.2},
     dict(kind="tcopc", energy_reserve=1.0, reserve_power=10.0, mixed=True)),
    ("paper-sine", {}, dict(kind="tcopc", tank_capacity=0.5, mixed=True)),
    ("paper-sine", {"dof": 2}, dict(kind="tdpa", tank_capacity=0.2)),
    ("paper-sine", {"model_error": 0.1}, dict(kind="tcopc", tank_capacity=1.0)),
    ("paper-sine", {"device_force_max": 40.0}, dict(kind="tcopc", mixed=True)),
    ("paper-sine", {"device_force_max": 20.0, "dof": 2, "model_error": 0.1},
     dict(kind="tdpa")),
    ("paper-impulse", {"device_force_max": 5.0, "model_error_bound": 0.2},
     dict(kind="tcopc", force_max=40.0)),
]


@pytest.mark.parametrize("base, shape, controller", RUNS)
def test_kernel_summaries_equal_reference_engine(base, shape, controller):
    rng = np.random.default_rng(zlib.crc32(f"{base}-{shape}-{controller}".encode()))
    for _ in range(3):
        duration = 2.0 if shape.get("reorder") else 0.6     # long enough to diverge
        sc = random_network(rng, base, duration, **shape, **controller)
        result = simulate(sc)
        reference = summarize(result)
        if shape.get("reorder"):
            assert reference["stale_samples_dropped"] > 0
            if controller["kind"] == "none":
                assert reference["diverged"] and reference["steps"] < sc.steps
        compiled = summary_from_stats(sc, kernel.stats_compiled(sc))
        # the summaries' sums run in another order (accumulated vs NumPy's): to round-off
        assert not differing(reference, compiled), differing(reference, compiled)
        assert compiled["braked_steps"] == reference["braked_steps"]
        recorded = kernel.simulate_compiled(sc)
        assert not same_trajectories(result, recorded), same_trajectories(result, recorded)


def test_kernel_statistics_are_those_of_its_trajectories():
    """What the kernel accumulates is what summary.stats_from_result computes."""
    rng = np.random.default_rng(5)
    for kind in ("none", "tcopc", "tdpa"):
        sc = random_network(rng, "paper-sine", 1.0, kind=kind)
        accumulated = summary_from_stats(sc, kernel.stats_compiled(sc))
        from_trajectories = summary_from_stats(
            sc, stats_from_result(kernel.simulate_compiled(sc)))
        assert close(accumulated, from_trajectories, 1e-12)


def test_kernel_holds_diverging_and_braking_runs():
    rng = np.random.default_rng(17)
    summaries = [summary_from_stats(sc, kernel.stats_compiled(sc)) for sc in
                 (random_network(rng, "paper-sine", 1.0, kind=kind)
                  for kind in ("none", "tcopc", "none", "tcopc", "tdpa", "none"))]
    assert len({s["steps"] for s in summaries if s["diverged"]}) >= 2
    assert any(s["braked_steps"] for s in summaries)
    assert kernel.summarize_compiled([]) == []


def test_summarize_compiled_reports_progress():
    sc = load_scenario("paper-impulse").with_overrides(duration=0.05)
    seen = []
    out = kernel.summarize_compiled([sc, sc], progress=lambda d, t: seen.append((d, t)))
    assert seen == [(1, 2), (2, 2)] and close(out[0], summarize(simulate(sc)))


# ------------------------------------------------------------------ delay lines
@pytest.mark.parametrize("receiver_first", [True, False])
@pytest.mark.parametrize("profile", [
    SinusoidDelay(0.15, share=0.5),
    SinusoidDelay(0.003, amplitude=1.0, omega=300.0, share=1.0),   # delay < dt at times
    TraceDelay([0.0, 0.1, 0.1001, 0.3], [0.05, 0.05, 0.001, 0.002]),  # a drop: reordering
])
def test_release_schedule_is_the_delay_line(profile, receiver_first):
    dt, steps = 0.001, 400
    held_index, stale = release_schedule(profile, steps, dt, receiver_first)
    line = DelayLine(profile, np.array([-1.0]))
    seen = []
    for n in range(steps):
        t = n * dt
        if receiver_first:
            seen.append(line.receive(t)[0])
            line.send(t, [float(n)])
        else:
            line.send(t, [float(n)])
            seen.append(line.receive(t)[0])
    assert np.array_equal(np.array(seen), held_index.astype(float))
    assert stale == line.stale_dropped
    assert np.all(np.diff(held_index) >= 0)


def test_reordering_profile_drops_stale_samples():
    profile = TraceDelay([0.0, 0.1, 0.1001, 0.3], [0.05, 0.05, 0.001, 0.002])
    _, stale = release_schedule(profile, 400, 0.001, receiver_first=False)
    assert stale > 0
    held, none = release_schedule(profile, 0, 0.001, receiver_first=True)
    assert held.size == 0 and none == 0


# ------------------------------------------------------------------- the cache
def test_kernel_cache_is_keyed_by_every_source(monkeypatch, tmp_path):
    from tcopc_ros.core.step import compiled

    before = cache.source_hash()
    assert before == cache.source_hash() and len(before) == 16
    for name in cache.KERNEL_SOURCES:     # every file the compiled code comes from exists
        assert (cache.PACKAGE / name).is_file(), name
    copy = tmp_path / "pkg"
    for name in cache.KERNEL_SOURCES:
        target = copy / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes((cache.PACKAGE / name).read_bytes())
    monkeypatch.setattr(compiled, "PACKAGE", copy)
    assert cache.source_hash() == before
    stages = copy / "core" / "step" / "stages.py"
    stages.write_text(stages.read_text() + "\n# changed\n")
    assert cache.source_hash() != before
    assert cache.cache_dir().name == before
    # the hub node's compiled step is keyed by the core's sources alone
    assert compiled.CACHE_DIR.name != before and set(compiled.CORE_SOURCES) < set(
        cache.KERNEL_SOURCES)


def _package_functions_called(path):
    """``(module, name)`` of every name a source file imports from the package."""
    import ast

    rel = path.relative_to(cache.PACKAGE).parts
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(rel[:-1])[:len(rel) - node.level]
            module = "/".join(base + (node.module.split(".") if node.module else []))
            for alias in node.names:
                yield module, alias.name


def test_every_module_the_compiled_code_calls_keys_the_cache():
    """A module whose functions compiled code calls (register_jitable) that the hash missed
    would leave a stale compiled loop in use after the module changed."""
    import inspect

    from tcopc_ros.core.step import compiled

    sources = set(cache.KERNEL_SOURCES)
    missing = set()
    for name in sources:
        for module, item in _package_functions_called(cache.PACKAGE / name):
            target = cache.PACKAGE / f"{module}.py"
            if not target.is_file():
                target = cache.PACKAGE / module / f"{item}.py"     # a submodule
            import importlib
            mod = importlib.import_module("tcopc_ros." + str(
                target.relative_to(cache.PACKAGE).with_suffix("")).replace("/", "."))
            called = getattr(mod, item, None)
            if inspect.isfunction(called) and str(target.relative_to(cache.PACKAGE)) \
                    not in sources:
                missing.add(f"{target.relative_to(cache.PACKAGE)} ({item})")
    # what the records' builder imports (hub model, configuration) runs in Python only
    assert missing <= {"core/step/records.py (hub_params)"} | {
        m for m in missing if m.startswith(("core/controller.py", "core/hub.py"))}, missing
    assert {str(m.__file__).split("tcopc_ros/tcopc_ros/")[-1]
            for m in compiled.COMPILED_MODULES} <= sources


def test_cache_root_follows_the_environment(monkeypatch, tmp_path):
    from tcopc_ros.core.step import compiled as cache  # noqa: F811 (the rules live there)

    monkeypatch.setenv("TCOPC_KERNEL_CACHE", str(tmp_path / "k"))
    assert cache.cache_root() == tmp_path / "k"
    monkeypatch.delenv("TCOPC_KERNEL_CACHE")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "n"))
    assert cache.cache_root() == tmp_path / "n" / "tcopc_ros"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cache.cache_root() == tmp_path / "x" / "tcopc_ros" / "kernel"
