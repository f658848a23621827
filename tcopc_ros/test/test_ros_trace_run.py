"""A trace-scenario network run (dof 2, 500 Hz) by both runners, the Python one watched.

Issue 12, item 1, on the node network: both runners complete with a scenario whose delay
and force traces are relative files next to its YAML (the shell runner's report step
re-loads the run folder's scenario); the run folder, copied elsewhere with the original
files deleted, is analysed with ``tcopc_analyze --compare-sim``; so is its bag moved
alone (the traces come from ``run/info``). The offline parts are in test_run_folder.py.

Issue 11 §3: the Python runner's run (3 s) is watched at once by ``tcopc_monitor``: a
``--once --json`` snapshot taken while it runs, one that waits for the end (its numbers
are checked against the run's own summaries), the live view under a pseudo-terminal (it
must redraw and exit with the run), and an observer that lists the monitor's publishers
in the ROS graph (read-only: none under the run's namespace). The pure parts of the
monitor are in test_monitor.py. One network start serves both, to keep the suite short.
"""

from __future__ import annotations

import json
import os
import pty
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosenv import ros_env
from test_run_folder import DELAY_CSV, move, write_trace_scenario

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
NS = "/tcopc"
RUNNERS = {"py": [sys.executable, str(ROOT / "scripts" / "run_network.py")],
           "sh": ["bash", str(ROOT / "scripts" / "run_network.sh")]}
#: Run length per runner, s (the Python run is long enough for a snapshot while it runs).
DURATION = {"py": 3.0, "sh": 1.0}
OBSERVER = r"""
import json, sys, time
import rclpy
rclpy.init()
node = rclpy.create_node("tcopc_test_observer", start_parameter_services=False,
                         enable_rosout=False)
name = sys.argv[1]
deadline = time.monotonic() + 120
found = None
while time.monotonic() < deadline:
    if (name, "/tcopc") in node.get_node_names_and_namespaces():
        time.sleep(1.0)            # let its endpoints reach the graph
        found = node.get_publisher_names_and_types_by_node(name, "/tcopc")
        break
    time.sleep(0.1)
print(json.dumps(None if found is None else sorted(t for t, _ in found)))
node.destroy_node()
rclpy.shutdown()
"""


def _cli(name: str, module: str) -> list[str]:
    exe = shutil.which(name)
    return [exe] if exe else [sys.executable, "-m", module]


def _read_pty(fd: int, proc: subprocess.Popen, timeout: float) -> bytes:
    out = b""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:     # the other side closed: the monitor exited
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    return out


def _run_watched(cmd: list[str], out: Path, env: dict, cwd: Path) -> tuple:
    """Run ``cmd`` (a runner writing ``out``) while the monitors watch it."""
    mon = [*_cli("tcopc_monitor", "tcopc_ros.ros.monitor"), "--namespace", NS, "--domain",
           env["ROS_DOMAIN_ID"], "--connect-timeout", "120"]
    procs: dict[str, subprocess.Popen] = {}
    master, slave = pty.openpty()
    try:
        procs["end"] = subprocess.Popen([*mon, "--once", "--json", "--wait", "600"],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env)
        procs["live"] = subprocess.Popen(mon, stdin=slave, stdout=slave, stderr=slave, env=env,
                                         close_fds=True)
        os.close(slave)
        procs["observer"] = subprocess.Popen([sys.executable, "-c", OBSERVER,
                                              f"tcopc_monitor_{procs['end'].pid}"],
                                             stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                             text=True, env=env)
        # a snapshot half a second after its first step: started before the run, so that its
        # own start-up (seconds on a loaded machine) is not taken out of a 3 s run
        procs["now"] = subprocess.Popen([*mon, "--once", "--json", "--wait", "0.5"],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env)
        procs["runner"] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                           text=True, env=env, cwd=cwd)
        screen = _read_pty(master, procs["live"], 240)
        results = {name: p.communicate(timeout=240) for name, p in procs.items()
                   if name != "live"}
        procs["live"].wait(timeout=60)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        os.close(master)
    codes = {name: p.returncode for name, p in procs.items()}
    return results, codes, screen.decode("utf-8", "replace")


@pytest.fixture(scope="module", params=sorted(RUNNERS))
def trace_run(request, tmp_path_factory):
    """(moved run folder, runner result, monitor results or None, summaries before the move)."""
    runner = request.param
    base = tmp_path_factory.mktemp(f"travel_{runner}")
    scenario = write_trace_scenario(base / "src")
    out = base / "run"
    cmd = [*RUNNERS[runner], "--scenario", str(scenario), "--rate", "500", "--duration",
           str(DURATION[runner]), "--out", str(out), "--quiet"]
    env = ros_env()
    watched = None
    if runner == "py":
        results, codes, screen = _run_watched(cmd, out, env, base)
        res = subprocess.CompletedProcess(cmd, codes["runner"], *results["runner"])
        watched = (results, codes, screen)
    else:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env, cwd=base)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "Traceback" not in res.stderr
    shutil.rmtree(base / "src")
    return move(out, base / "far" / "run"), runner, watched


# ------------------------------------------------------------ the run folder travels
def test_runner_completes_with_the_traces_in_the_folder(trace_run):
    moved, runner, _watched = trace_run
    run = json.loads((moved / "run.json").read_text())
    steps = int(round(500 * DURATION[runner]))
    assert run["status"] == "completed" and run["steps"] == steps, run
    assert (moved / "traces" / "d.csv").read_text() == DELAY_CSV
    assert "traces/d.csv" in (moved / "params" / "delay_relay.yaml").read_text()


def _check_report(out: Path, runner: str) -> None:
    report = json.loads((out / "report.json").read_text())
    assert report["compare_sim"]["signals"]["steps_compared"] == int(500 * DURATION[runner])
    assert report["run"]["scenario_from"] == "run/info"
    assert report["complete"] is True
    # the hub's final status, read from the recorded /diagnostics (issue 12, item 3)
    assert report["completion"]["hub_final_status"] == "completed"
    assert report["completion"]["hub_final_source"] == "/diagnostics"


def test_moved_folder_compares_with_the_simulator(trace_run, tmp_path):
    """``tcopc_analyze DIR --compare-sim`` on the moved run folder (the command a user types)."""
    moved, runner, _watched = trace_run
    out = tmp_path / "analysis"
    res = subprocess.run([*_cli("tcopc_analyze", "tcopc_ros.cli.analyze"), str(moved), "--out",
                          str(out), "--compare-sim", "--no-figures"], capture_output=True,
                         text=True, timeout=240, env=ros_env())
    assert res.returncode == 0, res.stdout + res.stderr
    _check_report(out, runner)


def test_bag_moved_alone_compares_with_the_simulator(trace_run, tmp_path):
    from tcopc_ros.analysis import analyze

    moved, runner, _watched = trace_run
    bag = move(moved / "bag", tmp_path / "bag_alone")
    assert analyze([bag], tmp_path / "analysis", compare_sim=True, figures=False,
                   quiet=True) == 0
    _check_report(tmp_path / "analysis", runner)


# ------------------------------------------------------------------ tcopc_monitor
@pytest.fixture(scope="module")
def watched(trace_run):
    moved, _runner, watched = trace_run
    return moved, *watched


#: The monitor watches the Python runner's run (the same fixture instance as above).
on_py_run = pytest.mark.parametrize("trace_run", ["py"], indirect=True)


def _snapshot(results, name) -> dict:
    stdout, stderr = results[name]
    lines = [ln for ln in stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, (stdout[-2000:], stderr[-2000:])
    return json.loads(lines[0])


@on_py_run
def test_monitor_snapshot_while_running(watched):
    _moved, results, codes, _screen = watched
    assert codes["now"] == 0, results["now"]
    snap = _snapshot(results, "now")
    assert snap["status"] == "running", snap["status"]
    # "running" is the evidence of a snapshot taken mid-run; on a loaded machine the monitor
    # can discover the hub late, up to its last step before the final status
    assert 0 < snap["hub"]["step"] <= 1500
    assert snap["run"]["node_names"] == ["node1", "node2"] and snap["run"]["dof"] == 2
    assert snap["hub"]["rate_hz"] == pytest.approx(500.0, rel=0.25)


@on_py_run
def test_monitor_final_snapshot_matches_the_runs_summaries(watched):
    moved, results, codes, _screen = watched
    assert codes["end"] == 0, results["end"]
    snap = _snapshot(results, "end")
    hub = json.loads((moved / "logs" / "hub.summary.json").read_text())
    relay = json.loads((moved / "logs" / "delay_relay.summary.json").read_text())
    assert snap["status"] == "completed"
    h = snap["hub"]
    assert h["step"] == hub["steps"] == 1500
    assert h["min_energy"] == pytest.approx(hub["energy_min"], rel=1e-5, abs=1e-12)
    # best effort, from the step it attached at on (the run may start before it subscribes)
    first = snap["messages"]["first_step_seen"]
    assert first is not None and snap["messages"]["hub_state_rows"] >= 0.95 * (hub["steps"] - first)
    assert h["min_energy_observed"] >= hub["energy_min"] - 1e-12
    if snap["messages"]["hub_state_rows"] == hub["steps"]:
        assert h["energy"] == pytest.approx(hub["energy_final"], rel=1e-12, abs=1e-15)
    assert h["rate_hz"] == pytest.approx(hub["ticks_per_s"], rel=0.15)
    assert h["period_p99_ms"] is not None and h["period_p99_ms"] < 50.0
    assert h["rejected_per_link"] == hub["rejected_per_link"]
    for i, (name, link) in enumerate(snap["links"].items()):
        assert link["rejected"] == hub["rejected_per_link"][i]
        assert link["share_prescribed"] == pytest.approx(0.5)          # Q = I, two links
        assert link["dissipated_share"] is None or \
            link["dissipated_share"] == pytest.approx(0.5, abs=1e-6)
        for d, direction in enumerate(("forward", "backward")):
            k = 2 * i + d
            got = link[direction]
            # relay/log is transient local: the monitor gets the rows published before it
            # matched the relay too; it may miss the last batch (and, were the history too
            # short, the samples before it attached: one per step and stream)
            missed = relay["forwarded"][k] - got["forwarded"]
            assert 0 <= missed <= first + 0.1 * hub["rate"], (name, direction, missed, first)
            assert got["stale"] <= relay["stale_dropped"][k], (name, direction)
            assert got["lost"] == relay["fault_lost"][k] == 0
            assert got["delay_ms"] is not None and got["delay_ms"] > 0
    assert {"/tcopc/hub", "/tcopc/delay_relay", "/tcopc/recorder"} <= set(snap["nodes"])


@on_py_run
def test_monitor_live_view_redraws_and_exits_with_the_run(watched):
    _moved, _results, codes, screen = watched
    assert codes["live"] == 0, screen[-3000:]
    assert screen.count("\x1b[H") >= 5, screen[-3000:]       # redrawn a few times a second
    last = screen.rsplit("\x1b[H", 1)[-1]
    assert "status: COMPLETED" in last and "node2" in last, last


@on_py_run
def test_monitor_publishes_nothing_under_the_namespace(watched):
    _moved, results, codes, _screen = watched
    assert codes["observer"] == 0, results["observer"]
    topics = json.loads(results["observer"][0])
    assert topics is not None, "the monitor never appeared in the graph"
    assert not [t for t in topics if t.startswith(NS + "/")], topics


def test_monitor_without_a_run_is_a_one_line_error():
    res = subprocess.run([*_cli("tcopc_monitor", "tcopc_ros.ros.monitor"), "--namespace",
                          "/nobody_here", "--connect-timeout", "2", "--once"],
                         capture_output=True, text=True, timeout=60, env=ros_env())
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tcopc_monitor: error: --namespace: "), lines
