"""``tcopc_analyze --export foxglove``: ``viewer.mcap`` read back with the official reader.

A synthetic network bag (relay lateness known: 2 ms) and an offline bag (``tcopc_sim
--bag``, with the followers' states) are exported; the file must have the channels and
schemas of :mod:`tcopc_ros.wire.viewer`, one message per hub step on each, log time =
the hub step's time on the run's clock, and the analysis' own numbers.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from tcopc_ros.analysis import analyze
from tcopc_ros.analysis.accounting import recompute
from tcopc_ros.analysis.api import load_recordings
from tcopc_ros.analysis.runsummary import as_sim_result
from tcopc_ros.analysis.synthetic import synthesize
from tcopc_ros.cli import sim as sim_cli
from tcopc_ros.wire import viewer as V

NODES = ["node1", "node2", "node3"]
TOPICS = (["/tcopc/hub"] + [f"/tcopc/link/{n}" for n in NODES]
          + [f"/tcopc/follower/{n}" for n in NODES])
LATENESS = 0.002


def read_viewer(path: Path) -> tuple[dict, dict, dict]:
    """(topic → schema, topic → message count, topic → list of (log_time, message))."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
        counts = {c.topic: summary.statistics.channel_message_counts[c.id]
                  for c in summary.channels.values()}
        msgs: dict[str, list] = {}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            msgs.setdefault(channel.topic, []).append((message.log_time,
                                                       json.loads(message.data)))
    assert set(encodings.values()) == {"json"}
    return schemas, counts, msgs


def column(msgs: list, key: str, index: int | None = None) -> np.ndarray:
    """One field of every message as floats (null → NaN)."""
    out = []
    for _t, m in msgs:
        v = m[key] if index is None else m[key][index]
        out.append(np.nan if v is None else float(v))
    return np.asarray(out)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    base = tmp_path_factory.mktemp("viewer_synth")
    synthesize(base / "run" / "bag", "paper-sine", duration=0.4, lateness=LATENESS)
    out = base / "analysis"
    code = analyze([base / "run"], out, figures=False, quiet=True, export="foxglove")
    rec = load_recordings([base / "run"])[0]
    rc = recompute(rec)
    return code, out, rec, rc, as_sim_result(rec, rc)


def test_channels_schemas_and_counts(synthetic):
    code, out, rec, _rc, _result = synthetic
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    assert report["viewer"] == "viewer.mcap" and (out / "viewer.mcap").is_file()
    assert "trajectories" not in report
    schemas, counts, msgs = read_viewer(out / "viewer.mcap")
    assert sorted(schemas) == sorted(TOPICS)
    assert counts == {t: rec.n for t in TOPICS} and rec.n == 400
    for topic, schema in schemas.items():
        assert schema.encoding == "jsonschema"
        kind = topic.split("/")[2]
        assert schema.name == {"hub": "tcopc.Hub", "link": "tcopc.Link",
                               "follower": "tcopc.Follower"}[kind]
        body = json.loads(schema.data)
        # every message has exactly the schema's fields
        assert all(set(m) == set(body["properties"]) for _t, m in msgs[topic])
    hub = json.loads(schemas["/tcopc/hub"].data)["properties"]
    assert {"step", "time", "y", "position", "energy", "operator_force", "braked"} == set(hub)
    assert hub["y"]["minItems"] == hub["y"]["maxItems"] == 1
    link = json.loads(schemas["/tcopc/link/node2"].data)["properties"]
    assert {"force_received", "force_used", "alpha", "dissipated_share", "delay_forward",
            "delay_backward", "lateness_forward", "lateness_backward"} < set(link)


def test_log_time_is_the_hub_step_time(synthetic):
    _code, out, rec, _rc, _result = synthetic
    _schemas, _counts, msgs = read_viewer(out / "viewer.mcap")
    t0_ns = round(rec.info["t0_epoch"] * 1e9)
    for topic in TOPICS:
        times = np.array([t for t, _m in msgs[topic]], dtype=np.int64)
        assert np.array_equal(times, t0_ns + np.rint(rec.steps * rec.dt * 1e9).astype(np.int64))
        assert np.allclose(column(msgs[topic], "time"), rec.time, rtol=0, atol=1e-12)
    assert [m["step"] for _t, m in msgs["/tcopc/hub"]] == rec.steps.tolist()


def test_values_are_the_analysis_values(synthetic):
    _code, out, rec, rc, result = synthetic
    _schemas, _counts, msgs = read_viewer(out / "viewer.mcap")
    hub = msgs["/tcopc/hub"]
    assert np.array_equal(column(hub, "energy"), rc.energy)
    assert np.array_equal(column(hub, "y", 0), result.output[:, 0])
    assert np.array_equal(column(hub, "position", 0), result.hub_position[:, 0])
    assert np.array_equal(column(hub, "operator_force", 0), result.operator_force[:, 0])
    assert [m["braked"] for _t, m in hub] == result.braked.tolist()
    total = rc.dissipated.sum(axis=1)
    assert total[-1] > 0
    for i, name in enumerate(NODES):
        link = msgs[f"/tcopc/link/{name}"]
        assert np.array_equal(column(link, "force_received", 0), result.forces_received[:, i, 0])
        assert np.array_equal(column(link, "force_used", 0), result.forces_modified[:, i, 0])
        alpha = result.alpha[:, i]
        assert np.array_equal(column(link, "alpha"), np.where(np.isfinite(alpha), alpha, np.nan),
                              equal_nan=True)
        share = column(link, "dissipated_share")
        done = total > 0
        assert np.allclose(share[done], rc.dissipated[done, i] / total[done], rtol=1e-12)
        assert np.all(np.isnan(share[~done]))
        assert share[-1] == pytest.approx(1 / 3, rel=1e-9)         # Q = I
        for direction in ("forward", "backward"):
            late = column(link, f"lateness_{direction}")
            delay = column(link, f"delay_{direction}")
            known = ~np.isnan(late)
            # nothing released before the first round trip; every sample late by 2 ms
            assert np.isnan(late[0]) and known[-100:].all()
            assert np.allclose(late[known], LATENESS, atol=1e-9)
            assert np.all(delay[known] > LATENESS)


def test_held_delays_follow_the_relay_log(synthetic):
    """The delay shown at a step is the newest relay/log release at or before that step."""
    from tcopc_ros.analysis.network import delay_samples

    _code, out, rec, _rc, _result = synthetic
    _schemas, _counts, msgs = read_viewer(out / "viewer.mcap")
    t_send, _target, actual = delay_samples(rec, 1, "backward")["relay"]
    release = t_send + actual
    shown = column(msgs["/tcopc/link/node2"], "delay_backward")
    for k in (150, 260, 399):
        newest = np.nonzero(release <= rec.wall[k] + rec.same_time)[0]
        assert shown[k] == actual[newest[np.argmax(release[newest])]]


def test_offline_bag_has_followers_and_sync_error(tmp_path):
    run = tmp_path / "off"
    assert sim_cli.main(["--out", str(run), "--no-figures", "--scenario", "paper-impulse",
                         "--duration", "0.3", "--bag"]) == 0
    out = tmp_path / "analysis"
    assert analyze([run], out, figures=False, quiet=True, export="foxglove") == 0
    rec = load_recordings([run])[0]
    result = as_sim_result(rec, recompute(rec))
    _schemas, counts, msgs = read_viewer(out / "viewer.mcap")
    assert counts == {t: rec.n for t in TOPICS}
    for i, name in enumerate(NODES):
        fol = msgs[f"/tcopc/follower/{name}"]
        pos = column(fol, "position", 0)
        assert np.array_equal(pos, result.follower_position[:, i, 0])
        assert np.isfinite(pos).all() and np.abs(pos).max() > 0
        assert np.array_equal(column(fol, "sync_error", 0),
                              result.hub_position[:, 0] - result.follower_position[:, i, 0])


def test_cli_writes_viewer_mcap_next_to_the_report(tmp_path):
    synthesize(tmp_path / "run" / "bag", "paper-impulse", duration=0.1)
    out = tmp_path / "a"
    res = subprocess.run([sys.executable, "-m", "tcopc_ros.cli.analyze", str(tmp_path / "run"),
                          "--out", str(out), "--export", "foxglove", "--no-figures", "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (out / "viewer.mcap").is_file() and (out / "report.json").is_file()
    assert not list(out.glob(".*.tmp"))
    bad = subprocess.run([sys.executable, "-m", "tcopc_ros.cli.analyze", str(tmp_path / "run"),
                          "--out", str(out), "--export", "plotjuggler"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_several_runs_each_get_their_own_file(tmp_path):
    for name in ("a", "b"):
        synthesize(tmp_path / name / "bag", "paper-impulse", duration=0.05)
    out = tmp_path / "both"
    assert analyze([tmp_path / "a", tmp_path / "b"], out, figures=False, quiet=True,
                   export="foxglove") == 0
    for name in ("a", "b"):
        _s, counts, _m = read_viewer(out / "runs" / name / "viewer.mcap")
        assert counts["/tcopc/hub"] == 50


def test_non_finite_values_are_null():
    frame = V.build_frame(step=[0, 1], dt=0.5, t0_epoch=10.0, y=[[1.0], [2.0]],
                          position=[[0.0], [1.0]], energy=[0.0, 1.0],
                          operator_force=[[0.0], [0.0]], braked=[False, True],
                          force_received=[[1.0], [1.0]], force_used=[[1.0], [np.inf]],
                          alpha=[[0.0], [np.inf]], dissipated=[[0.0], [2.0]],
                          delay=np.full((2, 1, 2), np.nan), lateness=np.zeros((2, 1, 2)),
                          follower_position=[[0.5], [np.nan]])
    out = list(V.messages(frame, ["n"]))
    assert [t for t, _topic, _m in out] == [10_000_000_000] * 3 + [10_500_000_000] * 3
    step1 = {topic: m for t, topic, m in out if t == 10_500_000_000}
    link = step1["/tcopc/link/n"]
    assert link["alpha"] is None and link["force_used"] == [None]
    assert step1["/tcopc/link/n"]["dissipated_share"] == 1.0
    assert step1["/tcopc/follower/n"]["sync_error"] == [None]
    assert step1["/tcopc/hub"]["braked"] is True
    json.dumps([m for _t, _topic, m in out], allow_nan=False)     # strict JSON


def test_shipped_layout_is_generated_and_names_real_fields():
    """docs/foxglove/tcopc_layout.json = the generator's output; every plotted path is a
    channel of the export and a field of its schema (an index only on a DOF vector)."""
    import re

    from tcopc_ros.wire.viewer_layout import layout_json, plot_paths

    shipped = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "tcopc_layout.json"
    assert shipped.read_text(encoding="utf-8") == layout_json(NODES, 1)
    specs = {c.topic: c.schema for c in V.channels(NODES, 1)}
    values = re.findall(r'"value": "([^"]+)"', shipped.read_text(encoding="utf-8"))
    wanted = [p for series in plot_paths(NODES).values() for p, _label in series]
    assert values == wanted and len(values) == 1 + 3 + 3 + 4 + 6
    for path in values:
        topic, _, field = path.partition(".")
        name, index = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", field).groups()
        prop = specs[topic]["properties"][name]
        assert (index is not None) == (prop["type"] == "array"), path
