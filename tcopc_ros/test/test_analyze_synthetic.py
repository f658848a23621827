"""tcopc_analyze on synthetic bags with known answers (rosbags Writer; no ROS processes).

Two kinds of bags: hand-built arrays with closed-form answers (energy, dissipation
shares, delay errors, loss, stale samples), and message-level simulations of a network
run through the real hub logic (:mod:`tcopc_ros.analysis.synthetic`) with injected
relay lateness, lost samples, malformed forces and a lying hub.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scenario_edit import edited_file

from tcopc_ros.analysis import analyze
from tcopc_ros.analysis.synthetic import run_info, synthesize, write_bag
from tcopc_ros.wire import topics as T

DT = 1e-3
XI = 15.0
NAMES = ["node1", "node2", "node3"]
Q = [1.0, 1e-4, 1.0]
W = np.array([1.0, 1e4, 1.0]) / (1.0 + 1e4 + 1.0)     # (Q⁻¹1)_i / (1ᵀQ⁻¹1) for diagonal Q


def _read(out: Path) -> dict:
    return json.loads((out / "report.json").read_text())


def _check(report: dict, name: str) -> dict:
    return next(c for c in report["invariants"]["checks"] if c["name"] == name)


# ------------------------------------------------------------ closed-form bag
def _analytic_arrays(n: int = 200, slope: float = 0.01, forces=(1.0, 2.0, -0.5), c: float = 3.0):
    """hub/state rows with y_k = slope·k, constant u_i and α = c·w: closed-form answers.

    E[n] = ΔT·Σ_{k<=n} (ξ y_k² + Σu·y_k + Σα·y_k²)
         = ΔT·((ξ + c)·slope²·S2(n) + Σu·slope·S1(n)),  S1 = n(n+1)/2, S2 = n(n+1)(2n+1)/6;
    D_i[n] = ΔT·α_i·slope²·S2(n), so the shares are w exactly.
    """
    m, dof = 3, 1
    sl = T.state_slices(m, dof)
    st = np.zeros((n, T.state_size(m, dof)))
    k = np.arange(n, dtype=float)
    y = slope * k
    alpha = c * W
    u = np.array(forces)
    s1, s2 = k * (k + 1) / 2, k * (k + 1) * (2 * k + 1) / 6
    energy = DT * ((XI + c) * slope**2 * s2 + u.sum() * slope * s1)
    dissipated = DT * alpha[None, :] * slope**2 * s2[:, None]
    st[:, sl["step"]] = k[:, None]
    st[:, sl["time"]] = k[:, None] * DT
    st[:, sl["wall_time"]] = k[:, None] * DT + 1e-5
    st[:, sl["output"]] = y[:, None]
    st[:, sl["forces_received"]] = u
    st[:, sl["forces_modified"]] = u + alpha * y[:, None]
    st[:, sl["alpha"]] = alpha
    st[:, sl["energy"]] = energy[:, None]
    st[:, sl["energy_uncontrolled"]] = (energy - DT * c * y * y)[:, None]
    st[:, sl["dissipated"]] = dissipated
    st[:, sl["fresh"]] = 1.0
    return st, {"energy": energy, "dissipated": dissipated[-1], "y": y}


def _analytic_network(y: np.ndarray):
    """relay/log rows and link topics with known delay errors, stale samples and losses.

    The commands are the hub outputs of steps 0..9 (distinct values).
    """
    rows, links = [], {}
    y10 = y[:10, None]
    errors = np.arange(10) * 1e-4                       # node1 forward: error k·0.1 ms
    t_send = np.arange(10) * DT
    target = 0.025
    for k in range(10):
        status = 0.0 if k in (3, 7) else 1.0            # two stale samples
        rows.append((0, 0, k, t_send[k], target, t_send[k] + target + errors[k], status))
    fwd = [k for k in range(10) if k not in (3, 7)]
    links[T.cmd_out("node1")] = (t_send, y10)
    links[T.cmd_in("node1")] = (t_send[fwd] + target + errors[fwd], y10[fwd])
    # node2 forward: 10 sent; #3 lost before the relay (no seq, not logged); #6 and #7
    # dropped by injected faults at the relay (status 2 lost, 3 silenced; t_release NaN);
    # the other 7 forwarded exactly on time.
    kept = [0, 1, 2, 4, 5, 8, 9]
    for s, k in enumerate([0, 1, 2, 4, 5, 6, 7, 8, 9]):
        status = {6: 2.0, 7: 3.0}.get(k, 1.0)
        release = np.nan if status != 1.0 else t_send[k] + 0.05
        rows.append((1, 0, s, t_send[k], 0.05, release, status))
    links[T.cmd_out("node2")] = (t_send, y10)
    links[T.cmd_in("node2")] = (t_send[kept] + 0.05, y10[kept])
    return np.asarray(rows, dtype=float), links, errors[fwd]


@pytest.fixture(scope="module", params=["mcap", "sqlite3"])
def analytic(request, tmp_path_factory):
    base = tmp_path_factory.mktemp(f"analytic_{request.param}")
    states, truth = _analytic_arrays()
    rows, links, errors = _analytic_network(truth["y"])
    info = run_info(NAMES, 1, DT, states.shape[0], "tcopc", "exact", Q, XI)
    write_bag(base / "bag", info, states, relay_rows=rows, links=links, storage=request.param)
    out = base / "out"
    code = analyze([base / "bag"], out, figures=False, quiet=True)
    return code, _read(out), truth, errors, request.param


def test_analytic_energy_and_shares(analytic):
    code, r, truth, _errors, storage = analytic
    assert code == 0, r["invariants"]["failed"]
    assert r["bag"]["storage"] == storage
    acc = r["accounting"]
    assert acc["energy_max_abs_diff"] <= 1e-12
    assert math.isclose(acc["recomputed_final_energy"], truth["energy"][-1], rel_tol=1e-12)
    assert math.isclose(r["min_energy"], 0.0, abs_tol=1e-15)
    np.testing.assert_allclose(r["dissipated_energy"], truth["dissipated"], rtol=1e-12)
    np.testing.assert_allclose(r["dissipation_share"], W, rtol=0, atol=1e-12)
    assert _check(r, "dissipation_split")["status"] == "pass"
    assert r["steps"] == 200 and r["controller"] == "tcopc"


def test_analytic_delay_errors_stale_and_loss(analytic):
    _code, r, _truth, errors, _storage = analytic
    fwd = r["network"]["delays"]["node1"]["forward"]["relay_log"]
    assert fwd["samples"] == 8
    assert math.isclose(fwd["error_mean"], errors.mean(), abs_tol=1e-12)
    assert math.isclose(fwd["error_p99"], np.percentile(errors, 99), abs_tol=1e-12)
    assert math.isclose(fwd["error_max"], errors.max(), abs_tol=1e-12)
    topics = r["network"]["delays"]["node1"]["forward"]["topics"]
    assert topics["pairing"] == "relay seq" and topics["payload_mismatches"] == 0
    assert math.isclose(topics["error_mean"], errors.mean(), abs_tol=1e-8)   # ns timestamps
    loss1 = r["network"]["loss"]["node1"]["forward"]
    assert (loss1["sent"], loss1["stale"], loss1["received"], loss1["lost"]) == (10, 2, 8, 0)
    loss2 = r["network"]["loss"]["node2"]["forward"]
    # 3 not delivered: 2 dropped by injected faults (not network loss), 1 lost by the network
    assert (loss2["sent"], loss2["received"], loss2["not_delivered"]) == (10, 7, 3)
    assert (loss2["fault_lost"], loss2["fault_silenced"], loss2["lost_by_injected_fault"]) == \
        (1, 1, 2)
    assert loss2["lost"] == loss2["lost_not_injected"] == 1
    assert math.isclose(loss2["loss_fraction"], 0.1)
    assert math.isclose(loss2["injected_fraction"], 0.2)
    assert r["network"]["messages_lost"] == 1 and r["network"]["messages_lost_injected"] == 2
    assert r["network"]["delays"]["node2"]["forward"]["relay_log"]["samples"] == 7
    topics2 = r["network"]["delays"]["node2"]["forward"]["topics"]
    assert topics2["pairing"] == "payload"
    assert topics2["abs_error_max"] < 1e-8
    assert r["network"]["stale_dropped"] == 2
    assert r["stale_samples_dropped"] == 2
    hub = r["network"]["nodes"]["hub"]
    assert math.isclose(hub["rate_hz"], 1000.0, rel_tol=1e-9)
    assert hub["jitter_p99"] < 1e-9


def _analyze_arrays(tmp_path: Path, states: np.ndarray, controller: str = "tcopc"):
    info = run_info(NAMES, 1, DT, states.shape[0], controller, "exact", Q, XI)
    write_bag(tmp_path / "bag", info, states)
    out = tmp_path / "out"
    code = analyze([tmp_path / "bag"], out, figures=False, quiet=True)
    return code, _read(out)


def test_negative_alpha_and_broken_split_are_flagged_with_their_first_step(tmp_path):
    states, _ = _analytic_arrays(n=100)
    sl = T.state_slices(3, 1)
    states[40:, sl["alpha"].start] = -0.5          # node1's damping negative from step 40
    code, r = _analyze_arrays(tmp_path, states)
    assert code == 1
    alpha = _check(r, "alpha_nonnegative")
    assert alpha["status"] == "fail" and alpha["first_step"] == 40
    split = _check(r, "dissipation_split")
    assert split["status"] == "fail" and split["first_step"] == 40
    # The hub's reported energy no longer follows from its α either.
    assert _check(r, "energy_matches_report")["first_step"] == 40


def test_negative_energy_is_flagged_under_tcopc_only(tmp_path):
    states, _ = _analytic_arrays(n=100, forces=(-40.0, 0.0, 0.0), c=0.0)
    code, r = _analyze_arrays(tmp_path / "a", states)
    check = _check(r, "energy_nonnegative")
    assert code == 1 and check["status"] == "fail" and check["first_step"] == 1
    code, r = _analyze_arrays(tmp_path / "b", states, controller="none")
    assert code == 0 and _check(r, "energy_nonnegative")["status"] == "skipped"


def test_missing_steps_are_reported_and_the_recomputation_restarts(tmp_path):
    states, _ = _analytic_arrays(n=100)
    states = np.delete(states, [50, 51], axis=0)
    code, r = _analyze_arrays(tmp_path, states)
    complete = _check(r, "hub_state_complete")
    assert code == 1 and complete["status"] == "fail" and complete["first_step"] == 50
    assert "2 step(s) missing" in complete["detail"]
    assert _check(r, "energy_matches_report")["status"] == "pass"
    assert r["accounting"]["anchored_steps"] == [52]


# ------------------------------------------------------ message-level synthesis
@pytest.fixture(scope="module")
def sine_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("sine")
    truth = synthesize(base / "bag", "paper-sine", duration=0.6, lateness=5e-4,
                       drop_every={("node2", "forward"): 10}, bad_forces={"node3": [100, 200]})
    out = base / "out"
    code = analyze([base / "bag"], out, quiet=True)
    return code, _read(out), truth, out


def test_synthetic_run_reproduces_the_hub_accounting_to_the_bit(sine_run):
    from tcopc_ros.sim.summary import energy_tolerance

    code, r, truth, _out = sine_run
    assert code == 0, r["invariants"]["failed"]
    assert r["accounting"]["energy_max_abs_diff"] == 0.0
    for name in ("energy_matches_report", "dissipated_matches_report",
                 "operator_work_matches_report", "commands_match_output",
                 "forces_used_were_received"):
        assert _check(r, name)["status"] == "pass", _check(r, name)
    sl = T.state_slices(3, 1)
    assert r["min_energy"] == truth.states[:, sl["energy"]].min()
    assert r["min_energy"] >= -energy_tolerance(r["injected_energy"])
    np.testing.assert_allclose(r["dissipation_share"], truth.weights, atol=1e-6)
    assert r["steps"] == truth.steps == 600


def test_synthetic_report_has_every_summary_key(sine_run):
    from tcopc_ros.analysis.runsummary import as_sim_result  # noqa: F401 (module exists)
    from tcopc_ros.sim.engine import run
    from tcopc_ros.sim.summary import summarize

    _code, r, truth, _out = sine_run
    sim_keys = set(summarize(run(truth.scenario.with_overrides(duration=0.01))))
    assert sim_keys <= set(r), sim_keys - set(r)


def test_synthetic_delays_loss_and_rejections_match_what_was_injected(sine_run):
    _code, r, truth, _out = sine_run
    net = r["network"]
    for name in truth.names:
        for direction in ("forward", "backward"):
            relay = net["delays"][name][direction]["relay_log"]
            assert abs(relay["error_mean"] - 5e-4) < 1e-12
            assert abs(relay["error_p99"] - 5e-4) < 1e-12
            assert abs(relay["error_max"] - 5e-4) < 1e-12
            loss = net["loss"][name][direction]
            assert loss["sent"] == truth.sent[(name, direction)]
            assert loss["lost"] == truth.lost[(name, direction)]
            assert loss["received"] == truth.delivered[(name, direction)]
    assert net["loss"]["node2"]["forward"]["lost"] == 60
    assert net["loss"]["node2"]["forward"]["loss_fraction"] == pytest.approx(0.1)
    topics = net["delays"]["node1"]["forward"]["topics"]
    assert topics["pairing"] == "relay seq" and abs(topics["error_mean"] - 5e-4) < 1e-6
    assert net["rejected"]["per_link"] == {"node1": 0, "node2": 0, "node3": 2}
    assert truth.rejected["node3"] == 2
    assert abs(net["nodes"]["hub"]["rate_hz"] - 1000.0) < 1e-6


def test_synthetic_report_md_and_figures(sine_run):
    _code, r, _truth, out = sine_run
    for name in ("states.png", "energy.png", "forces.png", "alpha.png", "dissipation.png",
                 "delays.png"):
        assert (out / name).stat().st_size > 10_000, name
        assert name in r["figures"]
    md = (out / "report.md").read_text()
    assert "All invariants hold" in md and "| node2 | forward | relay_log |" in md


def test_lying_hub_is_flagged_at_its_first_false_report(tmp_path, capsys):
    synthesize(tmp_path / "bag", "paper-impulse", duration=1.0, fault_energy_offset=-0.5,
               fault_after=0.5)
    code = analyze([tmp_path / "bag"], tmp_path / "out", figures=False)
    err = capsys.readouterr().err
    assert code == 1
    r = _read(tmp_path / "out")
    assert r["invariants"]["failed"] == ["energy_matches_report"]
    check = _check(r, "energy_matches_report")
    assert check["first_step"] == 500 and check["first_time"] == pytest.approx(0.5)
    assert check["max_deviation"] == pytest.approx(0.5)
    line = [x for x in err.splitlines() if "energy_matches_report" in x]
    assert len(line) == 1 and "first at step 500 (t = 0.500 s)" in line[0]
    assert "Traceback" not in err
    assert r["exit_code"] == 1


def test_several_bags_one_entry_per_run_and_overlays(tmp_path):
    bags = []
    for label, q in (("q-even", [1, 1, 1]), ("q-load2", [1, 1e-4, 1]), ("q-spare2", [1, 1e4, 1])):
        synthesize(tmp_path / label / "bag", "paper-sine", duration=0.3, q=q, links=False)
        bags.append(tmp_path / label)
    out = tmp_path / "out"
    assert analyze(bags, out, quiet=True) == 0
    r = _read(out)
    assert r["kind"] == "tcopc_ros.analysis.multi"
    assert r["labels"] == ["q-even", "q-load2", "q-spare2"]
    assert [run["label"] for run in r["runs"]] == r["labels"]
    shares = [run["dissipation_share"] for run in r["runs"]]
    assert max(shares[0]) - min(shares[0]) < 1e-6
    assert shares[1][1] > 0.999 and shares[2][1] < 1e-4
    for label in r["labels"]:
        assert (out / "runs" / label / "report.json").is_file()
        assert (out / "runs" / label / "energy.png").is_file()
    for name in ("states.png", "energy.png", "forces.png", "alpha.png", "dissipation.png"):
        assert (out / name).is_file() and name in r["overlay_figures"]
    assert "q-load2" in (out / "report.md").read_text()


def test_compare_sim_reports_differences_and_overlays(tmp_path):
    synthesize(tmp_path / "bag", "paper-impulse", duration=0.3, links=False)
    out = tmp_path / "out"
    assert analyze([tmp_path / "bag"], out, compare_sim=True, quiet=True) == 0
    r = _read(out)
    cmp = r["compare_sim"]
    assert cmp["signals"]["steps_compared"] == 300
    assert set(cmp["summary"]) >= {"min_energy", "hub_speed_peak", "dissipation_share"}
    assert cmp["summary"]["steps"]["diff"] == 0
    # Same scenario and models, delays on nearly the same grid: the trajectories agree up
    # to one-step shifts of the switching instants (y jumps), so compare the position.
    assert cmp["signals"]["position"]["relative"] < 0.2
    assert cmp["signals"]["output"]["rms_diff"] < 0.2 * cmp["signals"]["output"]["sim_peak"]
    for name in ("states.png", "energy.png", "dissipation.png"):
        assert (out / "compare_sim" / name).is_file()


def test_fast_mcap_scan_equals_rosbags_reader(sine_run):
    from rosbags.rosbag2 import Reader

    from tcopc_ros.wire.bag.reader import read_bag

    bag = sine_run[2].path
    raw = read_bag(bag)
    assert not raw.warnings
    expected: dict = {}
    with Reader(bag) as reader:
        for conn, stamp, data in reader.messages():
            rel = conn.topic[len("/tcopc/"):] if conn.topic.startswith("/tcopc/") else conn.topic
            expected.setdefault(rel, []).append((stamp, bytes(data)))
    assert set(expected) == set(raw.topics)
    for rel, msgs in expected.items():
        td = raw.topics[rel]
        assert td.count == len(msgs), rel
        got = sorted((int(s), td.payload(k)) for k, s in enumerate(td.stamps))
        assert got == sorted(msgs), rel


def test_docs_name_every_report_key_and_check(sine_run):
    docs = (Path(__file__).resolve().parents[2] / "docs" / "analyze.md").read_text()
    _code, r, _truth, _out = sine_run
    keys = set(r) | set(r["bag"]) | set(r["run"]) | set(r["accounting"]) | set(r["network"])
    keys |= set(r["network"]["nodes"]["hub"]) | set(r["network"]["loss"]["node1"]["forward"])
    keys |= set(r["network"]["delays"]["node1"]["forward"]["relay_log"])
    keys |= {c["name"] for c in r["invariants"]["checks"]} | set(r["invariants"]["checks"][0])
    missing = sorted(k for k in keys if f"`{k}`" not in docs and f"{k}" not in docs)
    assert not missing, missing
    for option in ("--out", "--compare-sim", "--no-figures", "--no-recover", "--quiet"):
        assert f"`{option}" in docs


def test_damping_force_limit_is_checked_from_the_bag(tmp_path):
    """A run with ``controller.force_max``: the bag's damping forces are within the limit
    (``damping_force_within_limit``) and the carried deficit is named as the limit's."""
    path = edited_file(tmp_path / "limited.yaml", controller={"force_max": 2.0})
    synthesize(tmp_path / "bag", path, duration=1.5)
    code = analyze([tmp_path / "bag"], tmp_path / "out", quiet=True)
    r = _read(tmp_path / "out")
    limit = _check(r, "damping_force_within_limit")
    assert limit["status"] == "pass", limit
    assert "at the limit on 0 steps" not in limit["detail"]      # the limit bound
    energy = _check(r, "energy_nonnegative")
    assert energy["status"] == "fail" and "force_max" in energy["detail"], energy
    assert code == 1
    # without the limit the check does not apply
    assert _check(_read_sine(tmp_path), "damping_force_within_limit")["status"] == "skipped"


def _read_sine(tmp_path: Path) -> dict:
    synthesize(tmp_path / "free", "paper-sine", duration=0.3)
    analyze([tmp_path / "free"], tmp_path / "free-out", quiet=True)
    return _read(tmp_path / "free-out")


def test_device_force_limit_is_checked_from_the_bag(tmp_path):
    """A run with ``hub.force_max``: the hub node's core renders at most the limit, the analysis
    recomputes the energy of the rendered force and recovers the felt force from the recorded
    motion (``device_force_within_limit``); a limit the run did not have is caught."""
    import dataclasses

    from tcopc_ros.analysis.accounting import recompute
    from tcopc_ros.analysis.api import load_recordings
    from tcopc_ros.analysis.invariants import check_device_force

    path = edited_file(tmp_path / "device.yaml", hub={"force_max": 40.0})
    synthesize(tmp_path / "bag", path, duration=1.0)
    analyze([tmp_path / "bag"], tmp_path / "out", quiet=True)
    r = _read(tmp_path / "out")
    device = _check(r, "device_force_within_limit")
    assert device["status"] == "pass" and "at the limit on 0 steps" not in device["detail"]
    for name in ("energy_matches_report", "dissipated_matches_report", "energy_nonnegative",
                 "dissipation_split"):
        assert _check(r, name)["status"] == "pass", _check(r, name)
    assert _check(r, "forces_modified_consistent")["status"] == "skipped"
    rec = load_recordings([tmp_path / "bag"])[0]
    assert recompute(rec).energy[-1] == pytest.approx(rec.state["energy"][-1, 0], abs=1e-9)
    claimed = dataclasses.replace(rec, info=dict(rec.info, device_force_max=30.0))
    assert check_device_force(claimed).status == "fail"
    assert _check(_read_sine(tmp_path), "device_force_within_limit")["status"] == "skipped"


def test_the_robust_hold_is_recomputed_from_the_bag(tmp_path):
    """``hub.model_error_bound``: a robust hold leaves the hub moving (y ≠ 0 on held steps);
    the analysis counts the commanded damping force's power there."""
    from tcopc_ros.analysis.api import load_recordings

    path = edited_file(tmp_path / "robust.yaml", hub={"model_error_bound": 0.2})
    synthesize(tmp_path / "bag", path, duration=2.0)
    assert analyze([tmp_path / "bag"], tmp_path / "out", quiet=True) == 0
    r = _read(tmp_path / "out")
    for name in ("energy_matches_report", "dissipated_matches_report", "energy_nonnegative"):
        assert _check(r, name)["status"] == "pass", _check(r, name)
    st = load_recordings([tmp_path / "bag"])[0].state
    held = st["braked"][:, 0] != 0.0
    assert held.any() and np.abs(st["output"][held]).max() > 0.0     # held, and moving
