"""The benchmark and figure scripts' own pieces: run folders, the platform probe and its
window, /proc/stat, the Pareto figure's labels."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tcopc_ros.ros.cpuwatch import CpuWindow, machine_cpu_s

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_run_folder_never_reuses_a_folder(tmp_path):
    """The sweep runs M = 3 again at 500 Hz and a bench may be rerun into its --out: each
    run gets a folder of its own (the runner refuses one with a previous bag)."""
    bench = _load("bench_network")
    first = bench.run_folder(tmp_path, 3, 500.0)
    assert first == tmp_path / "m3-500hz"
    (first / "bag").mkdir(parents=True)
    second = bench.run_folder(tmp_path, 3, 500.0)
    assert second == tmp_path / "m3-500hz-2"
    second.mkdir()
    assert bench.run_folder(tmp_path, 3, 500.0) == tmp_path / "m3-500hz-3"
    assert bench.run_folder(tmp_path, 3, 1000.0) == tmp_path / "m3-1000hz"


def test_probe_window_keeps_the_run_windows_stalls():
    bench = _load("bench_network")
    probe = {"stalls": [(99.0, 100.0), (100.5, 1.2), (101.0, 3.0), (103.0, 2.5), (200.0, 50)]}
    res = bench.probe_window(probe, {"t_start_monotonic": 100.0, "window_s": 10.0})
    assert res == {"max_ms": 3.0, "at_s": 1.0, "over_2ms": 2}
    assert bench.probe_window(None, {"t_start_monotonic": 1.0, "window_s": 1.0}) is None
    empty = bench.probe_window({"stalls": []}, {"t_start_monotonic": 1.0, "window_s": 1.0})
    assert empty == {"max_ms": 0.0, "at_s": None, "over_2ms": 0}


def test_platform_probe_reports_one_stall_per_late_wakeup():
    out = subprocess.run([sys.executable, str(SCRIPTS / "platform_probe.py"), "--duration",
                          "0.3", "--priority", "0"], capture_output=True, text=True,
                         timeout=60, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert 200 <= res["wakeups"] <= 310
    assert res["max_ms"] >= res["p99_ms"] >= 0.0
    assert all(ms > 0.5 for _t, ms in res["stalls"])
    assert res["over_2ms"] <= len(res["stalls"])     # re-anchored: no burst of catch-ups


def test_machine_cpu_and_the_window_report():
    a = machine_cpu_s()
    assert a is not None and a["steal"] >= 0.0 and a["idle"] > 0.0
    w = CpuWindow({})
    w.t_start, w.t_end = 10.0, 12.0
    w.machine_start = dict(a, steal=1.0)
    w.machine_end = dict(a, steal=1.5)
    rep = w.report(1000.0, 3)
    assert rep["machine_s"]["steal"] == 0.5 and rep["t_start_monotonic"] == 10.0
    assert rep["loadavg"] is not None and len(rep["loadavg"]) == 3


def test_figures_outside_the_platforms_stalls():
    """A 100 ms stop of the VM makes ~1 % of a 10 s run late: the sweep judges the network
    on what the probe's stalls did not touch (issue 18)."""
    import numpy as np

    bench = _load("bench_network")
    rate, t0 = 1000.0, 50.0
    wall = np.arange(0.0, 2.0, 1e-3)
    wall[1000:] += 0.1                      # the hub stood still 100 ms at t = 1 s
    send = np.arange(0.0, 2.0, 1e-3)
    target = np.full_like(send, 0.05)
    release = send + target + 0.0002
    stalled = (send + target >= 1.0) & (send + target < 1.1)
    release[stalled] = 1.1                  # released when the VM ran again
    relay = np.column_stack([np.zeros_like(send), np.zeros_like(send), np.arange(send.size),
                             send, target, release, np.ones_like(send), np.zeros_like(send)])
    whole = np.percentile(release - send - target, 99) * 1e3
    assert whole > 50.0                                           # p99 is the host's stop
    got = bench.figures_outside(relay, wall, t0, [(t0 + 1.0, 100.0), (t0 + 1.5, 1.0)], rate)
    assert got["stall_windows"] == 1 and got["stalled_s"] == 0.112   # 2 ms + 100 + 10 ms
    assert got["lateness_p99_ms"] == 0.2 and got["lateness_max_ms"] == 0.2
    assert got["period_p99_ms"] == 1.0 and got["period_max_ms"] == 1.0
    assert abs(got["ticks_lost_beyond_stalls_s"] - (0.1 - 0.112)) < 1e-9
    none = bench.figures_outside(relay, wall, t0, [], rate)
    assert none["stall_windows"] == 0 and none["lateness_max_ms"] > 50.0


def test_the_pareto_figure_labels_coinciding_points_once():
    groups = _load("usable_figure")._label_groups({
        "a": (0.0, 1.0), "b": (1.0, 1.1), "c": (0.5, 0.9),     # one group, a label
        "d": (0.0, 0.01),                                        # far below: its own
        "e": (40.0, 1.0)})                                       # far right: its own
    by_names = {tuple(names): (x, y) for x, y, names in groups}
    assert set(by_names) == {("b", "a", "c"), ("d",), ("e",)}   # top to bottom
    x, y = by_names[("b", "a", "c")]
    assert x == 1.0 and y == pytest.approx((1.0 * 1.1 * 0.9) ** (1 / 3))
