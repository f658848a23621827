"""``tcopc_monitor`` attached to a real run (``scripts/run_network.py``, loopback only).

One short run (paper-sine, 500 Hz, 3 s) watched at once by: a ``--once --json`` snapshot
taken while it runs, one that waits for the end (its numbers are checked against the
run's own summaries), the live view under a pseudo-terminal (it must redraw and exit
with the run), and an observer that lists the monitor's publishers in the ROS graph
(read-only: none under the run's namespace).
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

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
NS = "/tcopc"
OBSERVER = r"""
import json, sys, time
import rclpy
rclpy.init()
node = rclpy.create_node("tcopc_test_observer", start_parameter_services=False,
                         enable_rosout=False)
name = sys.argv[1]
deadline = time.monotonic() + 90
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


def _monitor_cmd() -> list[str]:
    exe = shutil.which("tcopc_monitor")
    return [exe] if exe else [sys.executable, "-m", "tcopc_ros.ros.monitor"]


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


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    out = tmp_path_factory.mktemp("monitor") / "run"
    env = ros_env()
    domain = env["ROS_DOMAIN_ID"]
    mon = [*_monitor_cmd(), "--namespace", NS, "--domain", domain, "--connect-timeout", "120"]
    procs = {}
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
        runner = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "run_network.py"),
                                   "--scenario", "paper-sine", "--rate", "500", "--duration", "3",
                                   "--out", str(out), "--quiet"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=env)
        procs["runner"] = runner
        # a snapshot while the run goes on
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (out / "bag").exists():
            time.sleep(0.2)
        procs["now"] = subprocess.Popen([*mon, "--once", "--json", "--wait", "1"],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env)
        screen = _read_pty(master, procs["live"], 240)
        results = {name: p.communicate(timeout=240) for name, p in procs.items()
                   if name != "live"}
        live_code = procs["live"].wait(timeout=60)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        os.close(master)
    codes = {name: p.returncode for name, p in procs.items()}
    assert codes["runner"] == 0, results["runner"]
    return out, results, codes, screen.decode("utf-8", "replace"), live_code


def _snapshot(results, name) -> dict:
    stdout, stderr = results[name]
    lines = [ln for ln in stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, (stdout[-2000:], stderr[-2000:])
    return json.loads(lines[0])


def test_snapshot_while_running(watched):
    _out, results, codes, _screen, _live = watched
    assert codes["now"] == 0, results["now"]
    snap = _snapshot(results, "now")
    assert snap["status"] == "running", snap["status"]
    assert 0 < snap["hub"]["step"] < 1500
    assert snap["run"]["node_names"] == ["node1", "node2", "node3"]
    assert snap["hub"]["rate_hz"] == pytest.approx(500.0, rel=0.2)


def test_final_snapshot_matches_the_runs_summaries(watched):
    out, results, codes, _screen, _live = watched
    assert codes["end"] == 0, results["end"]
    snap = _snapshot(results, "end")
    hub = json.loads((out / "logs" / "hub.summary.json").read_text())
    relay = json.loads((out / "logs" / "delay_relay.summary.json").read_text())
    assert snap["status"] == "completed"
    h = snap["hub"]
    assert h["step"] == hub["steps"] == 1500
    assert h["min_energy"] == pytest.approx(hub["energy_min"], rel=1e-5, abs=1e-12)
    assert snap["messages"]["hub_state_rows"] >= 0.95 * hub["steps"]   # best effort
    assert h["min_energy_observed"] >= hub["energy_min"] - 1e-12
    assert h["rate_hz"] == pytest.approx(hub["ticks_per_s"], rel=0.1)
    assert h["period_p99_ms"] is not None and h["period_p99_ms"] < 50.0
    assert h["rejected_per_link"] == hub["rejected_per_link"]
    for i, (name, link) in enumerate(snap["links"].items()):
        assert link["rejected"] == hub["rejected_per_link"][i]
        assert link["dissipated_share"] is None or \
            link["dissipated_share"] == pytest.approx(1 / 3, abs=1e-6)
        assert link["share_prescribed"] == pytest.approx(1 / 3)
        for d, direction in enumerate(("forward", "backward")):
            k = 2 * i + d
            got = link[direction]
            assert got["forwarded"] == relay["forwarded"][k], (name, direction)
            assert got["stale"] == relay["stale_dropped"][k], (name, direction)
            assert got["lost"] == relay["fault_lost"][k] == 0
            assert got["delay_ms"] is not None and got["delay_ms"] > 0
    assert snap["intrusions"] == {} or all(isinstance(v, dict)
                                           for v in snap["intrusions"].values())
    assert {"/tcopc/hub", "/tcopc/delay_relay", "/tcopc/recorder"} <= set(snap["nodes"])


def test_live_view_redraws_and_exits_with_the_run(watched):
    _out, _results, _codes, screen, live_code = watched
    assert live_code == 0, screen[-3000:]
    assert screen.count("\x1b[H") >= 5, screen[-3000:]       # redrawn a few times a second
    last = screen.rsplit("\x1b[H", 1)[-1]
    assert "status: COMPLETED" in last and "node3" in last, last


def test_monitor_publishes_nothing_under_the_namespace(watched):
    _out, results, codes, _screen, _live = watched
    assert codes["observer"] == 0, results["observer"]
    topics = json.loads(results["observer"][0])
    assert topics is not None, "the monitor never appeared in the graph"
    assert not [t for t in topics if t.startswith(NS + "/")], topics


def test_no_run_is_a_one_line_error():
    env = ros_env()
    res = subprocess.run([*_monitor_cmd(), "--namespace", "/nobody_here", "--connect-timeout",
                          "2", "--once"], capture_output=True, text=True, timeout=60, env=env)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tcopc_monitor: error: --namespace: "), lines
