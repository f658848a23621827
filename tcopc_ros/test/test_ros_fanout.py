"""Command fan-out (issue 18, item 3): the hub publishes ``y`` once on ``hub/cmd_out`` and the
relay relays it on every link's ``cmd_in`` — for the controllers whose command is the same on
every link; the per-link path (one ``cmd_out`` per link) stays for the others and for
``--no-fanout``. The node-facing topics are the same either way. Loopback only, a fresh
ROS_DOMAIN_ID per run (rosenv).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosenv import ros_env

from tcopc_ros.errors import ConfigError
from tcopc_ros.wire import topics as T

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "scripts" / "run_network.py"


def _params(**kwargs):
    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.wire.node_params import build_params

    return build_params(load_scenario("paper-impulse"), **kwargs)


def test_fanout_is_on_for_the_same_command_controllers_only():
    assert T.FANOUT_CONTROLLERS == ("tcopc", "tdpa", "none")
    assert all(T.command_fanout_possible(k) for k in T.FANOUT_CONTROLLERS)
    # a kind whose hub messages differ per link (a per-link energy or wave) keeps cmd_out
    assert not T.command_fanout_possible("tdpn") and not T.command_fanout_possible("wave")
    params = _params()
    assert {params[n]["command_fanout"] for n in ("hub", "delay_relay", "recorder")} == {True}
    params = _params(fanout=False)
    assert {params[n]["command_fanout"] for n in ("hub", "delay_relay", "recorder")} == {False}
    with pytest.raises(ConfigError, match="command_fanout"):
        _params(overrides={"hub": {"command_fanout": False}})      # hub and relay disagree
    # the recorder's topics: hub/cmd_out instead of every link's cmd_out
    names = ["node1", "node2"]
    fan = [t for t, _ in T.network_topics(names, links=True, fanout=True)]
    assert T.HUB_CMD in fan and not any(t.endswith("/cmd_out") and t != T.HUB_CMD for t in fan)
    per = [t for t, _ in T.network_topics(names, links=True)]
    assert T.HUB_CMD not in per and T.cmd_out("node2") in per


def _run(out: Path, *extra: str):
    res = subprocess.run([sys.executable, str(RUN_PY), "--scenario", "paper-impulse",
                          "--duration", "1.5", "--record-links", "--out", str(out), "--quiet",
                          *extra], capture_output=True, text=True, timeout=200,
                         env=ros_env(), cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    return json.loads((out / "run.json").read_text())


@pytest.mark.ros
@pytest.mark.parametrize("fanout", [True, False], ids=["fanout", "per-link"])
def test_every_link_gets_every_command_with_and_without_fanout(tmp_path, fanout):
    from tcopc_ros.analysis import analyze
    from tcopc_ros.wire.bag.recording import read_recording

    out = tmp_path / "run"
    run = _run(out, *([] if fanout else ["--no-fanout"]))
    assert run["status"] == "completed" and run["network"]["messages_lost"] == 0
    rec = read_recording(out / "bag")
    ns = rec.info["namespace"].rstrip("/")
    assert rec.info["command_fanout"] is fanout
    steps = rec.steps
    if fanout:
        assert rec.counts[f"{ns}/{T.HUB_CMD}"] == steps
        assert not any(t.endswith("/cmd_out") and not t.endswith(T.HUB_CMD) for t in rec.counts)
    else:
        assert f"{ns}/{T.HUB_CMD}" not in rec.counts
    names = rec.info["node_names"]
    for i, name in enumerate(names):
        if not fanout:
            assert rec.counts[f"{ns}/{T.cmd_out(name)}"] == steps
        # the relay relayed every command on every link, with the hub's value of its step
        fwd = rec.relay[(rec.relay[:, 0] == i) & (rec.relay[:, 1] == 0)]
        assert fwd.shape[0] == steps and np.all(fwd[:, 6] == 1.0)
        np.testing.assert_array_equal(fwd[np.argsort(fwd[:, 2]), 7], rec.state["output"][:, 0])
        assert rec.counts[f"{ns}/{T.cmd_in(name)}"] == steps       # node-facing: unchanged
    # the analysis reads the recorded commands either way (hub/cmd_out for every link)
    dest = out / "analysis"
    assert analyze([str(out)], dest, figures=False, quiet=True) == 0
    report = json.loads((dest / "report.json").read_text())
    checks = {c["name"]: c["status"] for c in report["invariants"]["checks"]}
    assert checks["commands_match_output"] == "pass", report["invariants"]
