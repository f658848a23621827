"""The benchmark's own pieces: run folders, the platform probe and its window, /proc/stat."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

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
