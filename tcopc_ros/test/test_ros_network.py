"""Multi-process tests of the ROS 2 node network (loopback only, short runs).

Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID.
"""

from __future__ import annotations

import json
import os
import signal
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
RUN_SH = ROOT / "scripts" / "run_network.sh"


def _run(cmd: list[str], timeout: float = 150.0, env: dict | None = None):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          env=env or ros_env(), cwd=ROOT)


def _layout(out: Path) -> set[str]:
    return {str(p.relative_to(out)) for p in out.rglob("*")
            if p.is_file() and "bag" not in p.parts}


@pytest.fixture(scope="module")
def tcopc_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("net") / "tcopc"
    res = _run([sys.executable, str(RUN_PY), "--scenario", "paper-impulse", "--controller",
                "tcopc", "--duration", "2", "--out", str(out), "--quiet"])
    return out, res


def _no_traceback(out: Path) -> None:
    for log in (out / "logs").glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}:\n{text[-2000:]}"


def test_tcopc_impulse_energy_nonnegative_and_settles(tcopc_run):
    from tcopc_ros.wire.bag.recording import read_recording

    out, res = tcopc_run
    assert res.returncode == 0, res.stdout + res.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "completed"
    assert all(c == 0 for c in run["exit_codes"].values()), run["exit_codes"]
    # the default transport is UDP on 127.0.0.1; the processes' /dev/shm files are gone
    assert run["hosts"]["transport_option"] == "udp"
    assert run["shm_files_owned"] > 0 and run["shm_files_left"] == []
    _no_traceback(out)
    rec = read_recording(out / "bag")
    st = rec.state
    steps = st["step"][:, 0]
    assert rec.steps == 2000
    np.testing.assert_array_equal(steps, np.arange(2000))          # every hub step recorded
    energy = st["energy"][:, 0]
    assert np.all(energy >= -1e-9), energy.min()                      # passivity every step
    y = np.abs(st["output"][:, 0])
    assert y.max() > 0.5                                              # the impulse moved the hub
    assert y[-200:].max() < 1e-3 * y.max()                            # ... and it settled
    pos = st["position"][:, 0]
    assert np.ptp(pos[-200:]) < 1e-4                                  # steady position
    assert np.all(st["alpha"] >= 0)
    # the recording loses nothing: every command the hub sent is in relay/log (the lean
    # default recording: no link topics), with its value = the hub's output of that step
    ns = rec.info["namespace"].rstrip("/")
    assert not any(t.startswith(f"{ns}/link/") and not t.endswith(("/follower_state",
                                                                   "/port_state"))
                   for t in rec.counts)
    for i, _name in enumerate(rec.info["node_names"]):
        fwd = rec.relay[(rec.relay[:, 0] == i) & (rec.relay[:, 1] == 0)]
        assert fwd.shape[0] == 2000
        np.testing.assert_array_equal(fwd[np.argsort(fwd[:, 2]), 7], st["output"][:, 0])
    # no loss on one host (issue 18): if this fails, run.json says where (per link and
    # direction) and which process's UDP socket overflowed
    assert run["network"]["messages_lost"] == 0, (run["network"]["links"],
                                                  run.get("udp_sockets"))
    # relay log: every forwarded sample has a target and an actual release time
    relay = rec.relay
    assert relay.shape[0] > 0
    assert np.all(relay[:, 5] - relay[:, 3] >= relay[:, 4] - 1e-6)   # never released early


def test_bag_metadata_and_diagnostics(tcopc_run):
    import yaml

    out, _res = tcopc_run
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/tcopc/hub/state"]["topic_metadata"]["type"] == "std_msgs/msg/Float64MultiArray"
    assert topics["/diagnostics"]["topic_metadata"]["type"] == \
        "diagnostic_msgs/msg/DiagnosticArray"
    assert topics["/diagnostics"]["message_count"] > 0
    summary = json.loads((out / "logs" / "recorder.summary.json").read_text())
    assert summary["messages"] == info["message_count"]


def test_parity_recorded_forces_through_offline_core(tcopc_run):
    """The hub node's core, fed the received-force sequence, equals the offline core exactly."""
    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.sim.simulator import build_network
    from tcopc_ros.wire.bag.recording import read_recording

    out, _res = tcopc_run
    st = read_recording(out / "bag").state
    sc = load_scenario(str(out / "scenario.yaml"))
    hub, *_ = build_network(sc)
    m, dof = len(sc.nodes), sc.dof
    for n in range(st["step"].shape[0]):
        forces = st["forces_received"][n].reshape(m, dof)
        step = hub.step(st["operator_force"][n], forces)
        assert np.array_equal(step.output, st["output"][n]), n
        assert step.energy == st["energy"][n, 0], n
        assert np.array_equal(step.alpha, st["alpha"][n]), n
        assert np.array_equal(step.forces_modified.reshape(-1), st["forces_modified"][n]), n


def test_parity_params_driver_equals_offline_core():
    """Parameters written from a scenario build exactly the offline simulator's core."""
    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.sim.simulator import build_network
    from tcopc_ros.wire.hub_driver import HubDriver
    from tcopc_ros.wire.node_params import scenario_to_params
    from tcopc_ros.wire.topics import decode_state

    rng = np.random.default_rng(3)
    for name, q, compiled in (("paper-impulse", None, False), ("paper-sine", [1.0, 1e-4, 1.0],
                                                               False),
                              ("paper-sine", None, True)):
        sc = load_scenario(name)
        if q is not None:
            sc = sc.with_overrides(q=q)
        # the node's plain-Python step (the default) and its compiled one: the offline bits
        driver = HubDriver(dict(scenario_to_params(sc)["hub"], compiled_step=compiled))
        assert driver.core.compiled == compiled
        hub, *_ = build_network(sc)
        f_op = sc.operator_input.forces(3000, sc.dt)
        for n in range(3000):
            forces = rng.normal(0.0, 5.0, (3, 1))
            forces[rng.random(3) < 0.2] = np.nan          # lost samples are held
            fresh = np.isfinite(forces[:, 0]).astype(float)
            vector = driver.step(n, forces.copy(), fresh, 0.0)
            assert vector.shape == (driver.size,)
            state = decode_state(vector, 3, 1)
            ref = hub.step(np.array([f_op[n]]), forces.copy())
            assert np.array_equal(state["output"], ref.output)
            assert state["energy"][0] == ref.energy
            assert np.array_equal(state["alpha"], ref.alpha)
            assert np.array_equal(state["forces_received"], ref.forces_received.reshape(-1))
            assert np.array_equal(state["forces_modified"], ref.forces_modified.reshape(-1))
            assert np.array_equal(state["dissipated"], ref.dissipated)
            assert np.array_equal(state["position"], hub.position)
            assert state["hub_energy"][0] == ref.hub_energy
            assert state["operator_work"][0] == ref.operator_work
            assert state["energy_uncontrolled"][0] == ref.energy_uncontrolled
            assert np.array_equal(state["fresh"], fresh)


def test_no_controller_diverges_reported_and_clean(tmp_path):
    out = tmp_path / "none"
    res = _run([sys.executable, str(RUN_PY), "--scenario", "paper-impulse", "--controller",
                "none", "--duration", "3", "--out", str(out), "--quiet"])
    assert res.returncode == 0, res.stdout + res.stderr
    assert "DIVERGED" in res.stdout
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "diverged" and run["diverged"]
    assert run["shm_files_left"] == []          # every exit path cleans up
    assert run["diverged_step"] is not None and run["diverged_step"] < 3000
    assert all(c == 0 for c in run["exit_codes"].values()), run["exit_codes"]
    _no_traceback(out)
    assert "DIVERGED" in (out / "logs" / "hub.log").read_text()
    from tcopc_ros.wire.bag.recording import read_recording

    rec = read_recording(out / "bag")
    assert rec.state["diverged"][-1, 0] == 1.0
    assert rec.steps == run["diverged_step"] + 1


def test_shell_runner_same_layout_equivalent_run(tmp_path, tcopc_run):
    py_out, py_res = tcopc_run
    assert py_res.returncode == 0
    out = tmp_path / "sh"
    res = _run(["bash", str(RUN_SH), "--scenario", "paper-impulse", "--controller", "tcopc",
                "--duration", "2", "--out", str(out), "--quiet"])
    assert res.returncode == 0, res.stdout + res.stderr
    assert _layout(out) == _layout(py_out)
    assert sorted(p.name for p in (out / "bag").iterdir()) == \
        sorted(p.name for p in (py_out / "bag").iterdir())
    a = json.loads((py_out / "run.json").read_text())
    b = json.loads((out / "run.json").read_text())
    for key in ("status", "steps", "scenario", "controller", "q", "duration", "rate"):
        assert a[key] == b[key], key
    assert b["runner"] == "run_network.sh"
    for f in (out / "params").iterdir():   # the same parameters except the output paths
        assert f.read_text().replace(str(out), "X") == \
            (py_out / "params" / f.name).read_text().replace(str(py_out), "X")
    from tcopc_ros.wire.bag.recording import read_recording

    sa, sb = read_recording(py_out / "bag").state, read_recording(out / "bag").state
    assert np.all(sb["energy"] >= -1e-9)
    # before the first delayed force arrives both runs are the same deterministic response
    np.testing.assert_array_equal(sa["output"][:15], sb["output"][:15])
    assert np.abs(sb["output"][-200:]).max() < 1e-3


def test_hub_rejects_bad_messages_without_crashing(tmp_path):
    """NaN, Inf, wrong length, garbage bytes: counted, logged, treated as lost; no crash."""
    env = ros_env()
    hub = subprocess.Popen(
        [sys.executable, "-m", "tcopc_ros.ros.hub_node", "--ros-args", "-r", "__ns:=/badtest",
         "-p", "node_names:=[n1]", "-p", "q:=[1.0]", "-p", "wait_for_graph:=false",
         "-p", "duration:=3.0", "-p", "start_delay:=0.0", "-p", "drain_time:=0.0",
         "-p", "relay_name:=bad_sender",   # the sender plays the relay: its samples count
         "-p", f"summary_file:={tmp_path / 'hub.json'}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    sender = r"""
import time, rclpy
from std_msgs.msg import Float64MultiArray
from tcopc_ros.wire.cdr import encode_f64
rclpy.init()
n = rclpy.create_node('bad_sender', namespace='/badtest')
from tcopc_ros.ros.qos import qos
pub = n.create_publisher(Float64MultiArray, 'link/n1/force_in', qos('stream'))
end = time.time() + 15
while pub.get_subscription_count() < 1 and time.time() < end:
    time.sleep(0.05)
time.sleep(0.5)
for payload in [encode_f64([float('nan')]), encode_f64([float('inf')]), encode_f64([1.0, 2.0]),
                b'\x00\x01\x00\x00\xff\xff\xff\xff', encode_f64([]), encode_f64([2.0])] * 5:
    pub.publish(payload)
    time.sleep(0.01)
time.sleep(0.5)
"""
    snd = subprocess.run([sys.executable, "-c", sender], env=env, timeout=60,
                         capture_output=True, text=True)
    out, _ = hub.communicate(timeout=60)
    assert snd.returncode == 0, snd.stderr
    assert hub.returncode == 0, out
    assert "Traceback" not in out
    summary = json.loads((tmp_path / "hub.json").read_text())
    assert summary["status"] == "completed"
    assert summary["rejected_per_link"][0] == 25, summary          # 5 bad kinds x 5
    assert summary["received_per_link"][0] == 30
    assert summary["energy_min"] >= -1e-9
    assert "rejected force" in out


def test_config_errors_one_line_nonzero(tmp_path):
    res = _run([sys.executable, "-m", "tcopc_ros.ros.hub_node", "--ros-args",
                "-p", "node_names:=[a,b]", "-p", "q:=[1.0, 2.0, 3.0]"], timeout=60)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in res.stderr and len(lines) == 1, res.stderr
    assert "q" in lines[0] and "expected" in lines[0]
    res = _run([sys.executable, "-m", "tcopc_ros.ros.hub_node", "--ros-args",
                "-p", "node_names:=[a]", "-p", "controller:=bogus"], timeout=60)
    assert res.returncode == 2 and "controller" in res.stderr and "Traceback" not in res.stderr
    res = _run([sys.executable, str(RUN_PY), "--q", "1,2", "--out", str(tmp_path / "x")],
               timeout=60)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and "controller.q" in res.stderr
    res = _run(["bash", str(RUN_SH), "--scenario", "nope", "--out", str(tmp_path / "y")],
               timeout=60)
    assert res.returncode == 2 and "scenario" in res.stderr and "Traceback" not in res.stderr


def test_recorder_closes_bag_on_sigterm(tmp_path):
    env = ros_env()
    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tcopc_ros.ros.recorder", "--ros-args", "-r", "__ns:=/rectest",
         "-p", "node_names:=[a]", "-p", f"bag_path:={bag}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    deadline = time.time() + 60
    while not (bag / "bag.mcap").exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert "Traceback" not in out
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        assert any(c.topic == "/rectest/hub/state" for c in reader.connections)


def _pids_with(text: str) -> list[int]:
    """PIDs of processes whose command line contains ``text`` (read from /proc; no pkill)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmdline:
                pids.append(int(entry.name))
    return pids


def _alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` that still exist (not zombies)."""
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state != "Z":
            out.append(pid)
    return sorted(set(out))


def _descendants(pid: int) -> list[int]:
    """``pid`` and every live process below it (parent links read from /proc)."""
    parent = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            parent[int(entry.name)] = int(stat[1])
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        found.append(p)
        todo += [c for c, pp in parent.items() if pp == p]
    return found


@pytest.mark.parametrize("runner", ["py", "sh"])
def test_nodes_exit_when_the_runner_is_killed(tmp_path, runner):
    """A runner killed with SIGKILL (no chance to clean up) leaves no orphaned nodes, and
    what it had in /dev/shm itself (its graph check's participant) can be removed after it."""
    from tcopc_ros.ros.shmclean import ShmTracker

    shm = ShmTracker()
    out = tmp_path / f"killed-{runner}"
    cmd = ([sys.executable, str(RUN_PY)] if runner == "py" else ["bash", str(RUN_SH)]) + [
        "--scenario", "paper-impulse", "--duration", "60", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=ros_env(),
                            cwd=ROOT, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (out / "logs" / "hub.log").exists():
            time.sleep(0.2)
        while time.time() < deadline and "running" not in (out / "logs" / "hub.log").read_text():
            assert proc.poll() is None, proc.stdout.read()
            time.sleep(0.2)
        assert len(_pids_with(str(out / "params"))) == 6     # every node is up and running
        family = _descendants(proc.pid)[1:]      # nodes, and the shell runner's graph check
        shm.track([proc.pid, *family])
    finally:
        proc.kill()
        proc.wait(timeout=30)
    deadline = time.time() + 30
    while time.time() < deadline and (_pids_with(str(out / "params")) or _alive(family)):
        time.sleep(0.5)
    left = _pids_with(str(out / "params")) + _alive(family)
    for pid in set(left):       # clean up what a failure left behind, by PID
        os.kill(pid, signal.SIGKILL)
    assert not left, f"orphaned processes: {left}"
    # the runner (and the shell runner's graph check) were killed: their files stay behind
    # until someone removes them; the nodes, which exited themselves, took theirs along
    shm.cleanup()
    assert shm.seen and shm.leftovers() == [], shm.leftovers()
