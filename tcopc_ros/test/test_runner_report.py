"""The runner's result line and run.json when part of the run was elsewhere (``--only``)."""

from __future__ import annotations

import json

from tcopc_ros.ros.runner import finish, loss_text, network_figures
from tcopc_ros.scenario import load_scenario


def _summaries(out, hub: bool, nodes: bool) -> None:
    logs = out / "logs"
    logs.mkdir(parents=True)
    if hub:
        (logs / "hub.summary.json").write_text(json.dumps({
            "status": "completed", "steps": 1000, "energy_min": 0.0, "ticks_per_s": 1000.0,
            "sent_per_link": 1000, "received_per_link": [1000, 1000, 1000],
            "received_after_end": [0, 0, 0]}))
    (logs / "delay_relay.summary.json").write_text(json.dumps({
        "stale_dropped": [0] * 6, "fault_dropped": [0] * 6}))
    if nodes:
        for n in ("node1", "node2", "node3"):
            (logs / f"{n}.summary.json").write_text(json.dumps({"received": 1000,
                                                                  "published": 1000}))


def test_only_hub_relay_recorder_says_loss_was_not_measured_here(tmp_path, capsys):
    """A runner with --only hub,delay_relay,recorder printed 'loss None %'."""
    _summaries(tmp_path, hub=True, nodes=False)
    sc = load_scenario("paper-impulse")
    code = finish(tmp_path, sc, {"hub": 0, "delay_relay": 0, "recorder": 0}, {}, "", False,
                  7, "/tcopc", "run_network")
    line = capsys.readouterr().out.splitlines()[0]
    assert code == 0
    assert "None" not in line
    assert "loss not measured here (no counts for node1/forward, node1/backward" in line
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["network"]["loss_percent"] is None
    assert len(info["network"]["unobserved"]) == 6


def test_loss_text_of_a_complete_and_a_partial_run(tmp_path):
    _summaries(tmp_path, hub=True, nodes=True)
    fig = network_figures(tmp_path, ["node1", "node2", "node3"])
    assert loss_text(fig) == "loss 0.0 %"
    fig2 = dict(fig, unobserved=["node3/forward", "node3/backward"])
    assert loss_text(fig2) == "loss 0.0 % (not counted here: node3/forward, node3/backward)"
    assert loss_text({"loss_percent": None, "unobserved": []}) == \
        "loss not measured (nothing sent)"
