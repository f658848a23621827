"""One data path: an offline run as a bag (``tcopc_sim --bag``), time series as tables
(``tcopc_sim --trajectories``, ``tcopc_analyze --export``), and a run compared with a bag
(``tcopc_analyze --compare-bag``). No ROS processes (the network side is in
test_analyze_network.py).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from tcopc_ros.analysis import analyze
from tcopc_ros.cli import sim as sim_cli
from tcopc_ros.scenario import load_scenario
from tcopc_ros.sim.engine import run
from tcopc_ros.wire import topics as T
from tcopc_ros.wire.bag.reader import read_bag

NODES = ("node1", "node2", "node3")
#: The documented columns of a 3-node, 1-DOF run (docs/cli.md), in order.
COLUMNS = (["step", "time", "operator_force[0]", "output[0]", "position[0]"]
           + [f"forces_received.{n}[0]" for n in NODES]
           + [f"forces_modified.{n}[0]" for n in NODES]
           + [f"alpha.{n}" for n in NODES] + [f"dissipated.{n}" for n in NODES]
           + [f"follower_velocity.{n}[0]" for n in NODES]
           + [f"follower_position.{n}[0]" for n in NODES]
           + ["energy", "energy_uncontrolled", "hub_energy", "operator_work", "braked"])
FOLLOWERS = {c for c in COLUMNS if c.startswith("follower_")}


def _sim(out: Path, *args: str) -> Path:
    assert sim_cli.main(["--out", str(out), "--no-figures", *args]) == 0
    return out


@pytest.fixture(scope="module")
def sine(tmp_path_factory):
    """paper-sine, Q = diag(1, 1e-4, 1), 3 s: summary, trajectories and the offline bag."""
    out = _sim(tmp_path_factory.mktemp("sine") / "run", "--scenario", "paper-sine", "--q",
               "1,1e-4,1", "--duration", "3", "--trajectories", "--bag")
    analysis = out / "analysis"
    code = analyze([out], analysis, figures=False, quiet=True, export="parquet")
    return out, code, json.loads((analysis / "report.json").read_text()), analysis


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b)) or \
            math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-15)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def _assert_report_agrees_with_summary(out: Path, report: dict) -> None:
    summary = json.loads((out / "summary.json").read_text())
    shared = set(summary) & set(report)
    assert len(shared) >= 29, shared
    wrong = {k: (summary[k], report[k]) for k in shared if not _same(summary[k], report[k])}
    assert not wrong, wrong


def test_offline_bag_report_agrees_with_summary_on_every_shared_key(sine):
    out, code, report, _ = sine
    assert code == 0, report["invariants"]["failed"]
    _assert_report_agrees_with_summary(out, report)
    net = report["network"]
    assert net["messages_lost"] == 0 and net["stale_dropped"] == 0
    for link in net["delays"].values():
        for direction in link.values():      # an ideal relay: released exactly on target
            assert direction["relay_log"]["abs_error_p99"] < 1e-9
            assert direction["topics"]["abs_error_max"] < 1e-6
    assert report["faults"]["summary"] == "none"
    checks = {c["name"]: c["status"] for c in report["invariants"]["checks"]}
    assert checks["commands_match_output"] == checks["forces_used_were_received"] == "pass"


def test_offline_bag_of_a_diverging_run(tmp_path):
    out = _sim(tmp_path / "none", "--scenario", "paper-impulse", "--controller", "none",
               "--duration", "1", "--bag", "sqlite3")
    assert read_bag(out / "bag").storage == "sqlite3"
    assert analyze([out], out / "analysis", figures=False, quiet=True) == 0
    report = json.loads((out / "analysis" / "report.json").read_text())
    assert report["diverged"] is True and report["steps"] < report["steps_planned"] == 1000
    _assert_report_agrees_with_summary(out, report)


def test_offline_bag_has_the_network_topics_types_and_layouts(sine):
    out = sine[0]
    raw = read_bag(out / "bag")
    assert raw.namespace == "/tcopc" and not raw.warnings
    expected = {T.RUN_INFO, T.HUB_STATE, T.RELAY_LOG, T.RELAY_INFO}
    expected |= {t for n in NODES
                 for t in [*T.link_topics(n), T.follower_state(n), T.port_state(n)]}
    assert set(raw.topics) == expected
    for td in raw.topics.values():
        assert td.msgtype == (T.STRING if td.name in (T.RUN_INFO, T.RELAY_INFO)
                              else T.FLOAT64_MULTI_ARRAY)
    from tcopc_ros.wire.cdr_bulk import decode_json_string

    info = decode_json_string(raw.topics[T.RUN_INFO].payload(0))
    assert info["state_fields"] == [list(f) for f in T.state_fields(3, 1)]
    assert info["q"] == [1.0, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1.0]
    assert info["hub_mass"] == 0.5 and info["steps"] == 3000


def test_offline_bag_opens_with_rosbags_and_the_official_mcap_reader(sine):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    bag = sine[0] / "bag"
    ours = {td.topic: td.count for td in read_bag(bag).topics.values()}
    with Reader(bag) as reader:
        by_rosbags = {c.topic: c.msgcount for c in reader.connections}
        assert reader.message_count == sum(ours.values())
    with open(bag / "bag.mcap", "rb") as fh:
        mcap = make_reader(fh)
        summary = mcap.get_summary()
        by_mcap = {summary.channels[cid].topic: count
                   for cid, count in summary.statistics.channel_message_counts.items()}
        assert {s.name for s in summary.schemas.values()} == {T.STRING, T.FLOAT64_MULTI_ARRAY}
    assert ours == by_rosbags == by_mcap


def test_trajectories_are_the_runs_arrays(sine):
    out = sine[0]
    table = pq.read_table(out / "trajectories.parquet")
    assert table.column_names == COLUMNS
    sc = load_scenario("paper-sine").with_overrides(q=[1.0, 1e-4, 1.0], duration=3.0)
    result = run(sc)
    cols = {name: table.column(name).to_numpy() for name in table.column_names}
    assert np.array_equal(cols["step"], np.arange(3000))
    assert np.array_equal(cols["output[0]"], result.output[:, 0])
    assert np.array_equal(cols["alpha.node2"], result.alpha[:, 1])
    assert np.array_equal(cols["follower_position.node3[0]"], result.follower_position[:, 2, 0])
    assert np.array_equal(cols["energy"], result.energy)
    assert cols["braked"].dtype == bool


def test_trajectories_as_csv(tmp_path):
    out = _sim(tmp_path / "csv", "--scenario", "paper-impulse", "--duration", "0.2",
               "--dt", "0.002", "--trajectories", "csv")
    table = pacsv.read_csv(out / "trajectories.csv")
    assert table.column_names == COLUMNS and table.num_rows == 100
    assert not (out / "trajectories.parquet").exists()


def test_export_of_a_bag_has_the_same_columns_and_values(sine):
    out, _code, report, analysis = sine
    assert report["trajectories"] == "trajectories.parquet"
    exported = pq.read_table(analysis / "trajectories.parquet")
    offline = pq.read_table(out / "trajectories.parquet")
    # the bag holds the followers' states (follower_state): the same columns; a recording
    # adds two
    assert exported.column_names == COLUMNS + ["wall_time", "energy_reported"]
    for name in offline.column_names:
        assert np.array_equal(exported.column(name).to_numpy(),
                              offline.column(name).to_numpy()), name
    assert np.array_equal(exported.column("energy_reported").to_numpy(),
                          offline.column("energy").to_numpy())


def test_compare_bag_compares_a_run_with_a_bag(sine, tmp_path):
    out = sine[0]
    # the run against its own bag: nothing differs
    cmp_out = tmp_path / "cmp"
    assert analyze([out], cmp_out, quiet=True, compare_bag=out / "bag") == 0
    cmp = json.loads((cmp_out / "report.json").read_text())["compare_sim"]
    assert cmp["reference"] == {"kind": "bag", "label": "run", "path": str(out / "bag")}
    assert all(e["max_abs_diff"] == 0.0 for e in cmp["signals"].values() if isinstance(e, dict))
    assert cmp["summary"]["min_energy"]["diff"] == 0.0
    assert (cmp_out / "compare_sim" / "energy.png").is_file()
    assert "Recorded vs the bag run (--compare-bag)" in (cmp_out / "report.md").read_text()
    # ... against a bag of the same scenario with another Q: the dissipation split differs
    # (Q = diag(1, 1e-4, 1) puts ~all of it on node 2, Q = I a third on each)
    other = _sim(tmp_path / "q_identity", "--scenario", "paper-sine", "--q", "1,1,1",
                 "--duration", "3", "--bag")
    diff_out = tmp_path / "cmp_other"
    assert analyze([out], diff_out, quiet=True, compare_bag=other / "bag") == 0
    cmp = json.loads((diff_out / "report.json").read_text())["compare_sim"]
    assert cmp["reference"]["path"] == str(other / "bag")
    assert cmp["signals"]["steps_compared"] == 3000
    assert cmp["signals"]["dissipated"]["max_abs_diff"] > 1.0, cmp["signals"]["dissipated"]
    shares = json.loads((diff_out / "report.json").read_text())["dissipation_share"]
    assert shares[1] == pytest.approx(0.9998, abs=1e-3)     # the analysed run's own split


def test_compare_bag_refuses_what_it_cannot_compare(sine, tmp_path, capsys):
    from tcopc_ros.analysis.synthetic import run_info, write_bag

    out = sine[0]
    assert analyze([out], tmp_path / "a", quiet=True, compare_sim=True,
                   compare_bag=out / "bag") == 2
    assert "give one reference, not both" in capsys.readouterr().err
    assert analyze([out], tmp_path / "b", quiet=True, compare_bag=tmp_path / "nope") == 2
    assert "--compare-bag: " in capsys.readouterr().err
    states = np.zeros((5, T.state_size(2, 1)))
    states[:, 0] = np.arange(5)
    two = write_bag(tmp_path / "two", run_info(["a", "b"], 1, 1e-3, 5, "tcopc", "exact",
                                               [1, 1], 15.0), states)
    assert analyze([out], tmp_path / "c", quiet=True, compare_bag=two) == 2
    assert "has the nodes ['node1', 'node2', 'node3']" in capsys.readouterr().err


def test_bag_option_refuses_an_existing_bag_folder(tmp_path):
    (tmp_path / "run" / "bag").mkdir(parents=True)
    with pytest.raises(SystemExit) as info:
        sim_cli.main(["--scenario", "paper-impulse", "--out", str(tmp_path / "run"), "--bag"])
    assert info.value.code == 2
