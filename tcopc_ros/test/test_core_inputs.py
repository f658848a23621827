"""Operator inputs (tcopc_ros.core.inputs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcopc_ros.core.inputs import ImpulseInput, SineSumInput, TraceInput, input_from_config
from tcopc_ros.errors import ConfigError


def test_impulse_is_magnitude_over_dt_for_one_step():
    imp = ImpulseInput(magnitude=2.0, time=0.01)
    forces = imp.forces(20, 1e-3)
    assert forces[10] == pytest.approx(2000.0)
    assert np.count_nonzero(forces) == 1
    assert forces.sum() * 1e-3 == pytest.approx(2.0)  # the impulse, N·s


def test_sine_sum_is_the_paper_input():
    sine = SineSumInput()
    t = np.arange(5000) * 1e-3
    np.testing.assert_allclose(sine.forces(5000, 1e-3),
                               20.0 * (np.sin(np.pi * t) + np.sin(0.5 * np.pi * t)), atol=1e-12)
    assert sine.force(1234, 1e-3) == pytest.approx(sine.forces(1235, 1e-3)[1234], abs=1e-12)


def test_trace_input_from_csv(tmp_path):
    (tmp_path / "f.csv").write_text("# time,force\n0,0\n1,10\n2,0\n", encoding="utf-8")
    inp = input_from_config({"type": "trace", "file": "f.csv"}, tmp_path)
    assert inp.force(500, 1e-3) == pytest.approx(5.0)
    assert inp.force(5000, 1e-3) == 0.0   # zero outside the trace


@pytest.mark.parametrize("cfg, field", [
    ({"type": "wave"}, "input.type"), ("impulse", "input"),
    ({"type": "impulse", "magnitude": math.inf}, "input.magnitude"),
    ({"type": "impulse", "time": -1.0}, "input.time"),
    ({"type": "sine", "omegas": []}, "input.omegas"),
    ({"type": "sine", "omegas": [1.0, "x"]}, "input.omegas[1]"),
    ({"type": "sine", "gain": True}, "input.gain"),
    ({"type": "trace"}, "input.file"),
    ({"type": "trace", "file": "/no/such/file.csv"}, "input.file"),
])
def test_input_config_errors(cfg, field):
    with pytest.raises(ConfigError) as info:
        input_from_config(cfg)
    assert info.value.field == field


def test_trace_input_rejects_bad_files(tmp_path):
    (tmp_path / "one.csv").write_text("0\n1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="^input.file: "):
        input_from_config({"type": "trace", "file": "one.csv"}, tmp_path)
    (tmp_path / "dec.csv").write_text("1,0\n0,1\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="^input.file: "):
        input_from_config({"type": "trace", "file": "dec.csv"}, tmp_path)


def test_trace_input_rejects_non_finite_times():
    # Regression, fixed in 39b29d4 (inputs.py, TraceInput.__init__): like
    # TraceDelay, `np.any(np.diff(times) <= 0)`
    # was False for NaN, so a NaN time passed validation.
    with pytest.raises(ConfigError):
        TraceInput([0.0, math.nan, 2.0], [1.0, 1.0, 1.0])


@pytest.mark.parametrize("inp", [ImpulseInput(2.0, 0.0), ImpulseInput(1.0, 0.0123),
                                 ImpulseInput(1.0, 99.0), SineSumInput()])
def test_vectorized_forces_equal_per_step_forces(inp):
    dt, steps = 1e-3, 500
    expected = np.array([inp.force(n, dt) for n in range(steps)])
    np.testing.assert_array_equal(inp.forces(steps, dt), expected)
