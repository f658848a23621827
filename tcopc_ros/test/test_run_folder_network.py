"""The issue-12 reproduction on the node network: a trace scenario, dof 2, --rate 500.

Both runners complete (the shell runner's report step re-loads the run folder's
scenario); the run folder, copied elsewhere with the original deleted, is analysed with
``tcopc_analyze --compare-sim``; so is its bag moved alone (the traces come from
``run/info``). The offline parts are in test_run_folder.py.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from rosenv import ros_env
from test_run_folder import DELAY_CSV, move, write_trace_scenario

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
RUNNERS = {"py": [sys.executable, str(ROOT / "scripts" / "run_network.py")],
           "sh": ["bash", str(ROOT / "scripts" / "run_network.sh")]}


def _analyze_cmd() -> list[str]:
    exe = shutil.which("tcopc_analyze")
    return [exe] if exe else [sys.executable, "-m", "tcopc_ros.cli.analyze"]


@pytest.fixture(scope="module", params=sorted(RUNNERS))
def moved_run(request, tmp_path_factory):
    base = tmp_path_factory.mktemp(f"travel_{request.param}")
    scenario = write_trace_scenario(base / "src")
    out = base / "run"
    res = subprocess.run([*RUNNERS[request.param], "--scenario", str(scenario), "--rate", "500",
                          "--duration", "1", "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=240, env=ros_env(), cwd=base)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    shutil.rmtree(base / "src")
    return move(out, base / "far" / "run"), res


def test_runner_completes_with_the_traces_in_the_folder(moved_run):
    moved, _res = moved_run
    run = json.loads((moved / "run.json").read_text())
    assert run["status"] == "completed" and run["steps"] == 500, run
    assert (moved / "traces" / "d.csv").read_text() == DELAY_CSV
    params = (moved / "params" / "delay_relay.yaml").read_text()
    assert "traces/d.csv" in params


def _check_report(out: Path) -> None:
    report = json.loads((out / "report.json").read_text())
    assert report["compare_sim"]["signals"]["steps_compared"] == 500
    assert report["run"]["scenario_from"] == "run/info"
    assert report["complete"] is True
    # the hub's final status, read from the recorded /diagnostics (issue 12, item 3)
    assert report["completion"]["hub_final_status"] == "completed"
    assert report["completion"]["hub_final_source"] == "/diagnostics"


def test_moved_folder_compares_with_the_simulator(moved_run, tmp_path):
    """``tcopc_analyze DIR --compare-sim`` on the moved run folder (the command a user types)."""
    moved, _res = moved_run
    out = tmp_path / "analysis"
    res = subprocess.run([*_analyze_cmd(), str(moved), "--out", str(out), "--compare-sim",
                          "--no-figures"], capture_output=True, text=True, timeout=240,
                         env=ros_env())
    assert res.returncode == 0, res.stdout + res.stderr
    _check_report(out)


def test_bag_moved_alone_compares_with_the_simulator(moved_run, tmp_path):
    from tcopc_ros.analysis import analyze

    moved, _res = moved_run
    bag = move(moved / "bag", tmp_path / "bag_alone")
    assert analyze([bag], tmp_path / "analysis", compare_sim=True, figures=False,
                   quiet=True) == 0
    _check_report(tmp_path / "analysis")
