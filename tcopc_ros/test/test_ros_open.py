"""The network opened to nodes we did not write, and to intruders (issue 8, parts 2 and 3).

One ``paper-sine`` run serves several tests: node3 is ``examples/plain_follower.py`` (plain
rclpy, no tcopc_ros import) and node2 is ``std_bridge`` in front of a robot that speaks only
TwistStamped/WrenchStamped, both started here as ``--external`` nodes; once the network is
connected an intruder publishes hostile forces on ``link/node1/force_in`` and
``link/node2/force_in``. Separate short runs check ``--strict-graph`` and ``--only``.
Loopback only, a fresh ROS_DOMAIN_ID per run (rosenv).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosenv import ros_env

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "scripts" / "run_network.py"
HELPERS = Path(__file__).resolve().parent / "helpers"
NS = "/tcopc"


def _popen(cmd: list[str], env: dict, log: Path) -> subprocess.Popen:
    handle = open(log, "wb")  # noqa: SIM115 - closed by the process's end
    return subprocess.Popen([str(c) for c in cmd], env=env, cwd=ROOT, stdout=handle,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _stop(*procs: subprocess.Popen) -> None:
    from tcopc_ros.ros.runner import stop_process

    for proc in procs:
        stop_process(proc, 10.0)


def _wait_line(log: Path, text: str, timeout: float, proc: subprocess.Popen) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    raise AssertionError(f"no '{text}' in {log}:\n{log.read_text(errors='replace')[-3000:]}")


def _runner(out: Path, env: dict, *args: str) -> tuple[subprocess.Popen, Path]:
    log = out.parent / f"{out.name}.runner.log"
    return _popen([sys.executable, RUN_PY, *args, "--out", out, "--quiet",
                   "--connect-timeout", "90"], env, log), log


def _intruder(env: dict, out: Path, seconds: float, *topics: str) -> subprocess.Popen:
    return _popen([sys.executable, HELPERS / "hostile_publisher.py", NS, seconds,
                   out / "intruder.json", *topics], env, out.parent / "intruder.log")


def _analysis(run_dir: Path) -> dict:
    from tcopc_ros.analysis import analyze

    dest = run_dir / "analysis"
    code = analyze([str(run_dir)], dest, figures=False, quiet=True)
    report = json.loads((dest / "report.json").read_text())
    assert code == 0, report["invariants"]["failed"]
    return report


@pytest.fixture(scope="module")
def open_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("open")
    out = base / "run"
    env = ros_env()
    ros = ["--ros-args", "-r", f"__ns:={NS}"]
    # 250 Hz: the project's own processes run at SCHED_FIFO priority (hub, relay, node1,
    # recorder and their DDS threads), at 1 kHz about 1.5 of this machine's 2 cores; the
    # external follower, the bridge, its robot and the intruder are plain normal-priority
    # rclpy processes and would get the rest only (docs/contract.md says so)
    runner, runner_log = _runner(out, env, "--scenario", "paper-sine", "--duration", "5",
                                 "--rate", "250", "--external", "node2,node3")
    follower = _popen([sys.executable, ROOT / "examples" / "plain_follower.py", *ros,
                       "-r", "__node:=node3"], env, base / "follower.log")
    bridge = _popen([sys.executable, "-m", "tcopc_ros.ros.std_bridge", *ros, "-r",
                     "__node:=node2", "-p", "twist_topic:=robot2/cmd_twist",
                     "-p", "wrench_topic:=robot2/wrench",
                     "-p", f"summary_file:={base / 'bridge.json'}"], env, base / "bridge.log")
    robot = _popen([sys.executable, HELPERS / "twist_robot.py", *ros, "-p",
                    "twist_topic:=robot2/cmd_twist", "-p", "wrench_topic:=robot2/wrench"],
                   env, base / "robot.log")
    intruder = None
    try:
        _wait_line(runner_log, "network connected", 120.0, runner)
        intruder = _intruder(env, out, 3.5, "link/node1/force_in", "link/node2/force_in")
        runner.wait(timeout=180)
    finally:
        _stop(*(p for p in (intruder, runner, follower, bridge, robot) if p is not None))
    return {"out": out, "code": runner.returncode, "log": runner_log.read_text(),
            "run": json.loads((out / "run.json").read_text()),
            "hub": json.loads((out / "logs" / "hub.summary.json").read_text()),
            "bridge": json.loads((base / "bridge.json").read_text()),
            "intruder": json.loads((out / "intruder.json").read_text()),
            "report": _analysis(out)}


def test_external_follower_and_std_bridge_join_with_default_parameters(open_run):
    assert open_run["code"] == 0, open_run["log"]
    run, hub = open_run["run"], open_run["hub"]
    assert run["status"] == "completed", run["reason"]
    assert run["external"] == ["node2", "node3"]
    assert "node2" not in run["started_here"] and "node3" not in run["started_here"]
    # forces from both external followers reached the hub. A default-executor rclpy
    # follower costs ~0.3 ms of CPU per message: on a loaded 2-core machine it answers
    # only part of the 1 kHz commands (its depth-10 queue drops the rest), which the
    # relay's log shows and the guarantee does not care about
    received = hub["received_per_link"]
    assert received[0] > 0.9 * hub["steps"], received
    assert min(received[1:]) > 0.1 * hub["steps"], received
    # every command the bridge took was forwarded as a twist; how many it took depends on
    # the load (a plain rclpy loop: over UDP, a full suite's load has left it 81 % of them)
    bridge = open_run["bridge"]
    assert bridge["twists"] <= bridge["commands"] <= bridge["twists"] + bridge["rejected"]
    assert bridge["twists"] > 0.5 * hub["steps"], bridge
    assert open_run["bridge"]["forces"] == open_run["bridge"]["wrenches"] > 0
    report = open_run["report"]
    assert report["invariants"]["hold"], report["invariants"]["failed"]
    # the external links are not observed end to end by the runner (no summary of theirs)
    assert "node3/forward" in run["network"]["unobserved"]


def test_intruder_is_reported_and_none_of_its_samples_is_used(open_run):
    hub, run, report = open_run["hub"], open_run["run"], open_run["report"]
    intruded = {(e["topic"], e["node"]) for e in hub["intrusions"]}
    assert ("link/node1/force_in", "intruder") in intruded, hub["intrusions"]
    assert ("link/node2/force_in", "intruder") in intruded, hub["intrusions"]
    assert hub["sample_sources_checked"] is True
    foreign = hub["foreign_per_link"]
    assert foreign[0] > 100 and foreign[1] > 100 and foreign[2] == 0, foreign
    # the runner and the analysis report it too
    assert run["intrusions"]["total"] >= 2, run["intrusions"]
    assert "WARNING" in open_run["log"] and "unexpected publisher" in open_run["log"]
    section = report["intrusions"]
    assert section["detected"] and section["foreign_samples"]["node1"] == foreign[0]
    assert any("intruder" in r["what"] for r in section["reported"]), section
    # no intruder value was used: the hub's forces never take a value the intruder sent
    from tcopc_ros.wire.bag.recording import read_recording

    rec = read_recording(open_run["out"] / "bag")
    used = rec.state["forces_received"][:, :2].ravel()
    assert not np.isin(np.asarray(open_run["intruder"]["plausible"]), used).any()
    # ... and every force it used is one the relay forwarded on that link (the ±5e5 N
    # never got in; a legitimate force can be large: a non-passive node under a stall)
    fw = rec.relay[(rec.relay[:, 1] == 1) & (rec.relay[:, 6] == 1.0)]
    for i in (0, 1):
        held = rec.state["forces_received"][:, i]
        sent = fw[fw[:, 0] == i, 7]
        assert np.isin(held[held != 0.0], sent).all(), i
    # passivity at every step, recomputed by the analysis
    checks = {c["name"]: c["status"] for c in report["invariants"]["checks"]}
    assert checks["energy_nonnegative"] == "pass"
    assert checks["forces_used_were_received"] == "pass"


def test_strict_graph_holds_the_hub_and_stops_the_run(tmp_path):
    out = tmp_path / "strict"
    env = ros_env()
    runner, log = _runner(out, env, "--scenario", "paper-impulse", "--duration", "20",
                          "--strict-graph")
    intruder = None
    try:
        _wait_line(log, "network connected", 120.0, runner)
        time.sleep(1.0)
        intruder = _intruder(env, out, 3.0, "link/node1/force_in")
        runner.wait(timeout=120)
    finally:
        _stop(*(p for p in (intruder, runner) if p is not None))
    text = log.read_text()
    assert runner.returncode == 3, text
    assert "STOPPED for an intrusion" in text and "Traceback" not in text
    run = json.loads((out / "run.json").read_text())
    hub = json.loads((out / "logs" / "hub.summary.json").read_text())
    assert run["status"] == "intrusion" and hub["status"] == "intrusion"
    assert "intruder" in hub["intrusion_stop"]
    assert 0 < hub["steps"] < hub["steps_planned"]
    # the hub's last word to every follower is y = 0 (the safe state)
    from tcopc_ros.wire.bag.recording import read_recording

    rec = read_recording(out / "bag")
    for i in range(3):
        fwd = rec.relay[(rec.relay[:, 0] == i) & (rec.relay[:, 1] == 0)]
        last = fwd[np.argmax(fwd[:, 2])]
        assert last[7] == 0.0, last
    assert np.all(rec.state["energy"] >= -1e-9)


def test_only_splits_a_run_over_two_runners(tmp_path):
    env = ros_env()
    args = ("--scenario", "paper-impulse", "--duration", "3")
    hub_side, hub_log = _runner(tmp_path / "a", env, *args, "--only", "hub,delay_relay,recorder")
    node_side, node_log = _runner(tmp_path / "b", env, *args, "--only", "node1,node2,node3")
    try:
        hub_side.wait(timeout=180)
        node_side.wait(timeout=60)
    finally:
        _stop(hub_side, node_side)
    assert hub_side.returncode == 0, hub_log.read_text()
    assert node_side.returncode == 0, node_log.read_text()
    a = json.loads((tmp_path / "a" / "run.json").read_text())
    b = json.loads((tmp_path / "b" / "run.json").read_text())
    assert a["status"] == "completed" and b["status"] == "completed", (a["reason"], b["reason"])
    assert a["started_here"] == ["recorder", "delay_relay", "hub"]
    assert b["started_here"] == ["node1", "node2", "node3"]
    assert _analysis(tmp_path / "a")["invariants"]["hold"]


def test_std_bridge_axis_mapping():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import WrenchStamped

    from tcopc_ros.ros.std_bridge import force_from_wrench, twist_from_velocity

    msg = twist_from_velocity([0.5, -2.0], ["linear.y", "angular.z"], "tool0", Time(sec=3))
    assert (msg.twist.linear.y, msg.twist.angular.z, msg.twist.linear.x) == (0.5, -2.0, 0.0)
    assert msg.header.frame_id == "tool0" and msg.header.stamp.sec == 3
    w = WrenchStamped()
    w.wrench.force.y, w.wrench.torque.z = 7.0, -1.5
    assert force_from_wrench(w, ["linear.y", "angular.z"]) == [7.0, -1.5]
