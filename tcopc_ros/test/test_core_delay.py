"""Delay profiles and the delay line (tcopc_ros.core.delay)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcopc_ros.core.delay import (
    ConstantDelay,
    DelayLine,
    SinusoidDelay,
    TraceDelay,
    delay_profile_from_config,
)
from tcopc_ros.errors import ConfigError


# --------------------------------------------------------------------- profiles
def test_sinusoid_matches_formula():
    prof = SinusoidDelay(a=0.10, amplitude=0.25, omega=20.0, share=0.5)
    t = np.linspace(0.0, 2.0, 2001)
    expected = 0.5 * (0.10 * (0.25 * np.sin(20.0 * t)) + 0.10)
    np.testing.assert_allclose(prof.delays(t), expected, rtol=1e-15, atol=1e-18)
    for x in (0.0, 0.0785, 0.3, 1.7):
        assert prof.delay(x) == pytest.approx(0.5 * (0.1 * 0.25 * math.sin(20 * x) + 0.1),
                                              rel=1e-15)
    # Range: share·a·(1 ± amplitude).
    assert prof.delays(t).max() == pytest.approx(0.5 * 0.1 * 1.25, rel=1e-6)
    assert prof.delays(t).min() == pytest.approx(0.5 * 0.1 * 0.75, rel=1e-6)


def test_paper_round_trip_splits():
    fwd = delay_profile_from_config({"type": "sinusoid", "a": 0.15, "split": 0.3}, "forward", "d")
    bwd = delay_profile_from_config({"type": "sinusoid", "a": 0.15, "split": 0.3}, "backward", "d")
    for t in (0.0, 0.1, 0.42):
        assert fwd.delay(t) + bwd.delay(t) == pytest.approx(0.15 * (0.25 * math.sin(20 * t)) + 0.15)
        assert fwd.delay(t) == pytest.approx(0.3 * (fwd.delay(t) + bwd.delay(t)))


def test_constant_profile():
    prof = delay_profile_from_config({"type": "constant", "round_trip": 0.2}, "backward", "d")
    assert isinstance(prof, ConstantDelay)
    assert prof.delay(123.0) == pytest.approx(0.1)
    np.testing.assert_array_equal(prof.delays(np.zeros(4)), np.full(4, 0.1))


def test_trace_interpolates_and_holds():
    prof = TraceDelay([0.0, 1.0, 2.0], [0.1, 0.3, 0.2])
    assert prof.delay(0.5) == pytest.approx(0.2)
    assert prof.delay(-1.0) == pytest.approx(0.1)
    assert prof.delay(5.0) == pytest.approx(0.2)
    assert TraceDelay([0.0, 1.0], [0.1, 0.3], share=0.5).delay(1.0) == pytest.approx(0.15)


@pytest.mark.parametrize("times, values", [
    ([0.0, 1.0], [0.1]), ([], []), ([0.0, 0.0], [0.1, 0.1]), ([1.0, 0.5], [0.1, 0.1]),
    ([0.0, 1.0], [0.1, -0.1]), ([0.0, 1.0], [0.1, math.nan]), ([0.0, 1.0], [0.1, math.inf]),
])
def test_trace_rejects(times, values):
    with pytest.raises(ConfigError, match="^delay.trace: "):
        TraceDelay(times, values)


def test_trace_rejects_non_finite_times():
    # Regression, fixed in 39b29d4 (delay.py, TraceDelay.__init__): the check
    # `np.any(np.diff(times) <= 0)`
    # was False for NaN differences, so a trace with a NaN time was accepted
    # (np.interp then returns arbitrary delays).
    with pytest.raises(ConfigError):
        TraceDelay([0.0, math.nan, 2.0], [0.1, 0.1, 0.1])


# ---------------------------------------------------------------- trace CSV
def test_trace_from_csv(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("time,delay\n# a comment\n0.0,0.10\n1.0,0.30\n\n2.0,0.20\n", encoding="utf-8")
    prof = TraceDelay.from_csv(path, share=0.5)
    np.testing.assert_array_equal(prof.times, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(prof.values, [0.05, 0.15, 0.10])
    assert prof.delay(0.5) == pytest.approx(0.1)


@pytest.mark.parametrize("body, needle", [
    ("0.0,0.1\n1.0,abc\n", "line 2"),
    ("0.0,0.1\n1.0\n", "line 2"),
    ("time,delay\n0.0,0.1\nfoo,bar\n", "line 3"),
])
def test_trace_from_csv_rejects_bad_rows(tmp_path, body, needle):
    path = tmp_path / "bad.csv"
    path.write_text(body, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        TraceDelay.from_csv(path, field="nodes[0].delay.file")
    assert info.value.field == "nodes[0].delay.file"
    assert needle in str(info.value)


def test_trace_from_csv_rejects_bad_values(tmp_path):
    path = tmp_path / "neg.csv"
    path.write_text("0.0,0.1\n1.0,-0.2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="delay"):
        TraceDelay.from_csv(path)
    empty = tmp_path / "empty.csv"
    empty.write_text("time,delay\n", encoding="utf-8")
    with pytest.raises(ConfigError):
        TraceDelay.from_csv(empty)


def test_trace_from_missing_csv(tmp_path):
    with pytest.raises(ConfigError) as info:
        TraceDelay.from_csv(tmp_path / "nope.csv", field="x.file")
    assert info.value.field == "x.file"


def test_trace_from_config_relative_to_base_dir(tmp_path):
    (tmp_path / "t.csv").write_text("0,0.2\n10,0.4\n", encoding="utf-8")
    cfg = {"type": "trace", "file": "t.csv", "split": 0.25}
    fwd = delay_profile_from_config(cfg, "forward", "nodes[0].delay", tmp_path)
    bwd = delay_profile_from_config(cfg, "backward", "nodes[0].delay", tmp_path)
    assert fwd.delay(5.0) == pytest.approx(0.25 * 0.3)
    assert bwd.delay(5.0) == pytest.approx(0.75 * 0.3)


@pytest.mark.parametrize("cfg, field", [
    ({"type": "warp"}, "d.type"),
    ({}, "d.type"),
    ("constant", "d"),
    ({"type": "constant"}, "d.round_trip"),
    ({"type": "constant", "round_trip": -0.1}, "d.round_trip"),
    ({"type": "constant", "round_trip": 0.1, "split": 1.5}, "d.split"),
    ({"type": "constant", "round_trip": True}, "d.round_trip"),
    ({"type": "sinusoid"}, "d.a"),
    ({"type": "sinusoid", "a": 0.1, "amplitude": 2.0}, "d.amplitude"),
    ({"type": "sinusoid", "a": 0.1, "omega": math.nan}, "d.omega"),
    ({"type": "trace"}, "d.file"),
    ({"type": "trace", "file": "/does/not/exist.csv"}, "d.file"),
])
def test_profile_config_errors(cfg, field):
    with pytest.raises(ConfigError) as info:
        delay_profile_from_config(cfg, "forward", "d")
    assert info.value.field == field


# ------------------------------------------------------------------- delay line
def test_line_releases_at_send_plus_delay():
    line = DelayLine(ConstantDelay(0.05), np.zeros(2))
    assert line.send(1.0, [1.0, 2.0]) == pytest.approx(1.05)
    np.testing.assert_array_equal(line.receive(1.0), [0.0, 0.0])       # initial value held
    np.testing.assert_array_equal(line.receive(1.049), [0.0, 0.0])
    assert line.in_flight == 1
    np.testing.assert_array_equal(line.receive(1.05), [1.0, 2.0])
    assert line.in_flight == 0
    np.testing.assert_array_equal(line.receive(7.0), [1.0, 2.0])       # zero-order hold
    assert line.released == 1 and line.stale_dropped == 0


def test_line_returns_copies():
    line = DelayLine(ConstantDelay(0.0), np.zeros(1))
    value = np.array([3.0])
    line.send(0.0, value)
    value[0] = 99.0  # the sender reuses its buffer
    got = line.receive(0.0)
    assert got[0] == 3.0
    got[0] = -1.0
    assert line.receive(0.0)[0] == 3.0


def test_line_holds_the_newest_of_several_due_samples():
    line = DelayLine(ConstantDelay(0.1), np.zeros(1))
    for k in range(5):
        line.send(k * 0.01, [float(k)])
    assert line.receive(0.5)[0] == 4.0
    assert line.released == 5 and line.stale_dropped == 0


def test_line_with_sinusoidal_delay_matches_profile():
    prof = SinusoidDelay(a=0.1, share=0.5)
    line = DelayLine(prof, np.full(1, -1.0))
    dt = 1e-3
    sent = {}
    for n in range(2000):
        t = n * dt
        line.send(t, [t])
        sent[n] = t + prof.delay(t)
        got = line.receive(t)[0]
        if got >= 0.0:
            # The held sample is the newest one whose release time has passed.
            due = [s for s, r in ((m * dt, sent[m]) for m in range(n + 1)) if r <= t + 1e-9]
            assert got == pytest.approx(max(due))
    assert line.stale_dropped == 0  # |d'(t)| = 0.5·0.1·0.25·20 = 0.25 < 1: no reordering


def test_line_drops_stale_samples_on_a_delay_drop():
    # The delay falls from 100 ms to 0 at t = 1 s: the samples sent in the 100 ms
    # before the drop arrive after newer ones and must be dropped, not applied.
    prof = TraceDelay([0.0, 1.0, 1.001, 5.0], [0.1, 0.1, 0.0, 0.0])
    line = DelayLine(prof, np.zeros(1))
    dt = 0.001
    held = []
    for n in range(1500):
        t = n * dt
        line.send(t, [float(n)])
        held.append(line.receive(t)[0])
    held = np.array(held)
    assert np.all(np.diff(held) >= 0.0)              # never goes back in send time
    assert held[1001] == 1001.0                      # the first zero-delay sample
    assert held[999] == pytest.approx(899.0)          # 100 ms late before the drop
    assert 95 <= line.stale_dropped <= 101
    assert line.released + line.stale_dropped + line.in_flight == 1500


def test_line_handles_two_samples_with_the_same_send_time():
    # Regression, fixed in 39b29d4 (delay.py, DelayLine.send): samples were keyed
    # by (release, t_send) in a dict but inserted into the sorted key list twice,
    # so a second send with the same t_send overwrote the first item and
    # receive() raised KeyError when it popped the duplicate key.
    line = DelayLine(ConstantDelay(0.1), np.zeros(1))
    line.send(0.0, [1.0])
    line.send(0.0, [2.0])
    value = line.receive(1.0)
    assert value[0] in (1.0, 2.0)
    assert line.in_flight == 0
