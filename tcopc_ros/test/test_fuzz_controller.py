"""Fuzzing the observer/controller kernel (``HubCore.step_raw``): 10,000 sequences a property.

Each generated case is a hub (mass, damping, stiffness, ΔT), M = 1…4 links, 1…2 DOF, a
diagonal Q (1e-4…1e4) and a sequence of 1…12 steps of operator forces and received
forces. The values come from a per-case palette drawn by hypothesis — exact zeros,
``-0.0``, denormals (5e-324), the smallest normal, 1e-300 … 1e100 and arbitrary floats in
±1e100 — combined by a byte string into signs, zeros and lost samples (a NaN row, which
the hub must treat as "no new sample"). Drawing four palette floats plus one byte string
per case instead of a list of floats keeps generation at ~1.5 ms a case, so 10,000 cases
per property fit the suite budget (figures in docs/bad_input.md, *Fuzzing*).

Properties (``derandomize=True``: every run starts from the same seed; set
``TCOPC_FUZZ_EXAMPLES`` for more, or ``TCOPC_FUZZ_SEED`` for another seed):

1. exact solver, consistent hub, ``tcopc``: closed-loop energy ≥ −1e-9·scale after every
   step; α ≥ 0 (``inf`` only while braked, and then y = 0); the damping is split as Q says
   (α ∝ w = Q⁻¹1/1ᵀQ⁻¹1, hence the dissipated energy too — to the precision float64
   has: a total damping below 1e-290 N·s/m is subnormal and its shares are quantized,
   so the energy-share check skips such sequences); the hub's stored energy never
   exceeds the operator's work; nothing is NaN;
2. every controller × solver (``tcopc``/``tdpa``/``none`` × ``exact``/``explicit``): finite
   inputs never produce a NaN output, energy or damping, α ≥ 0, and the exact ``tdpa``
   keeps every link's energy ≥ −1e-9·scale.

"Where meaningful": the energies are quadratic in the signals, so above ~1e154 N float64
overflows (the kernel then returns NaN, see
:func:`test_force_limit_keeps_the_kernel_in_float_range`); the hub node rejects any force
above ``force_limit`` (at most 1e12 N) before the kernel, which is why the fuzzed range
stops at 1e100.
"""

from __future__ import annotations

import functools
import math
import os
import time

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from tcopc_ros.core.controller import ControllerConfig
from tcopc_ros.core.hub import HubModel, ImplicitEulerHub
from tcopc_ros.core.hub_core import HubCore

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 10_000
SEED = int(os.environ.get("TCOPC_FUZZ_SEED", "0"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=SEED == 0, database=None,
                suppress_health_check=list(HealthCheck))

#: Magnitudes the palette always may pick (hypothesis adds arbitrary floats in ±1e100).
EXTREMES = (0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e-300, 1e-150, 1e-12, 1.0, 1e6,
            1e12, 1e50, 1e100)
VALUE = st.one_of(st.sampled_from(EXTREMES),
                  st.floats(-1e100, 1e100, allow_nan=False, allow_infinity=False))
COMBOS = (("tcopc", "explicit"), ("tdpa", "exact"), ("tdpa", "explicit"), ("none", "exact"),
          ("none", "explicit"))


def _seeded(test):
    return seed(SEED)(test) if SEED else test


@st.composite
def cases(draw) -> dict:
    """A hub, its controller settings and a signal sequence (see the module docstring)."""
    m = draw(st.integers(1, 4))
    dof = draw(st.integers(1, 2))
    mass = 10.0 ** draw(st.integers(-3, 2))
    damping = draw(st.sampled_from((0.0, 1e-3, 1.0, 15.0, 1e3)))
    stiffness = draw(st.sampled_from((0.0, 1e-3, 1.0, 1e4)))
    dt = draw(st.sampled_from((1e-4, 1e-3, 1e-2, 0.05)))
    xi = damping * draw(st.sampled_from((1.0, 1.0, 0.5, 0.0)))   # ξ ≤ b: the hub's index or less
    q = [10.0 ** e for e in draw(st.lists(st.integers(-4, 4), min_size=m, max_size=m))]
    n = draw(st.integers(1, 12))
    palette = draw(st.lists(VALUE, min_size=4, max_size=4))
    code = draw(st.binary(min_size=n * (1 + m) * dof, max_size=n * (1 + m) * dof))
    return dict(m=m, dof=dof, mbk=(mass, damping, stiffness), dt=dt, xi=xi, q=q,
                steps=_decode(code, palette, n, m, dof))


def _value(byte: int, palette: list[float]) -> float:
    """Bits 0-1: palette entry; bit 2: sign; bits 3-4 == 0: exact zero (a quarter of values)."""
    if (byte >> 3) & 3 == 0:
        return 0.0
    v = palette[byte & 3]
    return -v if byte & 4 else v


def _decode(code: bytes, palette: list[float], n: int, m: int, dof: int) -> list:
    """Bytes → ``[(operator_force, rows)]``; a row whose first byte has bits 5-7 set is lost."""
    steps, k = [], 0
    for _ in range(n):
        f_op = [_value(b, palette) for b in code[k:k + dof]]
        k += dof
        rows = []
        for _ in range(m):
            chunk = code[k:k + dof]
            k += dof
            rows.append([math.nan] * dof if chunk[0] >> 5 == 7
                        else [_value(b, palette) for b in chunk])
        steps.append((f_op, rows))
    return steps


@functools.lru_cache(maxsize=4096)
def _config(kind: str, solver: str, q: tuple, m: int, xi: float) -> ControllerConfig:
    # validation of Q (Cholesky, condition number) is ~0.5 ms; configurations are immutable
    return ControllerConfig.build(kind, solver, list(q), m, xi)


def _core(c: dict, kind: str = "tcopc", solver: str = "exact") -> HubCore:
    hub = ImplicitEulerHub(HubModel(*c["mbk"]), c["dt"])
    return HubCore(hub, _config(kind, solver, tuple(c["q"]), c["m"], c["xi"]), c["dof"])


def _dot(a, b) -> float:
    return sum(x * y for x, y in zip(a, b))


def _absdot(a, b) -> float:
    """Σ|a_k·b_k|: the size of the terms of a dot product (the scale of its round-off)."""
    return sum(abs(x * y) for x, y in zip(a, b))


def _finite(values) -> bool:
    return all(not math.isnan(v) for v in values)


def _step(core: HubCore, f_op, rows, c: dict):
    """``core.step_raw`` (any exception fails the test, with the generated case)."""
    try:
        return core.step_raw(f_op, rows)
    except Exception as exc:  # noqa: BLE001 - report the case that broke the kernel
        raise AssertionError(f"step_raw raised {type(exc).__name__}: {exc}; case {c}") from exc


def test_exact_tcopc_guarantees_on_10000_sequences():
    """Property 1 (see the module docstring) on ``EXAMPLES`` generated sequences."""
    ran = [0]

    @_seeded
    @FUZZ
    @given(c=cases())
    def prop(c):
        ran[0] += 1
        core = _core(c)
        dt, xi = c["dt"], c["xi"]
        weights = [float(w) for w in core.config.weights]
        exchanged = 0.0
        subnormal = False    # a total damping so small that α_i = c·w_i lose their bits
        for f_op, rows in c["steps"]:
            y, held, gain, direction, alpha, energy, energy_unc, braked = _step(core, f_op,
                                                                                rows, c)
            assert _finite(y) and _finite(alpha) and _finite(gain) and _finite(direction)
            assert not math.isnan(energy) and not math.isnan(energy_unc)
            # scale of the round-off in E: every power term exchanged so far, times ΔT
            exchanged += dt * (xi * _dot(y, y) + sum(_absdot(h, y) for h in held)
                               + sum(abs(g) * _absdot(direction, y) for g in gain)
                               + _absdot(f_op, y))
            hub_energy = core.hub_energy()
            scale = max(1.0, exchanged, core.operator_work, hub_energy)
            assert energy >= -1e-9 * scale, (energy, scale)
            assert all(a >= 0.0 for a in alpha), alpha
            if braked:
                assert all(math.isinf(a) for a in alpha) and all(v == 0.0 for v in y)
                assert gain == weights                      # the held hub's force, shared by w
            else:
                assert all(math.isfinite(a) for a in alpha)
                total = sum(alpha)
                subnormal |= 0.0 < total < 1e-290
                if total > 0.0:                             # α = c·w: the split follows Q
                    for a, w in zip(alpha, weights):
                        # (plus a few ulps of the denormal range)
                        assert abs(a - total * w) <= 1e-12 * total + 1e-320, (alpha, weights)
            assert hub_energy <= core.operator_work + 1e-9 * scale, (hub_energy,
                                                                     core.operator_work)
        dissipated = core.dissipated_list()
        total = sum(dissipated)
        if total > 1e-250 and not subnormal:
            for d, w in zip(dissipated, weights):
                assert abs(d / total - w) <= 1e-9, (dissipated, weights)

    prop()
    assert ran[0] >= EXAMPLES, ran[0]


def test_every_controller_stays_finite_on_10000_sequences():
    """Property 2 (see the module docstring) on ``EXAMPLES`` generated sequences."""
    ran = [0]

    @_seeded
    @FUZZ
    @given(c=cases(), combo=st.sampled_from(COMBOS))
    def prop(c, combo):
        ran[0] += 1
        kind, solver = combo
        core = _core(c, kind, solver)
        dt = c["dt"]
        exchanged = [0.0] * c["m"]
        for f_op, rows in c["steps"]:
            y, held, gain, direction, alpha, energy, energy_unc, braked = _step(core, f_op,
                                                                                rows, c)
            assert _finite(y) and _finite(alpha) and _finite(gain) and _finite(direction)
            assert not math.isnan(energy) and not math.isnan(energy_unc)
            assert all(a >= 0.0 for a in alpha), alpha
            assert braked or all(math.isfinite(a) for a in alpha)
            if kind == "none":
                assert all(a == 0.0 for a in alpha)
            if kind == "tdpa" and solver == "exact":
                for i, h in enumerate(held):
                    exchanged[i] += dt * (_absdot(h, y) + abs(gain[i]) * _absdot(direction, y))
                for e, x in zip(core.link_energy.tolist(), exchanged):
                    assert e >= -1e-9 * max(1.0, x), (e, x)

    prop()
    assert ran[0] >= EXAMPLES, ran[0]


def test_underflow_regression():
    """The fuzzer's smallest case for an underflow in the exact solve (forces ~1e-145 N).

    ``a1`` and ``4·a2·a0`` both underflowed to 0 and ``solve_exact_total_damping`` divided
    by zero; it now falls back to ``sqrt(-a0/a2)``, a feasible damping.
    """
    core = _core(dict(m=4, dof=1, mbk=(1.0, 0.0, 1.0), dt=1e-4, xi=0.0, q=[1.0] * 4))
    core.step_raw([-2.516223533721695e-145], [[0.0], [0.0], [2.516223533721695e-145],
                                              [2.516223533721695e-145]])
    y, _h, _g, _d, alpha, energy, _eu, _b = core.step_raw([0.0], [[0.0]] * 3 + [[-1e-12]])
    assert energy >= 0.0 and all(a >= 0.0 for a in alpha)


def test_zero_inputs_keep_everything_zero():
    """Zeros in, zeros out, for every controller (no spurious damping, no 0/0)."""
    for kind, solver in (("tcopc", "exact"), *COMBOS):
        core = _core(dict(m=3, dof=2, mbk=(0.5, 15.0, 1.0), dt=1e-3, xi=15.0, q=[1, 1e-4, 1e4]),
                     kind, solver)
        for _ in range(5):
            y, held, gain, direction, alpha, energy, energy_unc, braked = core.step_raw(
                [0.0, 0.0], [[0.0, 0.0]] * 3)
            assert y == [0.0, 0.0] and energy == 0.0 and not braked
            assert all(a == 0.0 for a in alpha)


def test_force_limit_keeps_the_kernel_in_float_range():
    """Above ~1e154 N the quadratic energies overflow float64 (NaN): the node path stops that.

    The kernel itself is not guarded against it (see the report in docs/bad_input.md);
    the hub node rejects received forces above ``force_limit`` and ``force_limit`` itself
    is capped at :data:`tcopc_ros.core.inputs.MAX_FORCE` (1e12 N), deep inside the range
    the properties above cover.
    """
    from tcopc_ros.core.inputs import MAX_FORCE
    from tcopc_ros.errors import ConfigError
    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.wire.hub_driver import hub_core_from_params, validate_values
    from tcopc_ros.wire.node_params import scenario_to_params

    core = _core(dict(m=1, dof=1, mbk=(0.5, 15.0, 1.0), dt=1e-3, xi=15.0, q=[1.0]))
    for _ in range(3):
        out = core.step_raw([1e160], [[0.0]])
    assert math.isnan(out[5])                            # the documented limitation
    params = scenario_to_params(load_scenario("paper-impulse"))["hub"]
    hub_core_from_params({**params, "force_limit": MAX_FORCE})
    with pytest.raises(ConfigError, match="^parameter force_limit: expected"):
        hub_core_from_params({**params, "force_limit": 1e200})
    assert validate_values([MAX_FORCE * 10], 1, MAX_FORCE) is not None
    assert validate_values([MAX_FORCE], 1, MAX_FORCE) is None


def test_generation_is_fast_enough_for_the_budget():
    """The strategy itself: 200 cases well under a second of CPU (a regression guard)."""
    t0 = time.process_time()
    got = [0]

    @settings(max_examples=200, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(c=cases())
    def gen(c):
        got[0] += 1

    gen()
    assert got[0] == 200
    assert time.process_time() - t0 < 5.0
