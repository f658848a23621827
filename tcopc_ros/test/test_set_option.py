"""``--set``: one reading for the runners, ``tcopc_sim`` and ``tcopc_study``; unknown keys.

Issue 19: ``tcopc_sim`` and ``tcopc_study`` lacked the runners' ``--set``; an unknown
scenario key said ``got 'an unknown key'`` instead of the key that was given. The bad-input
matrix (test_bad_input.py) has the one-line/exit-2 cases; here the behaviour.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from tcopc_ros.cli import sim as sim_cli
from tcopc_ros.cli import study as study_cli
from tcopc_ros.cli.scenario_set import apply_scenario_set
from tcopc_ros.errors import ConfigError, UnknownKeyError
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.wire.node_params import parse_param_overrides
from tcopc_ros.wire.set_items import parse_set_items

UNKNOWN = ("hub.max_force: unknown key; expected one of damping, force_max, mass, model, "
           "model_error, model_error_bound, stiffness, velocity_noise, velocity_resolution, xi, "
           "got 'max_force'")


def test_unknown_scenario_key_names_the_key():
    raw = load_scenario("paper-impulse").source
    raw = {**raw, "hub": {**raw["hub"], "max_force": 100}}
    with pytest.raises(UnknownKeyError) as info:
        parse_scenario(raw)
    assert str(info.value) == UNKNOWN
    assert info.value.field == "hub.max_force" and info.value.actual == "max_force"
    # re-raised under a longer name with the same actual: still says "unknown key"
    again = ConfigError(f"base: {info.value.field}", info.value.expected, info.value.actual)
    assert str(again) == "base: " + UNKNOWN


def test_unknown_key_of_a_node_and_at_the_top():
    raw = load_scenario("paper-impulse").source
    nodes = [dict(n) for n in raw["nodes"]]
    nodes[1]["impedence"] = "s"
    with pytest.raises(ConfigError, match=r"^nodes\[1\]\.impedence: unknown key; expected one "
                                          r"of .*impedance.*, got 'impedence'$"):
        parse_scenario({**raw, "nodes": nodes})
    with pytest.raises(ConfigError, match=r"^durration: unknown key; expected one of "
                                          r".*duration.*, got 'durration'$"):
        parse_scenario({**raw, "durration": 3})


def test_set_items_read_values_as_yaml():
    assert parse_set_items(["a.b=1e-3", "c=[1, 2]", "d=true", "e=text=x"], "F") == [
        ("a.b", 0.001), ("c", [1, 2]), ("d", True), ("e", "text=x")]
    with pytest.raises(ConfigError, match=r"^--set: expected F, got 'novalue'$"):
        parse_set_items(["novalue"], "F")
    with pytest.raises(ConfigError, match=r"^--set a: expected a YAML scalar or list"):
        parse_set_items(["a=[1,"], "F")


def test_runner_overrides_read_as_before():
    """The runners' parse_param_overrides reads through parse_set_items: same values, same
    errors as before the move."""
    assert parse_param_overrides(["hub.rate=500", "hub.q=[1, 2]", "node1.impedance=s + 1",
                                  "delay_relay.delay.node1.a=0.2"]) == {
        "hub": {"rate": 500, "q": [1, 2]}, "node1": {"impedance": "s + 1"},
        "delay_relay": {"delay.node1.a": 0.2}}
    for item, text in (("hub", "--set: expected NODE.PARAM=VALUE (e.g. hub.rate=500), got "
                               "'hub'"),
                       ("rate=5", "--set: expected NODE.PARAM=VALUE (e.g. hub.rate=500), got "
                                  "'rate=5'"),
                       ("hub.q=[1,", "--set hub.q: expected a YAML scalar or list as the value, "
                                     "got '[1,'"),
                       ("hub.q={a: 1}", "--set hub.q: expected a scalar or a list of scalars of "
                                        "one type, got '{a: 1}'")):
        with pytest.raises(ConfigError) as info:
            parse_param_overrides([item])
        assert str(info.value) == text


def test_scenario_set_applies_paths_and_validates():
    sc = apply_scenario_set(load_scenario("paper-impulse"),
                            ["input.magnitude=2", "controller.q[1]=1e-4",
                             "nodes[*].follower_bandwidth=50", "hub.xi=10"])
    assert sc.source["input"]["magnitude"] == 2
    assert sc.controller.q[1, 1] == pytest.approx(1e-4)
    assert [n.model.follower_bandwidth for n in sc.nodes] == [50.0, 50.0, 50.0]
    assert sc.xi == 10.0
    with pytest.raises(ConfigError) as info:
        apply_scenario_set(load_scenario("paper-impulse"), ["hub.max_force=100"])
    assert str(info.value) == "--set " + UNKNOWN
    with pytest.raises(ConfigError, match=r"^--set nodes\[0\]\.delay\.a: expected a number"):
        apply_scenario_set(load_scenario("paper-impulse"), ["nodes[*].delay.a=-1"])
    # an error elsewhere is not blamed on the --set
    with pytest.raises(ConfigError, match=r"^hub: expected either 'model' or"):
        apply_scenario_set(load_scenario("paper-impulse"), ["hub.damping=20"])


def test_tcopc_sim_set(tmp_path):
    out = tmp_path / "run"
    assert sim_cli.main(["--scenario", "paper-impulse", "--duration", "0.05", "--no-figures",
                         "--set", "input.magnitude=2", "--set", "controller.q=[1, 2, 1]",
                         "--q", "1,1e-4,1", "--out", str(out)]) == 0
    ran = yaml.safe_load((out / "scenario.yaml").read_text())
    assert ran["input"]["magnitude"] == 2
    assert ran["controller"]["q"] == [1.0, 1e-4, 1.0]           # --q wins over --set
    summary = json.loads((out / "summary.json").read_text())
    base = tmp_path / "base"
    assert sim_cli.main(["--scenario", "paper-impulse", "--duration", "0.05", "--no-figures",
                         "--q", "1,1e-4,1", "--out", str(base)]) == 0
    # twice the impulse: twice the peak speed (a linear system)
    before = json.loads((base / "summary.json").read_text())
    assert summary["hub_speed_peak"] == pytest.approx(2 * before["hub_speed_peak"], rel=1e-9)


def test_tcopc_sim_bad_set_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as info:
        sim_cli.main(["--scenario", "paper-impulse", "--set", "hub.max_force=100",
                      "--out", str(out)])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["tcopc_sim: error: --set " + UNKNOWN]
    assert not out.exists()


def _study(folder: Path) -> Path:
    path = folder / "tiny.yaml"
    path.write_text("name: tiny\nbase: paper-impulse\nset:\n  duration: 0.05\n  hub.xi: 12\n"
                    "runs: 2\nseed: 1\nvary:\n  nodes[*].delay.a: {uniform: [0.01, 0.05]}\n",
                    encoding="utf-8")
    return path


def test_tcopc_study_set_adds_to_the_study_set(tmp_path):
    out = tmp_path / "out"
    code = study_cli.main(["--study", str(_study(tmp_path)), "--out", str(out), "--workers",
                           "1", "--no-figures", "--set", "duration=0.02", "--set",
                           "controller.q[1]=1e-4"])
    assert code == 0
    study = json.loads((out / "study.json").read_text())
    # the command line wins over the file; the file's other entries stay; recorded for replays
    assert study["study"]["set"] == {"duration": 0.02, "hub.xi": 12, "controller.q[1]": 1e-4}
    replay = tmp_path / "r.yaml"
    assert study_cli.main(["--replay", str(out), "0", "--out", str(replay)]) == 0
    ran = yaml.safe_load(replay.read_text())
    assert ran["duration"] == 0.02 and ran["controller"]["q"][1] == 1e-4
    assert ran["hub"]["xi"] == 12


def test_tcopc_study_bad_set(tmp_path, capsys):
    study = _study(tmp_path)
    for args, line in (
            (["--set", "hub.max_force=1"],
             "tcopc_study: error: base with vary: (run 0): " + UNKNOWN),
            (["--set", "nodes[x]=1"],
             "tcopc_study: error: --set nodes[x]: expected a scenario field path such as "
             "nodes[*].delay.a (keys, each with an optional [index] or [*]), got 'nodes[x]'")):
        with pytest.raises(SystemExit) as info:
            study_cli.main(["--study", str(study), "--out", str(tmp_path / "o"), "--workers",
                            "1", *args])
        assert info.value.code == 2
        assert capsys.readouterr().err.strip().splitlines() == [line]
    with pytest.raises(SystemExit) as info:
        study_cli.main(["--replay", str(tmp_path), "0", "--out", str(tmp_path / "r.yaml"),
                        "--set", "duration=1"])
    assert info.value.code == 2
    assert capsys.readouterr().err.strip().startswith("tcopc_study: error: --set: expected "
                                                      "nothing with --replay")
