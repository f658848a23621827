"""tcopc_analyze on bad input: missing, empty, corrupt and truncated bags, missing topics.

Exit code 2 with one line naming the problem (no traceback, nothing written), except a
cut MCAP file whose complete chunks are analyzed (a warning says how much was recovered;
``--no-recover`` turns it into exit 2). Also the command line itself.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcopc_ros.analysis import analyze
from tcopc_ros.analysis.synthetic import run_info, synthesize, write_bag
from tcopc_ros.cli.analyze import main
from tcopc_ros.wire import topics as T

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A 3 s bag (several MCAP chunks) and a small sqlite3 bag."""
    base = tmp_path_factory.mktemp("good")
    synthesize(base / "mcap", "paper-impulse", duration=3.0)
    synthesize(base / "sqlite", "paper-impulse", duration=0.3, storage="sqlite3")
    return base


def _bad(tmp_path: Path, bag, capsys, *extra: str) -> str:
    out = tmp_path / "out"
    code = main([str(bag), "--out", str(out), "--no-figures", *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tcopc_analyze: error: "), err
    assert "Traceback" not in err
    assert not (out / "report.json").exists()
    return lines[0]


def test_missing_path(tmp_path, capsys):
    assert "no such file or folder" in _bad(tmp_path, tmp_path / "nope", capsys)


def test_folder_without_a_bag(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert "not a rosbag2 bag" in _bad(tmp_path, tmp_path / "empty", capsys)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_empty_bag(tmp_path, capsys, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    w = Writer(tmp_path / "bag", version=9, storage_plugin=plugin)
    w.open()
    w.close()
    assert "contains no messages" in _bad(tmp_path, tmp_path / "bag", capsys)


@pytest.mark.parametrize("missing", [T.HUB_STATE, T.RUN_INFO])
def test_missing_topic(tmp_path, capsys, missing):
    m, dof = 3, 1
    states = np.zeros((5, T.state_size(m, dof)))
    states[:, 0] = np.arange(5)
    info = run_info(["node1", "node2", "node3"], dof, 1e-3, 5, "tcopc", "exact", [1, 1, 1], 15.0)
    write_bag(tmp_path / "bag", info, states, skip_topics=(missing,))
    line = _bad(tmp_path, tmp_path / "bag", capsys)
    assert f"missing topic {missing}" in line


def test_hub_state_of_the_wrong_layout(tmp_path, capsys):
    info = run_info(["node1", "node2", "node3"], 1, 1e-3, 5, "tcopc", "exact", [1, 1, 1], 15.0)
    write_bag(tmp_path / "bag", info, np.zeros((5, 7)))
    assert "no hub/state message matches the layout" in _bad(tmp_path, tmp_path / "bag", capsys)


def test_corrupt_mcap(tmp_path, capsys, good):
    bag = tmp_path / "bag"
    shutil.copytree(good / "mcap", bag)
    (bag / "mcap.mcap").write_bytes(os.urandom(5000))
    assert "cannot open the bag" in _bad(tmp_path, bag, capsys)


def test_corrupt_metadata(tmp_path, capsys, good):
    bag = tmp_path / "bag"
    shutil.copytree(good / "mcap", bag)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    assert "cannot open the bag" in _bad(tmp_path, bag, capsys)


def test_corrupt_and_truncated_sqlite(tmp_path, capsys, good):
    bag = tmp_path / "bag"
    shutil.copytree(good / "sqlite", bag)
    db = bag / "sqlite.db3"
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 2])
    assert "cannot open the bag" in _bad(tmp_path, bag, capsys)


def test_mcap_cut_before_its_first_chunk(tmp_path, capsys, good):
    bag = tmp_path / "bag"
    shutil.copytree(good / "mcap", bag)
    f = bag / "mcap.mcap"
    f.write_bytes(f.read_bytes()[:200])
    assert "nothing to recover" in _bad(tmp_path, bag, capsys)


def test_truncated_mcap_is_recovered_and_says_how_much(tmp_path, capsys, good):
    bag = tmp_path / "bag"
    shutil.copytree(good / "mcap", bag)
    f = bag / "mcap.mcap"
    data = f.read_bytes()
    f.write_bytes(data[: int(0.7 * len(data))])
    out = tmp_path / "out"
    code = main([str(bag), "--out", str(out), "--no-figures"])
    captured = capsys.readouterr()
    assert code == 3, captured.err          # analyzed, but the run is incomplete
    assert "INCOMPLETE run" in captured.out
    warning = [x for x in captured.err.splitlines() if "warning" in x]
    assert len(warning) == 1 and "truncated MCAP: recovered" in warning[0]
    r = json.loads((out / "report.json").read_text())
    rec = r["bag"]["recovered"]
    assert rec["file_size"] == int(0.7 * len(data)) and 0 < rec["bytes_used"] < rec["file_size"]
    assert 0 < r["steps"] < r["steps_planned"] == 3000
    assert r["accounting"]["energy_max_abs_diff"] == 0.0
    assert all(d["lost"] == 0 for link in r["network"]["loss"].values() for d in link.values())
    assert "Truncated bag" in (out / "report.md").read_text()
    # The same file is bad input when recovery is refused.
    assert "cannot open the bag" in _bad(tmp_path / "strict", bag, capsys, "--no-recover")


def test_accepted_paths_run_folder_bag_folder_and_storage_file(tmp_path, good):
    run = tmp_path / "run1"
    shutil.copytree(good / "sqlite", run / "bag")
    for path in (run, run / "bag", run / "bag" / "sqlite.db3"):
        out = tmp_path / f"out_{path.name}"
        assert analyze([path], out, figures=False, quiet=True) == 0
        assert json.loads((out / "report.json").read_text())["label"] == "run1"


def test_cli_help_and_usage_errors(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tcopc_ros"))
    res = subprocess.run([sys.executable, "-m", "tcopc_ros.cli.analyze", "--help"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0 and "--compare-sim" in res.stdout and "Exit codes" in res.stdout
    res = subprocess.run([sys.executable, "-m", "tcopc_ros.cli.analyze", str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "--out" in res.stderr
    script = Path(sys.executable).parent.parent / "lib" / "tcopc_ros" / "tcopc_analyze"
    found = shutil.which("tcopc_analyze") or (str(script) if script.is_file() else None)
    if found:
        res = subprocess.run([found, "--help"], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0 and "tcopc_analyze" in res.stdout


def test_unwritable_output_is_bad_input(tmp_path, capsys, good):
    target = tmp_path / "file"
    target.write_text("x")
    line = _bad(tmp_path, good / "sqlite", capsys, "--out", str(target / "sub"))
    assert "--out" in line


def test_fast_sqlite_read_equals_rosbags_reader(good):
    from rosbags.rosbag2 import Reader

    from tcopc_ros.wire.bag.reader import read_bag

    raw = read_bag(good / "sqlite")
    assert raw.storage == "sqlite3" and not raw.warnings
    expected: dict = {}
    with Reader(good / "sqlite") as reader:
        for conn, stamp, data in reader.messages():
            expected.setdefault(conn.topic[len("/tcopc/"):], []).append((stamp, bytes(data)))
    assert set(expected) == set(raw.topics)
    for rel, msgs in expected.items():
        td = raw.topics[rel]
        got = sorted((int(s), td.payload(k)) for k, s in enumerate(td.stamps))
        assert got == sorted(msgs), rel


def test_hub_model_comes_from_run_info_first():
    """The bag describes its own hub: run/info's values, then params/hub.yaml, then the text."""
    from tcopc_ros.analysis.scenario_info import hub_parameters, hub_parameters_info, speed_limit

    info = {"hub_mass": 0.5, "hub_damping": 15.0, "hub_stiffness": 1.0, "speed_limit": 50.0}
    assert hub_parameters_info(info) == (0.5, 15.0, 1.0)
    assert hub_parameters_info({"hub_mass": 0.5}) is None
    assert hub_parameters_info({**info, "hub_mass": float("nan")}) is None
    source = {"hub": {"model": "s/(2*s^2+3*s+4)"}, "divergence": {"speed_limit": 7.0}}
    m, b, k = hub_parameters(source)
    assert (m, b, k) == pytest.approx((2.0, 3.0, 4.0))
    assert speed_limit(source, info) == 50.0 and speed_limit(source) == 7.0
    assert speed_limit(None) == 1000.0
