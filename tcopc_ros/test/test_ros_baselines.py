"""The decentralized baselines (tdpn, wave) on the ROS 2 node network (loopback, short runs).

Each run: paper-sine's input and delays with three passive nodes, M = 3, 2 s at 1 kHz; the
analysis recomputes each baseline's own statement from the bag. Plus a parity test (the
recorded hub values = the offline core replayed with the recorded held messages) and the
width validation of both ends.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosenv import ros_env

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "scripts" / "run_network.py"

SCENARIO = """\
name: passive-sine-{kind}
dt: 0.001
duration: 2.0
dof: 1
hub:
  model: "s/(0.5*s^2 + 15*s + 1)"
  xi: auto
input:
  type: sine
  gain: 20.0
  omegas: [3.141592653589793, 1.5707963267948966]
controller:
  kind: {kind}
  solver: exact
  q: [1, 1, 1]
  {extra}
nodes:
  - name: node1
    impedance: "10*s + 5 + 400/s"
    delay: {{type: sinusoid, a: 0.05, amplitude: 0.25, omega: 20.0, split: 0.5}}
  - name: node2
    impedance: "10*s + 5 + 400/s"
    delay: {{type: sinusoid, a: 0.10, amplitude: 0.25, omega: 20.0, split: 0.5}}
  - name: node3
    impedance: "20*s + 10 + 800/s"
    delay: {{type: sinusoid, a: 0.15, amplitude: 0.25, omega: 20.0, split: 0.5}}
"""


def _network_run(tmp: Path, kind: str, extra: str = "") -> tuple[Path, dict, int]:
    from tcopc_ros.analysis import analyze

    scenario = tmp / f"{kind}.yaml"
    scenario.write_text(SCENARIO.format(kind=kind, extra=extra), encoding="utf-8")
    out = tmp / kind
    res = subprocess.run([sys.executable, str(RUN_PY), "--scenario", str(scenario), "--out",
                          str(out), "--quiet"], capture_output=True, text=True, timeout=180,
                         env=ros_env(), cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    for log in (out / "logs").glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}:\n{text[-2000:]}"
    code = analyze([out], out / "analysis", figures=False, quiet=True)
    report = json.loads((out / "analysis" / "report.json").read_text())
    return out, report, code


@pytest.fixture(scope="module")
def tdpn_run(tmp_path_factory):
    return _network_run(tmp_path_factory.mktemp("tdpn"), "tdpn")


@pytest.fixture(scope="module")
def wave_run(tmp_path_factory):
    return _network_run(tmp_path_factory.mktemp("wave"), "wave", "wave_impedance: [10, 20, 5]")


def _checks(report: dict) -> dict[str, dict]:
    return {c["name"]: c for c in report["invariants"]["checks"]}


def _common(out: Path, report: dict, code: int, kind: str) -> None:
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "completed" and run["controller"] == kind
    assert code in (0, 3) and report["invariants"]["hold"], report["invariants"]["failed"]
    assert report["steps"] == 2000
    info_messages = report["ports"]["messages"]
    assert info_messages["width"] == 2 and info_messages["energy_element"]["index"] == 1
    assert report["ports"]["port_state_links"] == ["node1", "node2", "node3"]
    for name in ("node1", "node2", "node3"):
        node = json.loads((out / "logs" / f"{name}.summary.json").read_text())
        assert node["rejected"] == 0 and node["published"] > 1900, node
        assert node["port"]["controller"] == kind and node["port"]["message_width"] == 2
    hub = json.loads((out / "logs" / "hub.summary.json").read_text())
    assert sum(hub["rejected_per_link"]) == 0
    checks = _checks(report)
    assert checks["channel_passive"]["status"] == "pass", checks["channel_passive"]
    assert report["channel_passive"] is True
    assert min(report["channel_energy_min"]) >= -checks["channel_passive"]["tolerance"]
    assert checks["energy_matches_report"]["status"] == "pass"
    # the relay logged the whole message (signal and energy element) of every sample
    from tcopc_ros.wire.bag.recording import read_recording

    rec = read_recording(out / "bag")
    assert rec.relay.shape[1] == 7 + 2
    assert np.all(np.isfinite(rec.relay[rec.relay[:, 6] == 1.0, 7:9]))


def test_tdpn_network_run_channel_and_observers(tdpn_run):
    out, report, code = tdpn_run
    _common(out, report, code, "tdpn")
    checks = _checks(report)
    for name in ("tdpn_hub_observer", "tdpn_node_observer"):
        assert checks[name]["status"] == "pass", checks[name]
    tol = checks["tdpn_hub_observer"]["tolerance"]
    assert min(report["ports"]["tdpn_hub_observer_min"].values()) >= -tol
    assert min(report["ports"]["tdpn_node_observer_min"].values()) >= -tol
    # the channels started from their reserve (E_0 = 0.01 J at each end, the default): energy
    # flowed, and no channel went below the -2 E_0 it may start with
    assert any(e != 0.0 for e in report["ports"]["channel_energy_final"].values())
    assert min(report["ports"]["channel_energy_min"].values()) >= -0.02 - tol
    assert report["ports"]["messages"]["tdpn_reserve"] == 0.01
    # the link messages are y / force with the energy element: the plain checks apply
    assert checks["commands_match_output"]["status"] in ("pass", "skipped")
    assert checks["forces_used_were_received"]["status"] in ("pass", "skipped")


def test_wave_network_run_channel_and_wave_energies(wave_run):
    out, report, code = wave_run
    _common(out, report, code, "wave")
    checks = _checks(report)
    assert checks["wave_energy"]["status"] == "pass", checks["wave_energy"]
    assert report["ports"]["messages"]["wave_impedance"] == [10.0, 20.0, 5.0]
    # energy did flow through every channel and the hub moved
    assert all(e > 0.0 for e in report["ports"]["channel_energy_final"].values())
    assert report["hub_speed_peak"] > 0.1
    assert checks["alpha_nonnegative"]["status"] == "pass"


@pytest.mark.parametrize("fixture", ["tdpn_run", "wave_run"])
def test_parity_recorded_messages_through_offline_core(fixture, request):
    """The hub node's core, fed the held messages it recorded, equals the offline core."""
    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.sim.simulator import build_network
    from tcopc_ros.wire.bag.recording import read_recording

    out, _report, _code = request.getfixturevalue(fixture)
    st = read_recording(out / "bag").state
    sc = load_scenario(str(out / "scenario.yaml"))
    hub, *_ = build_network(sc)
    m, dof = len(sc.nodes), sc.dof
    assert hub.message_width == dof + 1
    for n in range(st["step"].shape[0]):
        rows = np.column_stack([st["port_held"][n].reshape(m, dof), st["port_received"][n]])
        step = hub.step(st["operator_force"][n], rows)
        assert np.array_equal(step.output, st["output"][n]), n
        assert step.energy == st["energy"][n, 0], n
        assert np.array_equal(step.alpha, st["alpha"][n]), n
        assert np.array_equal(step.forces_received.reshape(-1), st["forces_received"][n]), n
        assert np.array_equal(step.forces_modified.reshape(-1), st["forces_modified"][n]), n
        assert np.array_equal(step.dissipated, st["dissipated"][n]), n
        sent = [message[dof] for message in hub.outgoing()]
        assert np.array_equal(sent, st["port_sent"][n]), n


def test_node_end_rejects_wrong_widths_and_keeps_its_port():
    """remote_node's per-command path: a message of the wrong width never steps the model."""
    from tcopc_ros.core.remote import RemoteNode, RemoteNodeModel
    from tcopc_ros.wire.cdr import decode_values, encode_f64
    from tcopc_ros.wire.node_port import NodeEnd

    for kind in ("tdpn", "wave", "tcopc"):
        core = RemoteNode(RemoteNodeModel("n1", "10*s + 5 + 400/s", 100.0), 0.001)
        end = NodeEnd(core, kind, 10.0)
        width = 2 if kind != "tcopc" else 1
        good = encode_f64([0.1, 1.0][:width])
        bad = [encode_f64([0.1, 1.0, 2.0][:3 if width == 2 else 2]), encode_f64([]),
               encode_f64([0.1] if width == 2 else [0.1, 0.0]), encode_f64([math.nan] * width),
               encode_f64([1e9] + [0.0] * (width - 1)), b"\x00\x01\x00\x00\xff\xff"]
        for payload in bad:
            state = core.state.copy()
            reply, why = end.handle(payload, 1e6)
            assert reply is None and why, (kind, why)
            assert np.array_equal(core.state, state)        # not stepped
        reply, why = end.handle(good, 1e6)
        assert why is None and len(decode_values(reply)) == width
        assert len(end.last_row) == 2 + 2
    # the energy element is not bounded by the command limit, only required finite
    core = RemoteNode(RemoteNodeModel("n1", "10*s + 5 + 400/s", 100.0), 0.001)
    end = NodeEnd(core, "tdpn")
    reply, why = end.handle(encode_f64([0.1, 5e7]), 1e6)
    assert why is None and end.port.scale == 1.0


def test_hub_rejects_wrong_width_messages_in_a_tdpn_run(tmp_path):
    """A tdpn hub counts and logs messages of the wrong width; the good ones are used."""
    env = ros_env()
    hub = subprocess.Popen(
        [sys.executable, "-m", "tcopc_ros.ros.hub_node", "--ros-args", "-r", "__ns:=/badwidth",
         "-p", "node_names:=[n1]", "-p", "q:=[1.0]", "-p", "controller:=tdpn",
         "-p", "wait_for_graph:=false", "-p", "duration:=8.0", "-p", "start_delay:=0.0",
         "-p", "drain_time:=0.0", "-p", "relay_name:=bad_sender",
         "-p", f"summary_file:={tmp_path / 'hub.json'}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    sender = r"""
import time, rclpy
from std_msgs.msg import Float64MultiArray
from tcopc_ros.wire.cdr import encode_f64
rclpy.init()
n = rclpy.create_node('bad_sender', namespace='/badwidth')
from tcopc_ros.ros.qos import qos
pub = n.create_publisher(Float64MultiArray, 'link/n1/force_in', qos('stream'))
end = time.time() + 15
while pub.get_subscription_count() < 1 and time.time() < end:
    time.sleep(0.05)
time.sleep(0.5)
for payload in [encode_f64([2.0]), encode_f64([2.0, 1.0, 0.5]), encode_f64([2.0, float('nan')]),
                encode_f64([]), encode_f64([2.0, 1.0])] * 5:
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
    assert summary["received_per_link"][0] == 25
    assert summary["rejected_per_link"][0] == 20, summary          # 4 bad kinds x 5
    assert summary["fresh_per_link"][0] >= 1                        # the good ones were used
    assert "wrong length 1 (expected 2)" in out and "rejected force" in out
    assert out.count("rejected force") < 20                          # throttled
