"""tcopc_study: study files, sampling, grids, outputs, replay, Dask, the command line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
import yaml

from tcopc_ros.cli import sim as sim_cli
from tcopc_ros.cli import study as study_cli
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import parse_scenario
from tcopc_ros.study.paths import impedance_coefficients, impedance_text, node_is_active
from tcopc_ros.study.run import run_study
from tcopc_ros.study.sampling import sample_network, sample_networks
from tcopc_ros.study.spec import load_study, parse_study

#: A small study: 3 random networks x 2 dt grid points, two variants, short runs.
TINY = {
    "name": "tiny",
    "base": "paper-sine",
    "set": {"duration": 0.15},
    "runs": 3,
    "seed": 11,
    "variants": {"tcopc": {}, "tdpa": {"controller.kind": "tdpa"}},
    "vary": {
        "nodes": {"integer": [2, 4]},
        "nodes[*].impedance.m": {"loguniform": [5, 40]},
        "nodes[*].impedance.sign": {"choice": [1, -1]},
        "nodes[*].delay.a": {"uniform": [0.01, 0.3]},
        "controller.q[*]": {"loguniform": [1e-3, 1e3]},
        "dt": [0.001, 0.002],
    },
    "require": {"min_active_nodes": 1},
}


def _write(tmp_path: Path, study: dict, name: str = "study.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(study), encoding="utf-8")
    return path


def _with(**changes) -> dict:
    study = json.loads(json.dumps(TINY))
    for key, value in changes.items():
        study[key] = value
    return study


# ------------------------------------------------------------------ study-file validation
@pytest.mark.parametrize("study, field", [
    (_with(runz=3), "runz"),
    (_with(vary={"nodes[*].delay.a": {"uniform": [0.3, 0.01]}}), "vary.nodes[*].delay.a.uniform"),
    (_with(vary={"nodes[*].delay.a": {"loguniform": [0, 1]}}), "vary.nodes[*].delay.a.loguniform"),
    (_with(vary={"nodes[*].delay.a": {"uniform": [0, 1], "bounds": [0, 1]}}),
     "vary.nodes[*].delay.a.bounds"),
    (_with(vary={"nodes[*].delay.a": {"normal": [0.1, -1]}}), "vary.nodes[*].delay.a.normal"),
    (_with(vary={"nodes[**].delay.a": [0.1]}), "vary.nodes[**].delay.a"),
    (_with(vary={"dt[*]": [0.001]}), "vary.dt[*]"),
    (_with(vary={"nodes": {"uniform": [2, 8]}}), "vary.nodes"),
    (_with(vary={"dt": 0.001}), "vary.dt"),
    (_with(vary={"dt": [0.001]}, runs=5), "runs"),
    (_with(variants={"bad name": {}}), "variants"),
    (_with(base="no-such-scenario"), "base"),
    (_with(seed=-1), "seed"),
    (_with(require={"min_active_nodes": 1, "tries": 3}), "require.tries"),
])
def test_bad_study_files_are_one_line_errors_naming_the_field(tmp_path, study, field):
    with pytest.raises(ConfigError) as err:
        load_study(_write(tmp_path, study))
    assert err.value.field == field


def test_bad_study_through_the_cli_exits_2_with_one_line(tmp_path, capsys):
    path = _write(tmp_path, _with(variants={"x": {"controller.kindd": "tdpa"}}))
    with pytest.raises(SystemExit) as exit_info:
        study_cli.main(["--study", str(path), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    # issue 19: the unknown key is named as given
    assert err == ("tcopc_study: error: variants.x (run 0): controller.kindd: unknown key; "
                   "expected one of alpha_max, bound_policy, energy_reserve, force_max, "
                   "hub_index, kind, q, reserve_power, solver, tank_capacity, "
                   "tdpn_reserve, wave_impedance, got 'kindd'")
    assert not (tmp_path / "out" / "results.parquet").exists()


def test_malformed_yaml_and_missing_file_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("vary: [unclosed\n", encoding="utf-8")
    for path in (bad, tmp_path / "absent.yaml"):
        with pytest.raises(SystemExit) as exit_info:
            study_cli.main(["--study", str(path), "--out", str(tmp_path / "o")])
        assert exit_info.value.code == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_an_impossible_constraint_is_reported():
    study = _with(vary={"nodes[*].impedance.sign": [1]}, runs=1, require={
        "min_active_nodes": 1, "max_tries": 5})
    study["set"] = {"duration": 0.15, "nodes[*].impedance": "10*s + 5 + 400/s"}
    with pytest.raises(ConfigError, match="require.min_active_nodes"):
        sample_networks(parse_study(study))


# ------------------------------------------------------------------ paths and sampling
def test_impedance_coefficients_round_trip():
    assert impedance_coefficients("10*s + 5 + 400/s", "z") == {"m": 10, "b": 5, "k": 400,
                                                                "sign": 1}
    text = impedance_text({"m": 0.1 + 0.2, "b": -5.0, "k": 1e-3, "sign": -1})
    assert impedance_coefficients(text, "z") == pytest.approx(
        {"m": -(0.1 + 0.2), "b": 5.0, "k": -1e-3, "sign": 1}, rel=1e-15)
    assert impedance_coefficients("2*s + 1", "z")["k"] == 0
    with pytest.raises(ConfigError, match="m\\*s \\+ b \\+ k/s"):
        impedance_coefficients("1/(s + 1)", "z")
    assert node_is_active({"impedance": "-10*s - 5 - 400/s"}, "z")
    assert not node_is_active({"impedance": "10*s + 5"}, "z")


def test_same_seed_same_networks_bit_for_bit_and_prefix_stable():
    spec = parse_study(TINY)
    first = [json.dumps(n.scenario, sort_keys=True) for n in sample_networks(spec)]
    again = [json.dumps(n.scenario, sort_keys=True) for n in sample_networks(parse_study(TINY))]
    assert first == again
    other = [json.dumps(n.scenario, sort_keys=True)
             for n in sample_networks(parse_study(_with(seed=12)))]
    assert other != first
    # more runs: the first networks of each grid point's draws are the same
    bigger = sample_networks(parse_study(_with(runs=5)))
    assert [bigger[j].values for j in range(3)] == [n.values for n in sample_networks(spec)[:3]]


def test_sampled_networks_respect_the_study():
    networks = sample_networks(parse_study(TINY))
    assert len(networks) == 6
    for n in networks:
        scenario = parse_scenario(n.scenario)          # every one is a valid scenario
        assert 2 <= len(scenario.nodes) <= 4
        assert len(scenario.controller.q) == len(scenario.nodes)
        assert any(node_is_active(node, "z") for node in n.scenario["nodes"])
        for i, node in enumerate(n.scenario["nodes"]):
            assert 0.01 <= node["delay"]["a"] <= 0.3
            assert n.values[f"nodes[{i}].delay.a"] == node["delay"]["a"]
        assert n.scenario["dt"] == [0.001, 0.002][n.grid_point]


def test_grid_product_order_and_common_random_numbers():
    study = _with(runs=2, vary={
        "nodes[*].delay.a": {"uniform": [0.01, 0.3]},
        "controller.alpha_max": [10, 20],
        "nodes[1].delay.split": {"linspace": [0.2, 0.8, 3]},
    })
    networks = sample_networks(parse_study(study))
    assert len(networks) == 2 * 3 * 2
    points = [(n.values["controller.alpha_max"], n.values["nodes[1].delay.split"])
              for n in networks[::2]]
    assert points == [(10, 0.2), (10, 0.5), (10, 0.8), (20, 0.2), (20, 0.5), (20, 0.8)]
    # replicate j draws the same random delays at every grid point
    delays = {(n.replicate, n.values["nodes[0].delay.a"]) for n in networks}
    assert len(delays) == 2


def test_an_entry_draws_the_same_values_whatever_the_other_entries():
    plain = sample_networks(parse_study(_with(runs=2)))
    extra = _with(runs=2)
    extra["vary"] = {"controller.alpha_max": [50, 500], **extra["vary"]}
    swept = sample_networks(parse_study(extra))
    assert len(swept) == 2 * len(plain)
    for n in swept:  # grid point = alpha index * 2 + dt index
        same = next(p for p in plain
                    if p.replicate == n.replicate and p.grid_point == n.grid_point % 2)
        assert {k: v for k, v in n.values.items() if k != "controller.alpha_max"} == same.values


def test_normal_with_bounds_and_shared_draws():
    study = _with(runs=20, vary={
        "nodes[*].delay.a": {"normal": [0.1, 0.2], "bounds": [0.05, 0.12]},
        "nodes[*].follower_bandwidth": {"loguniform": [30, 300], "shared": True},
    })
    study.pop("require")
    for n in sample_networks(parse_study(study)):
        nodes = n.scenario["nodes"]
        assert all(0.05 <= node["delay"]["a"] <= 0.12 for node in nodes)
        assert len({node["follower_bandwidth"] for node in nodes}) == 1


# ------------------------------------------------------------------ outputs, replay
@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """The tiny study run once in this process (workers=1)."""
    out = tmp_path_factory.mktemp("tiny")
    spec = parse_study(TINY)
    study = run_study(spec, out, workers=1, figures=True)
    return spec, out, study


def test_output_files_and_columns(tiny_study):
    spec, out, study = tiny_study
    for name in ("results.parquet", "results.csv", "study.json", "scenarios.jsonl", "report.md",
                 "figures/distributions.png", "figures/vs-nodes.png"):
        assert (out / name).is_file(), name
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 6 * 2
    assert pacsv.read_csv(out / "results.csv").num_rows == table.num_rows
    columns = table.column_names
    for column in ("run", "grid_point", "replicate", "variant", "attempts", "nodes",
                   "nodes[3].delay.a", "controller.q[0]", "dt", "summary.dt", "node_names",
                   "n_nodes", "min_energy", "diverged", "passive", "dissipated_energy[3]",
                   "dissipated_energy.max", "final_position[0]"):
        assert column in columns, column
    rows = table.to_pylist()
    assert [(r["run"], r["variant"]) for r in rows[:4]] == [
        (0, "tcopc"), (0, "tdpa"), (1, "tcopc"), (1, "tdpa")]
    for r in rows:
        assert 1 <= r["active_nodes"] <= r["n_nodes"]
        present = r["n_nodes"]
        assert r["nodes"] == present
        assert (r["nodes[3].delay.a"] is None) == (present < 4)
        assert (r["dissipated_energy[3]"] is None) == (present < 4)
        assert r["summary.dt"] == r["dt"]
    info = json.loads((out / "study.json").read_text())
    assert info["variants_order"] == ["tcopc", "tdpa"]
    tcopc = info["variants"]["tcopc"]
    assert tcopc["runs"] == 6 and 0 <= tcopc["passive_fraction"] <= 1
    assert set(tcopc["metrics"]["min_energy"]) >= {"median", "q05", "q95", "count"}
    assert "dissipated_energy[0]" not in tcopc["metrics"]
    assert info["paired"]["by_variant"]["tdpa"]["both_stable"] <= 6
    compared = info["paired"]["metrics"]["tdpa"]["hub_speed_peak"]
    assert compared["networks"] == 6
    assert 0 <= compared["variant_lower"] + compared["variant_higher"] <= 1
    assert "| tdpa |" in (out / "report.md").read_text()


def _assert_same_files(one: Path, other: Path) -> None:
    """The two studies' result tables are the same, byte for byte (NaN included)."""
    for name in ("results.parquet", "results.csv", "scenarios.jsonl"):
        assert (one / name).read_bytes() == (other / name).read_bytes(), name


def test_same_seed_same_results_bit_for_bit(tiny_study, tmp_path):
    spec, out, _ = tiny_study
    run_study(parse_study(TINY), tmp_path, workers=2, figures=False)
    _assert_same_files(tmp_path, out)


def test_replay_round_trip_through_tcopc_sim(tiny_study, tmp_path, capsys):
    _, out, _ = tiny_study
    target = tmp_path / "run4.yaml"
    assert study_cli.main(["--replay", str(out), "4", "--variant", "tdpa",
                           "--out", str(target)]) == 0
    assert sim_cli.main(["--scenario", str(target), "--no-figures",
                         "--out", str(tmp_path / "sim")]) == 0
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    row = next(r for r in pq.read_table(out / "results.parquet").to_pylist()
               if r["run"] == 4 and r["variant"] == "tdpa")
    assert summary["controller"] == "tdpa"
    for key in ("min_energy", "dissipated_total", "hub_speed_peak", "steps"):
        assert summary[key] == row[key]
    with pytest.raises(SystemExit) as exit_info:   # several variants: --variant needed
        study_cli.main(["--replay", str(out), "4", "--out", str(target)])
    assert exit_info.value.code == 2
    assert "--variant" in capsys.readouterr().err


def test_dask_local_cluster_gives_identical_results(tiny_study, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, out, _ = tiny_study
    # one in-process worker, reached over TCP on loopback like a remote cluster
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        run_study(parse_study(TINY), tmp_path, scheduler=cluster.scheduler_address,
                  figures=False)
    _assert_same_files(tmp_path, out)


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    path = _write(tmp_path, _with(runs=1))
    with pytest.raises(SystemExit) as exit_info:
        study_cli.main(["--study", str(path), "--out", str(tmp_path / "o"),
                        "--scheduler", "tcp://127.0.0.1:9"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tcopc_study: error: --scheduler: expected")


def test_tiny_study_end_to_end_through_the_cli(tmp_path, capsys):
    path = _write(tmp_path, _with(runs=2))
    assert study_cli.main(["--study", str(path), "--out", str(tmp_path / "o"),
                           "--workers", "2", "--no-figures"]) == 0
    printed = capsys.readouterr()
    assert "8 runs (4 networks x 2 variants)" in printed.out
    assert "runs" in printed.err                    # the progress bar
    full = pq.read_table(tmp_path / "o" / "results.parquet").to_pylist()
    assert len(full) == 8
    # --runs 1: the first draw of each grid point, the same networks as in the 2-run study
    assert study_cli.main(["--study", str(path), "--out", str(tmp_path / "o1"), "--runs", "1",
                           "--workers", "1", "--no-figures"]) == 0
    first = pq.read_table(tmp_path / "o1" / "results.parquet").to_pylist()
    assert [r["min_energy"] for r in first] == [r["min_energy"] for r in full
                                                if r["replicate"] == 0]


def test_ctrl_c_stops_the_workers_and_writes_nothing(tmp_path):
    study = _with(runs=40, set={"duration": 2.0})
    path = _write(tmp_path, study)
    out = tmp_path / "o"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # Ctrl-C raises KeyboardInterrupt in the child even when this test runs with SIGINT
    # ignored (a suite started in the background): Python would then keep it ignored.
    launcher = ("import runpy, signal, sys; signal.signal(signal.SIGINT, "
                "signal.default_int_handler); sys.argv[0] = 'tcopc_study'; "
                "runpy.run_module('tcopc_ros.cli.study', run_name='__main__')")
    proc = subprocess.Popen([sys.executable, "-c", launcher, "--study", str(path),
                             "--out", str(out), "--workers", "2", "--group-size", "1"],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:      # wait for the first finished run
            line = proc.stderr.readline()
            if "runs" in line or not line:
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)  # a ceiling for a loaded machine
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130
    assert "interrupted" in err and "Traceback" not in err
    assert not (out / "results.parquet").exists()


# ------------------------------------------------------------------ docs and shipped studies
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["robustness.yaml", "bounds.yaml"])
def test_shipped_studies_are_valid(name):
    from tcopc_ros.study.run import check_variants

    spec = load_study(REPO / "studies" / name)
    assert spec.total_runs >= 100
    check_variants(spec, sample_network(spec, 0))


def test_study_example_in_docs_parses(tmp_path):
    import re

    from tcopc_ros.study.spec import read_study_yaml

    text = (REPO / "docs" / "study.md").read_text(encoding="utf-8")
    block = re.search(r"```yaml\n(.*?)```", text, re.S).group(1)
    spec = parse_study(read_study_yaml(block, "docs/study.md"))
    assert spec.grid_points == 2 and spec.runs == 200
    assert [v.name for v in spec.variants] == ["tcopc", "tdpa", "bounded"]
    assert sample_network(spec, 250).scenario["dt"] == 0.002


def test_groups_keep_a_networks_variants_together():
    from tcopc_ros.study.execute import make_groups

    tasks = [(run, variant, {}) for run in range(5) for variant in ("a", "b", "c")]
    groups = make_groups(tasks, 4)
    assert [[t[0] for t in g] for g in groups] == [[0, 0, 0, 1, 1, 1], [2, 2, 2, 3, 3, 3],
                                                  [4, 4, 4]]
    assert sum(groups, []) == tasks
    assert make_groups(tasks, 100) == [tasks] and make_groups([], 3) == []


def test_study_runs_are_tcopc_sim_runs(tmp_path):
    """Every study row is the summary tcopc_sim's engine writes for that scenario."""
    from tcopc_ros.sim.engine import run
    from tcopc_ros.sim.summary import summarize

    study = run_study(parse_study(TINY), tmp_path, workers=1, figures=False)
    assert study["run"]["engine"] == "compiled"
    assert all(v["compute_time_s"] > 0 for v in study["variants"].values())
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    scenarios = [json.loads(line) for line in
                 (tmp_path / "scenarios.jsonl").read_text().splitlines()]
    assert len(rows) == 12
    from tcopc_ros.study.sampling import variant_scenario

    spec = parse_study(TINY)
    variants = {v.name: v for v in spec.variants}
    for row in rows:
        raw = variant_scenario(scenarios[row["run"]]["scenario"], variants[row["variant"]])
        single = summarize(run(parse_scenario(raw), engine="reference"))
        for key in ("diverged", "passive", "braked_steps", "steps"):
            assert row[key] == single[key]
        for key in ("min_energy", "dissipated_total", "hub_speed_peak"):
            assert row[key] == pytest.approx(single[key], rel=1e-9, abs=1e-9)

