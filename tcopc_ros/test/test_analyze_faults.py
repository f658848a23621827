"""tcopc_analyze's ``faults`` section on synthetic bags with known answers (no ROS processes).

Hand-built bags (:func:`tcopc_ros.analysis.synthetic.write_bag`): a hub at rest (y = 0, so
every invariant holds) with chosen ``fresh`` flags, tick times, ``relay/log`` rows and
``relay/info`` messages; and one run simulated message by message through the real hub
logic with the relay's own seeded fault models (:func:`~tcopc_ros.analysis.synthetic.synthesize`).
"""

from __future__ import annotations

import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from tcopc_ros.analysis import analyze
from tcopc_ros.analysis.faults import OUTAGE_THRESHOLD, replay_schedule
from tcopc_ros.analysis.synthetic import T0_EPOCH, run_info, synthesize, write_bag
from tcopc_ros.wire import topics as T

DT = 1e-3
NAMES = ["node1", "node2", "node3"]
ONE_WAY = 0.02                         # relay profile: constant 40 ms round trip, 50/50
WALL0 = 1e-5                           # each step runs 10 µs after its deadline


def _states(n: int, fresh: np.ndarray | None = None,
            extra_late: dict[int, float] | None = None, late_from: tuple[int, float] = (0, 0.0)
            ) -> np.ndarray:
    """hub/state rows of a hub at rest (y = 0, E = 0) with given fresh flags and tick times.

    Each link's force steps by 0.1 N at every fresh sample and is held in between.
    ``extra_late``: step → additional lateness of that tick, s; ``late_from``: (step, s)
    every tick from that step on is this much later (a re-anchored stall).
    """
    m = len(NAMES)
    sl = T.state_slices(m, 1)
    st = np.zeros((n, T.state_size(m, 1)))
    k = np.arange(n, dtype=float)
    fresh = np.ones((n, m)) if fresh is None else fresh
    late = np.full(n, WALL0)
    late[late_from[0]:] += late_from[1]
    for step, extra in (extra_late or {}).items():
        late[step] += extra
    forces = 0.1 * np.cumsum(fresh, axis=0)
    st[:, sl["step"]] = k[:, None]
    st[:, sl["time"]] = k[:, None] * DT
    st[:, sl["wall_time"]] = (k * DT + late)[:, None]
    st[:, sl["forces_received"]] = forces
    st[:, sl["forces_modified"]] = forces
    st[:, sl["fresh"]] = fresh
    return st


def _relay_info(faults: dict, seed: int = 7, started: float = -0.5, delay: bool = True) -> dict:
    out = {"kind": "tcopc_ros.relay", "node": "delay_relay", "node_names": NAMES,
           "faults": faults, "fault_seed": seed, "status_codes": T.RELAY_STATUS_ALL,
           "started_epoch": T0_EPOCH + started}
    if delay:
        out["delay"] = {n: {"type": "constant", "round_trip": 2 * ONE_WAY} for n in NAMES}
    return out


def _rows(link: int, direction: int, t_send: np.ndarray, status: np.ndarray | None = None,
          extra: np.ndarray | None = None, seq0: int = 0) -> np.ndarray:
    """relay/log rows of one stream: seq from ``seq0``, released on time unless dropped."""
    k = t_send.size
    status = np.ones(k) if status is None else status
    target = ONE_WAY + (np.zeros(k) if extra is None else extra)
    release = np.where(np.isin(status, (0.0, 1.0)), t_send + target, np.nan)
    return np.column_stack([np.full(k, link), np.full(k, direction), seq0 + np.arange(k),
                            t_send, target, release, status])


def _all_streams(t_send: np.ndarray, seq0: int = 0) -> list[np.ndarray]:
    return [_rows(i, d, t_send, seq0=seq0) for i in range(3) for d in (0, 1)]


def _analyze(tmp_path: Path, states: np.ndarray, rows: list[np.ndarray] | None,
             infos: list[tuple[float, dict]] | None, **kw) -> tuple[int, dict, str]:
    info = run_info(NAMES, 1, DT, states.shape[0], "tcopc", "exact", [1.0, 1.0, 1.0], 15.0)
    bag = tmp_path / "bag"
    write_bag(bag, info, states, relay_rows=None if rows is None else np.vstack(rows),
              relay_info=infos, **kw)
    out = tmp_path / "out"
    stdout = io.StringIO()
    code = analyze([bag], out, figures=False, stdout=stdout)
    return code, json.loads((out / "report.json").read_text()), stdout.getvalue()


# ------------------------------------------------------------------ injected loss and statuses
def test_statuses_rates_bursts_and_extra_delay(tmp_path):
    n = 1000
    t = np.arange(n) * DT
    status2 = np.ones(n)
    status2[100:110] = 2.0                                # one burst of 10 ...
    for j in range(45):                                   # ... and 45 bursts of 2
        status2[200 + 10 * j: 202 + 10 * j] = 2.0
    status3 = np.ones(n)
    status3[800:850] = 3.0                                # 50 silenced
    extra1 = np.zeros(n)
    status1 = np.ones(n)
    extra1[300:320] = 0.003                               # 20 samples 3 ms later: stale
    status1[300:320] = 0.0
    rows = [_rows(0, 0, t, status1, extra1), _rows(0, 1, t), _rows(1, 0, t),
            _rows(1, 1, t, status2), _rows(2, 0, t), _rows(2, 1, t, status3)]
    faults = {"node2/backward": {"loss": {"model": "bernoulli", "p": 0.1}},
              "node3/backward": {"silence": [{"start": 0.8, "end": 0.85}]},
              "node1/forward": {"jitter": {"max": 0.003, "std": 0.0}}}
    info = _relay_info(faults)
    code, r, line = _analyze(tmp_path, _states(n), rows, [(-0.5, info), (-0.4, info)])
    assert code == 0, r["invariants"]["failed"]
    f = r["faults"]
    inj = f["injected"]
    assert inj["source"] == "relay/info" and len(inj["relays"]) == 1     # a duplicate: one
    assert inj["fault_seed"] == 7 and not inj["none_injected"]
    assert inj["relays"][0]["started_at"] == pytest.approx(-0.5)
    assert inj["relays"][0]["descriptions"]["node2/backward"] == "Bernoulli loss p = 0.1"
    e = f["streams"]["node2"]["backward"]
    assert (e["rows"], e["forwarded"], e["lost_injected"], e["silenced"]) == (1000, 900, 100, 0)
    assert e["fractions"]["lost_injected"] == 0.1
    ls = e["loss"]
    assert ls["measured_rate"] == 0.1 and ls["configured_rate"] == 0.1
    assert ls["configured_model"] == "bernoulli" and ls["samples"] == 1000
    assert ls["std_error"] == pytest.approx(math.sqrt(0.1 * 0.9 / 1000))
    assert (ls["bursts"], ls["burst_max"]) == (46, 10)
    assert ls["burst_mean"] == pytest.approx(100 / 46)
    assert ls["expected_burst_mean"] == pytest.approx(1 / 0.9)
    e3 = f["streams"]["node3"]["backward"]
    assert e3["silenced"] == 50 and e3["fractions"]["silenced"] == 0.05
    assert e3["loss"]["measured_rate"] == 0.0 and e3["loss"]["samples"] == 950
    assert e3["loss"]["configured_rate"] is None
    e1 = f["streams"]["node1"]["forward"]
    assert e1["stale"] == 20 and e1["fractions"]["stale"] == 0.02
    xd = e1["extra_delay"]
    assert xd["profile_from"] == "relay/info" and xd["delayed"] == xd["delayed_stale"] == 20
    assert xd["mean"] == pytest.approx(0.003, abs=1e-12)
    assert xd["max"] == pytest.approx(0.003, abs=1e-12)
    assert xd["mean_all"] == pytest.approx(20 * 0.003 / 1000, abs=1e-12)
    assert f["streams"]["node2"]["backward"]["extra_delay"]["delayed"] == 0
    assert f["relay"]["restarts"] == 0
    assert f["detected"] == ["node1 forward extra delay <= 3 ms on 20 samples, 20 stale",
                             "node2 backward 10.0 % injected loss (configured 10 %)",
                             "node3 backward 50 samples silenced"]
    assert "faults: node1 forward extra delay" in line and "node2 backward 10.0 %" in line
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Faults" in md and "Bernoulli loss p = 0.1" in md


def test_extra_delay_needs_a_profile_and_relay_info_is_optional(tmp_path):
    n = 300
    t = np.arange(n) * DT
    rows = _all_streams(t)
    rows[3] = _rows(1, 1, t, np.where(np.arange(n) < 30, 2.0, 1.0))   # 30 lost at the start
    code, r, line = _analyze(tmp_path, _states(n), rows, None)
    assert code == 0
    f = r["faults"]
    assert f["injected"]["source"] is None and "no relay/info" in f["injected"]["note"]
    e = f["streams"]["node2"]["backward"]
    assert e["extra_delay"] is None and "no delay profile" in e["extra_delay_note"]
    assert e["loss"]["measured_rate"] == 0.1 and e["loss"]["configured_rate"] is None
    assert (e["loss"]["bursts"], e["loss"]["burst_max"]) == (1, 30)
    assert f["summary"] == "node2 backward 10.0 % injected loss"


def test_nothing_injected_nothing_detected(tmp_path):
    n = 500
    t = np.arange(n) * DT
    code, r, line = _analyze(tmp_path, _states(n), _all_streams(t), [(-0.5, _relay_info({}))])
    assert code == 0
    f = r["faults"]
    assert f["injected"]["none_injected"] and f["detected"] == [] and f["summary"] == "none"
    assert all(o["count"] == 0 and o["longest"] is None for o in f["outages"]["per_link"].values())
    assert f["outages"]["all_links"] == []
    assert not f["hub_timing"]["detected"] and not f["bag"]["recovered"]
    assert "; faults: none -> " in line
    assert "None injected" in (tmp_path / "out" / "report.md").read_text()


# ----------------------------------------------------------------------------- outages
def test_outages_known_spans_and_causes(tmp_path):
    n = 2000
    t = np.arange(n) * DT
    fresh = np.ones((n, 3))
    fresh[:30] = 0.0                       # start-up: not an outage
    fresh[1000:1500, 2] = 0.0              # node3: exactly 500 steps (silenced samples)
    fresh[600:640, 0] = 0.0                # node1: 40 steps, below the threshold
    fresh[1800:, 1] = 0.0                  # node2: gone for the last 200 steps (node silent)
    st = _states(n, fresh)
    due = t + ONE_WAY
    status3 = np.where((due >= 1.0) & (due < 1.5), 3.0, 1.0)
    keep2 = due < 1.8                      # node2 sends nothing more
    rows = [_rows(0, 0, t), _rows(0, 1, t), _rows(1, 0, t), _rows(1, 1, t[keep2]),
            _rows(2, 0, t), _rows(2, 1, t, status3)]
    code, r, line = _analyze(tmp_path, st, rows, [(-0.5, _relay_info({}))])
    assert code == 0, r["invariants"]["failed"]
    out = r["faults"]["outages"]
    assert out["threshold"] == OUTAGE_THRESHOLD == 0.05
    o3 = out["per_link"]["node3"]
    g = o3["longest"]
    assert (g["steps"], g["start_step"], g["resumed"], g["force_held"]) == (500, 1000, True, True)
    assert g["duration"] == pytest.approx(0.5) and g["start_time"] == pytest.approx(1.0)
    assert g["start_wall"] == pytest.approx(1.0 + WALL0) and g["end_wall"] == pytest.approx(
        1.5 + WALL0)
    assert g["wall_duration"] == pytest.approx(0.5)
    # silenced samples were due at 1.000 ... 1.499 s; the span starts 10 µs after 1.000 s
    assert g["cause"] == "silence" and g["due"]["silenced"] == 499 and not g["leading"]
    assert o3["count"] == 1 and o3["outages"][0] == g
    assert o3["first_fresh_step"] == 30 and o3["first_fresh_time"] == pytest.approx(0.03)
    assert o3["fresh_steps"] == n - 30 - 500
    assert o3["total_outage_duration"] == pytest.approx(0.5)
    o1 = out["per_link"]["node1"]
    assert o1["count"] == 0 and o1["outages"] == [] and o1["longest"]["steps"] == 40
    o2 = out["per_link"]["node2"]
    g2 = o2["longest"]
    assert (g2["steps"], g2["start_step"], g2["resumed"]) == (200, 1800, False)
    assert g2["cause"] == "node_silent" and o2["count"] == 1
    assert out["all_links"] == []
    summary = r["faults"]["summary"]
    assert "node3 outage 0.5 s (wall 1.00-1.50 s, silence window)" in summary
    assert "node2 outage 0.2 s (wall 1.80-2.00 s, node silent, not resumed)" in summary
    assert "node1 outage" not in summary


def test_a_link_that_never_delivers(tmp_path):
    n = 400
    fresh = np.ones((n, 3))
    fresh[:, 0] = 0.0
    t = np.arange(n) * DT
    rows = [r for r in _all_streams(t) if not (r[0, 0] == 0 and r[0, 1] == 1)]
    code, r, _line = _analyze(tmp_path, _states(n, fresh), rows, None)
    assert code == 0
    o = r["faults"]["outages"]["per_link"]["node1"]
    assert o["never_fresh"] and o["first_fresh_step"] is None
    assert o["longest"]["steps"] == n and o["longest"]["leading"]
    assert o["longest"]["cause"] == "node_silent"
    assert "node1 never delivered a sample" in r["faults"]["summary"]


# ------------------------------------------------------------------------ relay restart
def test_relay_restart_from_seq_and_relay_info(tmp_path):
    n = 2000
    fresh = np.ones((n, 3))
    fresh[1030:1350] = 0.0                 # nothing fresh on any link for 320 steps
    first = np.arange(0, 1000) * DT        # instance 0 received samples sent in [0, 1) s
    second = 1.3 + np.arange(0, 700) * DT  # instance 1 (seq from 0 again) from 1.3 s on
    rows = _all_streams(first) + _all_streams(second)
    infos = [(-0.5, _relay_info({})), (1.25, _relay_info({}, started=1.2))]
    code, r, line = _analyze(tmp_path, _states(n, fresh), rows, infos)
    assert code == 0, r["invariants"]["failed"]
    rel = r["faults"]["relay"]
    assert (rel["instances"], rel["restarts"]) == (2, 1)
    assert rel["detected_by"] == ["relay/log seq", "relay/info"]
    assert (rel["relay_log_instances"], rel["relay_info_messages"]) == (2, 2)
    rs = rel["restart_list"][0]
    assert rs["last_event_before"] == pytest.approx(0.999 + ONE_WAY)
    assert rs["first_event_after"] == pytest.approx(1.3 + ONE_WAY)
    assert rs["first_forward_after"] == pytest.approx(1.3 + ONE_WAY)
    assert rs["log_gap"] == pytest.approx(0.301)
    assert rs["relay_started_at"] == pytest.approx(1.2)
    h = rs["hub_outage"]
    assert h["steps"] == 320 and h["duration"] == pytest.approx(0.32) and h["resumed"]
    assert h["start_time"] == pytest.approx(1.03)
    out = r["faults"]["outages"]
    assert len(out["all_links"]) == 1 and out["all_links"][0]["steps"] == 320
    for name in NAMES:
        g = out["per_link"][name]["longest"]
        assert g["steps"] == 320 and g["cause"] == "relay_restart"
    assert len(r["faults"]["injected"]["relays"]) == 2
    assert r["faults"]["summary"] == "relay restarted 1x (no fresh force on any link for 0.32 s)"
    # the streams count both instances' rows
    assert r["faults"]["streams"]["node1"]["forward"]["rows"] == 1700


def test_relay_restart_whose_first_rows_were_not_recorded(tmp_path):
    """The recorder missed the restarted relay's first relay/log rows: its seq numbers
    continue past the old relay's (no repeated pair); relay/info still shows the restart."""
    n = 2000
    fresh = np.ones((n, 3))
    fresh[1030:1350] = 0.0
    first = np.arange(0, 1000) * DT
    second = 1.3 + np.arange(0, 700) * DT
    rows = _all_streams(first) + _all_streams(second, seq0=1200)
    infos = [(-0.5, _relay_info({})), (1.25, _relay_info({}, started=1.2))]
    code, r, _line = _analyze(tmp_path, _states(n, fresh), rows, infos)
    assert code == 0
    rel = r["faults"]["relay"]
    assert (rel["restarts"], rel["relay_log_instances"], rel["detected_by"]) == \
        (1, 1, ["relay/info"])
    rs = rel["restart_list"][0]
    assert rs["relay_started_at"] == pytest.approx(1.2)
    assert rs["last_event_before"] == pytest.approx(0.999 + ONE_WAY)
    assert rs["first_forward_after"] == pytest.approx(1.3 + ONE_WAY)
    assert rs["hub_outage"]["steps"] == 320
    for name in NAMES:
        assert r["faults"]["outages"]["per_link"][name]["longest"]["cause"] == "relay_restart"


# ---------------------------------------------------------------------------- hub timing
def _timing_states(n: int = 1500) -> np.ndarray:
    # two late ticks (1.5 ms and 1.8 ms: overruns) that catch up, and a 30 ms stall at
    # step 1000 after which the schedule is re-anchored (every later tick 30 ms late)
    return _states(n, extra_late={500: 0.0015, 501: 0.0006, 700: 0.0018, 701: 0.0009},
                   late_from=(1000, 0.030))


def test_hub_late_ticks_overruns_and_slips(tmp_path):
    code, r, line = _analyze(tmp_path, _timing_states(), None, None)
    assert code == 0
    t = r["faults"]["hub_timing"]
    assert t["max_lag"] == 0.02 and "default" in t["max_lag_source"]
    assert (t["overruns"], t["slips"]) == (3, 1)
    assert t["slipped"] == pytest.approx(0.030 + WALL0)
    assert t["first_slip_time"] == pytest.approx(1.0)
    assert t["late_max"] == pytest.approx(0.030 + WALL0) and t["late_final"] == t["late_max"]
    assert t["lag_max"] == pytest.approx(0.030 + WALL0)
    assert t["period_max"] == pytest.approx(0.031) and t["period_max_at"] == pytest.approx(1.0)
    assert t["long_periods"] == 3                  # 2.5 ms, 2.8 ms, 31 ms
    assert t["detected"] and t["hub_reported"] is None
    assert "hub late up to 30.01 ms (3 overruns, 1 slips, longest tick gap 31 ms)" in line


def test_hub_max_lag_and_summary_from_the_run_folder(tmp_path):
    params = tmp_path / "params"
    params.mkdir()
    (params / "hub.yaml").write_text("/**/hub:\n  ros__parameters:\n    max_lag: 0.05\n")
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "hub.summary.json").write_text(json.dumps({"overruns": 502, "slips": 0,
                                                       "slipped_s": 0.0, "steps": 1500}))
    _code, r, _line = _analyze(tmp_path, _timing_states(), None, None)
    t = r["faults"]["hub_timing"]
    assert (t["max_lag"], t["max_lag_source"]) == (0.05, "params/hub.yaml")
    # the 30 ms stall is below max_lag: not re-anchored, so every later tick is an overrun
    assert (t["overruns"], t["slips"], t["slipped"]) == (2 + 500, 0, 0.0)
    assert t["lag_max"] == pytest.approx(0.030 + WALL0)
    assert t["hub_reported"]["overruns"] == 502 and t["hub_reported"]["slips"] == 0


def test_replay_schedule_matches_the_hub_rule():
    late = np.array([0.0, 0.0005, 0.0012, 0.025, 0.0252, 0.0262, 0.05, 0.05])
    res = replay_schedule(late, 1e-3, 0.02)
    # 0.0012: overrun; 0.025: slip (re-anchored); then 0.0002, 0.0012 (overrun);
    # 0.05 - 0.025 = 0.025: slip; then 0
    assert (res["overruns"], res["slips"]) == (4, 2)
    assert res["slipped"] == pytest.approx(0.05)
    np.testing.assert_allclose(res["lag"], [0, 0.0005, 0.0012, 0.025, 0.0002, 0.0012, 0.025, 0],
                               atol=1e-15)
    assert res["slip_steps"] == [3, 6]


# ---------------------------------------------------------------------------- bags
def test_bag_rebuilt_by_bagrecover(tmp_path):
    n = 2000
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "hub.summary.json").write_text(json.dumps({"steps": 2100}))
    info = run_info(NAMES, 1, DT, 3000, "tcopc", "exact", [1.0, 1.0, 1.0], 15.0)
    bag = tmp_path / "bag"
    write_bag(bag, info, _states(n), custom_data={"tcopc_ros.recovered": "1"})
    (bag / "bag.mcap.truncated").write_bytes(b"\0" * 1234)
    out = tmp_path / "out"
    stdout = io.StringIO()
    assert analyze([tmp_path], out, figures=False, stdout=stdout) == 3   # incomplete run
    r = json.loads((out / "report.json").read_text())
    assert not r["complete"] and r["completion"]["hub_final_missing"] is True   # logs/, no status
    b = r["faults"]["bag"]
    assert b["recovered"] and b["recovered_by"] == "bagrecover" and not b["truncated"]
    assert b["truncated_file_size"] == 1234 and b["truncated_file"].endswith("bag.mcap.truncated")
    assert (b["steps_recorded"], b["steps_planned"], b["last_step"]) == (2000, 3000, 1999)
    assert (b["hub_steps"], b["steps_missing_at_end"]) == (2100, 100)
    assert b["last_step_time"] == pytest.approx(1.999)
    assert "bag recovered (bagrecover): " in stdout.getvalue()


def test_cut_mcap_read_by_the_analysis(tmp_path):
    n = 8000                               # several 1 MiB chunks
    info = run_info(NAMES, 1, DT, n, "tcopc", "exact", [1.0, 1.0, 1.0], 15.0)
    full = tmp_path / "full"
    write_bag(full, info, _states(n))
    bag = tmp_path / "bag"
    shutil.copytree(full, bag)
    (bag / "metadata.yaml").unlink()
    f = bag / "full.mcap"
    data = f.read_bytes()
    f.write_bytes(data[: int(0.7 * len(data))])
    out = tmp_path / "out"
    assert analyze([bag], out, figures=False, quiet=True) == 3     # analyzed; incomplete
    b = json.loads((out / "report.json").read_text())["faults"]["bag"]
    assert b["recovered"] and b["truncated"] and b["recovered_by"] == "tcopc_analyze"
    assert b["file_size"] == int(0.7 * len(data)) and 0 < b["bytes_used"] < b["file_size"]
    assert 0 < b["last_step"] < n - 1 and b["steps_recorded"] == b["last_step"] + 1
    # + run/info; hub/state carries info["state_batch"] steps per message
    assert b["chunks"] >= 1 and b["messages"] == b["steps_recorded"] // info["state_batch"] + 1


# ------------------------------------------------- message-level run with seeded faults
@pytest.fixture(scope="module")
def faulted_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("faulted")
    truth = synthesize(base / "bag", "paper-impulse", duration=1.5, fault_seed=3,
                       faults={("node3", "backward"): {"silence": [[0.5, 0.8]]},
                               ("node2", "backward"): {"loss": 0.3},
                               ("node1", "forward"): {"jitter": {"max": 0.004}}})
    out = base / "out"
    code = analyze([base / "bag"], out, figures=False, quiet=True)
    return code, json.loads((out / "report.json").read_text()), truth


def test_synthesized_faults_exact_counts_and_silence_outage(faulted_run):
    from tcopc_ros.core.faults import LOST, BernoulliLoss, FaultConfig, StreamFaults, stream_rng

    code, r, truth = faulted_run
    assert code == 0, r["invariants"]["failed"]
    f = r["faults"]
    assert f["injected"]["faults"] == truth.relay_info["faults"]
    e2 = f["streams"]["node2"]["backward"]
    assert e2["lost_injected"] == truth.fault_lost[("node2", "backward")] > 0
    # the seeded model's own sequence, replayed from the recorded send times
    rows = truth.relay_rows[(truth.relay_rows[:, 0] == 1) & (truth.relay_rows[:, 1] == 1)]
    rows = rows[np.argsort(rows[:, 2])]
    replay = StreamFaults(FaultConfig(loss=BernoulliLoss(0.3)), stream_rng(3, 1, 1))
    expect = np.array([replay.apply(t, d).status == LOST for t, d in rows[:, 3:5]])
    assert e2["lost_injected"] == expect.sum()
    assert e2["loss"]["measured_rate"] == pytest.approx(expect.mean())
    assert f["streams"]["node3"]["backward"]["silenced"] == \
        truth.fault_silenced[("node3", "backward")] > 0
    assert f["streams"]["node1"]["forward"]["stale"] == truth.stale[("node1", "forward")] > 0
    assert f["streams"]["node1"]["forward"]["extra_delay"]["max"] <= 0.004
    assert f["relay"]["restarts"] == 0                 # jitter reorders rows, no restart
    # node3's outage: from the step after the last sample released before the window to
    # the step that takes the first sample sent after it
    wall = truth.states[:, T.state_slices(3, 1)["wall_time"]][:, 0]
    r3 = truth.relay_rows[(truth.relay_rows[:, 0] == 2) & (truth.relay_rows[:, 1] == 1)
                          & (truth.relay_rows[:, 6] == 1.0)]
    before = r3[r3[:, 3] < 0.5, 5].max()
    after = r3[r3[:, 3] >= 0.8, 5].min()
    start = int(np.searchsorted(wall, before)) + 1
    stop = int(np.searchsorted(wall, after))
    g = f["outages"]["per_link"]["node3"]["longest"]
    assert (g["start_step"], g["steps"]) == (start, stop - start), (g, start, stop)
    assert g["cause"] == "silence" and g["resumed"] and g["force_held"]
    # network loss excludes the injected drops and the stale samples
    net = r["network"]
    assert net["messages_lost"] == 0 and net["loss_fraction"] == 0.0
    assert net["messages_lost_injected"] == sum(truth.fault_lost.values()) + \
        sum(truth.fault_silenced.values())
    b2 = net["loss"]["node2"]["backward"]
    assert b2["lost"] == 0 and b2["not_delivered"] == b2["lost_by_injected_fault"] == \
        e2["lost_injected"]
    assert b2["injected_fraction"] == pytest.approx(e2["lost_injected"] / b2["sent"])


def test_docs_name_every_faults_key(faulted_run):
    docs = (Path(__file__).resolve().parents[2] / "docs" / "analyze.md").read_text()
    _code, r, _truth = faulted_run
    f = r["faults"]
    keys = set(f) | set(f["injected"]) | set(f["injected"]["relays"][0])
    e = f["streams"]["node3"]["backward"]
    keys |= set(e) | set(e["fractions"]) | set(e["loss"]) | set(e["extra_delay"])
    keys |= set(f["outages"]) | set(f["outages"]["per_link"]["node3"])
    keys |= set(f["outages"]["per_link"]["node3"]["longest"])
    keys |= set(f["relay"]) | set(f["hub_timing"]) | set(f["bag"])
    keys |= set(r["network"]) | set(r["network"]["loss"]["node1"]["forward"])
    missing = sorted(k for k in keys if f"`{k}`" not in docs and f"`{k}." not in docs)
    assert not missing, missing
    keys_restart = {"instance", "last_event_before", "first_event_after", "first_forward_after",
                    "log_gap", "relay_started_at", "hub_outage"}
    assert not sorted(k for k in keys_restart if f"`{k}`" not in docs)
    for cause in ("relay_restart", "silence", "injected_loss", "delayed", "relay_late", "not_used",
                  "node_silent", "relay_silent", "unknown"):
        assert f"`{cause}`" in docs


def test_recorded_summary_has_the_offline_fault_keys(faulted_run):
    """The report's summary keys count the relay/log statuses as tcopc_sim counts offline."""
    _code, r, truth = faulted_run
    c = r["fault_counts"]
    assert c["injected"] and c["seed"] == 3
    for direction in ("forward", "backward"):
        for i, name in enumerate(NAMES):
            e = r["faults"]["streams"][name][direction]
            assert c[direction]["lost_injected"][i] == e["lost_injected"]
            assert c[direction]["silenced"][i] == e["silenced"]
            assert c[direction]["stale"][i] == e["stale"]
    assert r["samples_lost_injected"] == r["network"]["messages_lost_injected"] > 0
    assert r["stale_samples_dropped"] == sum(c["forward"]["stale"] + c["backward"]["stale"])
