"""Round trip: record short network runs, analyze them, compare with the nodes' own summaries.

Two runs of paper-impulse (2 s each, one after the other): an honest one and one with the
hub's test-only reporting fault (it reports 0.5 J less energy from t = 1 s while
controlling correctly), which the analysis must flag at step 1000.
Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosenv import ros_env

from tcopc_ros.analysis import analyze

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
RUN_PY = ROOT / "scripts" / "run_network.py"


def _record(out: Path, *extra: str) -> Path:
    res = subprocess.run([sys.executable, str(RUN_PY), "--scenario", "paper-impulse",
                          "--controller", "tcopc", "--duration", "2", "--out", str(out),
                          "--quiet", *extra], capture_output=True, text=True, timeout=180,
                         env=ros_env(), cwd=ROOT)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("analyze_net")
    honest = _record(base / "honest")
    lying = _record(base / "lying", "--set", "hub.fault_energy_offset=-0.5",
                    "--set", "hub.fault_after=1.0")
    return honest, lying


def _summary(run: Path, node: str) -> dict:
    return json.loads((run / "logs" / f"{node}.summary.json").read_text())


def test_honest_run_round_trip(runs, tmp_path):
    from tcopc_ros.analysis.api import load_recordings

    run = runs[0]
    out = tmp_path / "out"
    code = analyze([run], out, quiet=True)
    r = json.loads((out / "report.json").read_text())
    assert code == 0, r["invariants"]["failed"]
    hub = _summary(run, "hub")
    relay = _summary(run, "delay_relay")
    assert r["steps"] == hub["steps"] == 2000
    # The recomputation reproduces the hub's accounting (to the bit on an honest run).
    assert r["accounting"]["energy_max_abs_diff"] <= r["accounting"]["tolerance"]
    assert r["min_energy"] == pytest.approx(hub["energy_min"], abs=1e-12)
    assert r["accounting"]["reported_final_energy"] == pytest.approx(hub["energy_final"],
                                                                     abs=1e-12)
    net = r["network"]
    assert net["nodes"]["hub"]["rate_hz"] == pytest.approx(hub["ticks_per_s"], rel=1e-9)
    assert list(net["rejected"]["per_link"].values()) == [int(x) for x in
                                                          hub["rejected_per_link"]]
    assert list(net["samples_used_by_hub"].values()) == hub["fresh_per_link"]
    for i, name in enumerate(hub["node_names"]):
        node = _summary(run, name)
        fwd, bwd = net["loss"][name]["forward"], net["loss"][name]["backward"]
        assert fwd["sent"] == hub["sent_per_link"]
        assert fwd["received"] == node["received"]
        assert bwd["sent"] == node["published"]
        assert fwd["relay_forwarded"] == relay["forwarded"][2 * i]
        assert bwd["relay_forwarded"] == relay["forwarded"][2 * i + 1]
        assert fwd["stale"] + bwd["stale"] == relay["stale_dropped"][2 * i] + \
            relay["stale_dropped"][2 * i + 1]
    # The relay's own lateness figure is the relay/log delay error (same clock, same rows).
    rec = load_recordings([run])[0]
    fwd_rows = rec.relay[rec.relay[:, 6] == 1.0]
    err = fwd_rows[:, 5] - fwd_rows[:, 3] - fwd_rows[:, 4]
    assert np.percentile(err, 99) == pytest.approx(relay["lateness_p99"], abs=1e-6)
    for name in ("states.png", "energy.png", "forces.png", "alpha.png", "dissipation.png",
                 "delays.png"):
        assert (out / name).is_file()


def test_lying_hub_is_flagged(runs, tmp_path, capsys):
    out = tmp_path / "out"
    code = analyze([runs[1]], out, figures=False)
    err = capsys.readouterr().err
    r = json.loads((out / "report.json").read_text())
    assert code == 1
    assert r["invariants"]["failed"] == ["energy_matches_report"]
    check = next(c for c in r["invariants"]["checks"] if c["name"] == "energy_matches_report")
    assert check["first_step"] == 1000 and check["first_time"] == pytest.approx(1.0)
    assert check["max_deviation"] == pytest.approx(0.5)
    assert "energy_matches_report FAILED" in err and "first at step 1000" in err
    assert "Traceback" not in err


def test_network_bag_opens_with_rosbags_and_mcap_like_its_offline_twin(runs, tmp_path):
    """A network bag and the offline bag of the same scenario: both open with rosbags and the
    official mcap reader (message for message what the bag layer reads), carry the same
    topics, types and run/info keys, and compare directly (--compare-bag)."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    from tcopc_ros.cli import sim as sim_cli
    from tcopc_ros.wire import topics as T
    from tcopc_ros.wire.bag.reader import read_bag
    from tcopc_ros.wire.cdr_bulk import decode_json_string

    offline = tmp_path / "offline"
    assert sim_cli.main(["--scenario", "paper-impulse", "--controller", "tcopc", "--duration",
                         "2", "--no-figures", "--bag", "--out", str(offline)]) == 0
    infos, types = [], []
    for bag in (runs[0] / "bag", offline / "bag"):
        raw = read_bag(bag)
        ours = {td.topic: sorted((int(s), td.payload(k)) for k, s in enumerate(td.stamps))
                for td in raw.topics.values()}
        with Reader(bag) as reader:
            assert {c.topic: c.msgcount for c in reader.connections} == \
                {t: len(m) for t, m in ours.items()}
        by_mcap: dict = {}
        with open(next(bag.glob("*.mcap")), "rb") as fh:
            for _schema, channel, message in make_reader(fh).iter_messages():
                by_mcap.setdefault(channel.topic, []).append((message.log_time,
                                                              bytes(message.data)))
        assert {t: sorted(m) for t, m in by_mcap.items()} == ours, bag
        infos.append(decode_json_string(raw.topics["run/info"].payload(0)))
        types.append({td.name: td.msgtype for td in raw.topics.values()})
    assert set(infos[0]) == set(infos[1])
    net_types, off_types = types
    # the offline bag is the full recording (run_network.py --record-links): the lean network
    # default leaves the link topics out (relay/log carries every sample's values)
    links = {t for n in infos[0]["node_names"] for t in T.link_topics(n)}
    assert set(off_types) == (set(net_types) - {T.DIAGNOSTICS}) | links
    assert all(net_types[t] == off_types[t] for t in net_types if t in off_types)
    out = tmp_path / "cmp"
    assert analyze([runs[0]], out, figures=False, quiet=True, compare_bag=offline / "bag",
                   export="parquet") == 0
    cmp = json.loads((out / "report.json").read_text())["compare_sim"]
    assert cmp["reference"]["kind"] == "bag" and cmp["signals"]["steps_compared"] == 2000
    assert cmp["summary"]["steps"]["diff"] == 0
    # both exported with the same columns
    assert analyze([offline], tmp_path / "off", figures=False, quiet=True, export="parquet") == 0
    import pyarrow.parquet as pq

    net_table = pq.read_table(out / "trajectories.parquet")
    off_table = pq.read_table(tmp_path / "off" / "trajectories.parquet")
    assert net_table.column_names == off_table.column_names and net_table.num_rows == 2000
