"""Run folders that travel: the files a scenario refers to go with the folder and the bag.

A scenario with a delay trace and a force trace (relative paths next to the YAML), dof 2:
the run folder (``prepare_run``, both runners) and ``tcopc_sim``'s output folder hold
copies of the traces and a ``scenario.yaml`` naming them relative to the folder; the
hub's ``run/info`` scenario embeds their contents. Moved anywhere (the original files
deleted), the folder loads, and a bag alone still rebuilds its scenario for
``--compare-sim`` (issue 12, item 1). The network version is in test_ros_trace_run.py.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, parse_scenario

DELAY_CSV = "time,round-trip delay\n0.0,0.010\n0.5,0.030\n1.0,0.015\n2.0,0.020\n"
FORCE_CSV = "# operator force\ntime,force\n0.0,0.0\n0.1,5.0\n0.3,-5.0\n0.5,0.0\n"

SCENARIO = {
    "name": "m2", "dt": 0.002, "duration": 0.6, "dof": 2,
    "hub": {"model": "s/(0.5*s^2 + 15*s + 1)"},
    "input": {"type": "trace", "file": "forces/f.csv"},
    "nodes": [
        {"name": "node1", "impedance": "10*s + 5 + 400/s",
         "delay": {"type": "trace", "file": "d.csv", "split": 0.4}},
        {"name": "node2", "impedance": "-10*s - 5 - 400/s",
         "delay": {"type": "constant", "round_trip": 0.02}},
    ],
}


def write_trace_scenario(folder: Path, **changes) -> Path:
    """The test scenario and its two trace files in ``folder``; returns the YAML path."""
    (folder / "forces").mkdir(parents=True, exist_ok=True)
    (folder / "d.csv").write_text(DELAY_CSV, encoding="utf-8")
    (folder / "forces" / "f.csv").write_text(FORCE_CSV, encoding="utf-8")
    path = folder / "m2.yaml"
    path.write_text(yaml.safe_dump({**SCENARIO, **changes}, sort_keys=False), encoding="utf-8")
    return path


def move(src: Path, dst: Path) -> Path:
    """Copy ``src`` to ``dst`` and delete ``src`` (a folder handed to someone else)."""
    shutil.copytree(src, dst)
    shutil.rmtree(src)
    return dst


def _same_delays(a, b) -> None:
    t = np.linspace(0.0, 2.5, 26)
    for na, nb in zip(a.nodes, b.nodes):
        np.testing.assert_array_equal(na.forward.delays(t), nb.forward.delays(t))
        np.testing.assert_array_equal(na.backward.delays(t), nb.backward.delays(t))
    np.testing.assert_array_equal(a.operator_input.forces(300, a.dt),
                                  b.operator_input.forces(300, b.dt))


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    return write_trace_scenario(tmp_path / "src")


def test_prepare_run_copies_traces_and_the_folder_moves(tmp_path, scenario_file):
    from tcopc_ros.ros.params import prepare_run, prepare_scenario

    sc = prepare_scenario(str(scenario_file), rate="500")
    out = tmp_path / "run"
    paths = prepare_run(out, sc)
    written = yaml.safe_load((out / "scenario.yaml").read_text())
    assert written["input"]["file"] == "traces/f.csv"
    assert written["nodes"][0]["delay"] == {"type": "trace", "file": "traces/d.csv",
                                            "split": 0.4}
    assert (out / "traces" / "d.csv").read_text() == DELAY_CSV
    assert (out / "traces" / "f.csv").read_text() == FORCE_CSV
    # the nodes read the run folder's copies
    relay = yaml.safe_load(paths["delay_relay"].read_text())["/**/delay_relay"]
    assert relay["ros__parameters"]["delay"]["node1"]["file"] == str(
        (out / "traces" / "d.csv").resolve())
    hub = yaml.safe_load(paths["hub"].read_text())["/**/hub"]["ros__parameters"]
    assert hub["input_file"] == str((out / "traces" / "f.csv").resolve())
    # the scenario that goes into run/info carries the traces' contents
    embedded = json.loads(hub["scenario_json"])
    assert embedded["files"] == {"traces/d.csv": DELAY_CSV, "traces/f.csv": FORCE_CSV}
    shutil.rmtree(scenario_file.parent)                  # the user's files are gone
    moved = move(out, tmp_path / "elsewhere" / "run")
    again = load_scenario(moved / "scenario.yaml")
    _same_delays(sc, again)
    assert again.dof == 2 and again.dt == 0.002
    # ... and the run/info scenario rebuilds with no folder at all
    _same_delays(sc, parse_scenario(embedded, base_dir=Path("/nonexistent")))


def test_shell_runner_report_step_reloads_the_run_folder(tmp_path, scenario_file):
    """The report step of run_network.sh re-loads DIR/scenario.yaml: no traceback, exit 1."""
    from tcopc_ros.ros.params import main as params_main
    from tcopc_ros.ros.runner import report_main

    out = tmp_path / "run"
    assert params_main(["--scenario", str(scenario_file), "--rate", "500", "--out",
                        str(out)]) == 0
    # no process ran, so the run is reported as failed, but the step itself works
    assert report_main(["--out", str(out), "--codes", "hub=1:exited"]) == 1
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "failed" and run["scenario"] == "m2"


def test_report_step_on_a_broken_folder_is_one_line(tmp_path, capsys):
    from tcopc_ros.ros.runner import report_main

    (tmp_path / "scenario.yaml").write_text("dt: [1,\n", encoding="utf-8")
    assert report_main(["--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error: scenario: expected well-formed YAML" in err[0], err


def test_sim_output_folder_is_self_contained(tmp_path, scenario_file):
    from tcopc_ros.cli.sim import main as sim_main

    out = tmp_path / "sim"
    assert sim_main(["--scenario", str(scenario_file), "--no-figures", "--out", str(out)]) == 0
    first = json.loads((out / "summary.json").read_text())
    assert (out / "traces" / "d.csv").read_text() == DELAY_CSV
    assert yaml.safe_load((out / "scenario.yaml").read_text())["nodes"][0]["delay"]["file"] \
        == "traces/d.csv"
    shutil.rmtree(scenario_file.parent)
    moved = move(out, tmp_path / "moved")
    again = tmp_path / "again"
    assert sim_main(["--scenario", str(moved / "scenario.yaml"), "--no-figures", "--out",
                     str(again)]) == 0
    second = json.loads((again / "summary.json").read_text())
    for key in ("steps", "min_energy", "dissipated_energy", "final_position", "hub_energy_max"):
        assert first[key] == second[key], key


def test_embedded_files_are_validated(scenario_file):
    raw = yaml.safe_load(scenario_file.read_text())
    with pytest.raises(ConfigError, match=r"^files\.other\.csv: expected the name of a trace"):
        parse_scenario({**raw, "files": {"other.csv": DELAY_CSV}}, scenario_file.parent)
    with pytest.raises(ConfigError, match=r"^files: expected a mapping"):
        parse_scenario({**raw, "files": ["d.csv"]}, scenario_file.parent)
    with pytest.raises(ConfigError, match=r"^files\.d\.csv: expected the file's CSV text"):
        parse_scenario({**raw, "files": {"d.csv": 3}}, scenario_file.parent)
    # an embedded file wins over the disk, and is checked like a file
    bad = {**raw, "files": {"d.csv": "0,1\nroot:x:0:0\n"}}
    with pytest.raises(ConfigError) as err:
        parse_scenario(bad, scenario_file.parent)
    assert "in d.csv" in str(err.value) and "line 2" in str(err.value)
    assert "root" not in str(err.value)


def test_same_name_different_folders_get_two_copies(tmp_path, scenario_file):
    from tcopc_ros.scenario import save_scenario_folder

    other = scenario_file.parent / "other"
    other.mkdir()
    (other / "d.csv").write_text("0.0,0.05\n", encoding="utf-8")
    raw = yaml.safe_load(scenario_file.read_text())
    raw["nodes"][1]["delay"] = {"type": "trace", "file": "other/d.csv"}
    sc = parse_scenario(raw, scenario_file.parent)
    saved = save_scenario_folder(sc, tmp_path / "out")
    files = [n["delay"]["file"] for n in saved.source["nodes"]]
    assert files == ["traces/d.csv", "traces/d-2.csv"]
    assert (tmp_path / "out" / "traces" / "d-2.csv").read_text() == "0.0,0.05\n"
    _same_delays(sc, load_scenario(tmp_path / "out" / "scenario.yaml"))


def test_synthetic_bag_moved_alone_still_compares_with_the_simulator(tmp_path, scenario_file):
    """The analysis side, without ROS: a bag whose run/info embeds its traces."""
    from tcopc_ros.analysis import analyze
    from tcopc_ros.analysis.synthetic import synthesize

    run = tmp_path / "run"
    synthesize(run / "bag", scenario_file, duration=0.4, links=False)
    shutil.rmtree(scenario_file.parent)
    bag = move(run / "bag", tmp_path / "far" / "bag")           # the bag alone
    out = tmp_path / "analysis"
    assert analyze([bag], out, compare_sim=True, figures=False, quiet=True) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["compare_sim"]["signals"]["steps_compared"] == 200
    assert report["run"]["scenario_from"] == "run/info"
    from tcopc_ros.analysis.api import load_recordings

    rec = load_recordings([bag])[0]
    assert sorted(rec.profiles) == ["node1", "node2"]    # delay targets from the embedded trace
    assert rec.profiles["node1"][0].delay(0.5) == pytest.approx(0.4 * 0.030)
