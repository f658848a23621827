"""Perturbed reruns of a study's networks (``perturb:``), their spreads and paired verdicts."""

from __future__ import annotations

import copy
import json
import math

import pyarrow.parquet as pq
import pytest
import yaml

from tcopc_ros.cli import study as study_cli
from tcopc_ros.errors import ConfigError
from tcopc_ros.study.run import run_study
from tcopc_ros.study.sampling import perturbed_scenario, sample_network, variant_scenario
from tcopc_ros.study.sensitivity import (
    clopper_pearson,
    paired_verdicts,
    sign_test,
    spread_statistics,
)
from tcopc_ros.study.spec import parse_study

#: Three short random networks, two variants; Q and the operator's force amplitude perturbed.
SMALL = {
    "name": "small",
    "base": "paper-sine",
    "set": {"duration": 0.3},
    "runs": 3,
    "seed": 5,
    "variants": {"tcopc": {}, "tdpa": {"controller.kind": "tdpa"}},
    "vary": {
        "nodes": {"integer": [2, 4]},
        "nodes[*].impedance.m": {"loguniform": [5, 40]},
        "nodes[*].impedance.sign": {"choice": [1, -1]},
        "nodes[*].delay.a": {"uniform": [0.01, 0.3]},
        "controller.q[*]": {"loguniform": [1e-3, 1e3]},
    },
    "require": {"min_active_nodes": 1},
    "report": {"metrics": ["dissipated_total", "hub_speed_peak", "braked_fraction"]},
}


def _study(**changes) -> dict:
    study = copy.deepcopy(SMALL)
    study.update(changes)
    return study


PERTURBED = _study(perturb={"repeats": 2, "paths": ["controller.q[*]", "input.gain"]})


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    out = tmp_path_factory.mktemp("perturbed")
    study = run_study(parse_study(PERTURBED), out, workers=1, figures=True)
    return out, study, pq.read_table(out / "results.parquet").to_pylist()


# ------------------------------------------------------------------ the study file
@pytest.mark.parametrize("perturb, field", [
    ({"repeats": -1}, "perturb.repeats"),
    ({"repeats": 101}, "perturb.repeats"),
    ({"repeats": 2, "relative": 0}, "perturb.relative"),
    ({"repeats": 2, "paths": []}, "perturb.paths"),
    ({"repeats": 2, "paths": ["nodes"]}, "perturb.paths[0]"),
    ({"repeats": 2, "paths": ["nodes[*].impedance.m"]}, "perturb.paths[0]"),
    ({"repeats": 2, "size": 1}, "perturb.size"),
])
def test_bad_perturb_is_a_one_line_error_naming_the_field(perturb, field):
    with pytest.raises(ConfigError) as err:
        parse_study(_study(perturb=perturb))
    assert err.value.field == field


def test_bad_pairs_and_paths_that_hold_no_number(tmp_path):
    with pytest.raises(ConfigError) as err:
        parse_study(_study(report={"paired": [["tcopc", "wave"]]}))
    assert err.value.field == "report.paired[0]"
    spec = parse_study(_study(perturb={"repeats": 1, "paths": ["input.type"]}))
    with pytest.raises(ConfigError) as err:
        run_study(spec, tmp_path, workers=1, figures=False)
    assert err.value.field.startswith("perturb.paths[0]")
    assert not (tmp_path / "results.parquet").exists()


# ------------------------------------------------------------------ the perturbation
def test_the_perturbation_is_deterministic_tiny_and_the_same_under_every_variant():
    spec = parse_study(PERTURBED)
    network = sample_network(spec, 1)
    tcopc, tdpa = (variant_scenario(network.scenario, v) for v in spec.variants)
    assert perturbed_scenario(tcopc, spec.perturb, spec.seed, 1, 0) is tcopc
    q0, gain0 = tcopc["controller"]["q"], tcopc["input"]["gain"]
    seen = set()
    for rerun in (1, 2, 3):
        one = perturbed_scenario(tcopc, spec.perturb, spec.seed, 1, rerun)
        assert one == perturbed_scenario(tcopc, spec.perturb, spec.seed, 1, rerun)
        other = perturbed_scenario(tdpa, spec.perturb, spec.seed, 1, rerun)
        assert other["controller"]["q"] == one["controller"]["q"]
        assert other["input"]["gain"] == one["input"]["gain"]
        q = one["controller"]["q"]
        assert len(q) == len(q0)
        for new, old in zip(q, q0):
            assert new != old and abs(new / old - 1) <= 1.0e-12 * (1 + 1e-3)
        assert one["input"]["gain"] != gain0
        assert abs(one["input"]["gain"] / gain0 - 1) <= 1.0e-12 * (1 + 1e-3)
        seen.add(tuple(q))
        # only the perturbed paths change
        assert {**one, "controller": None, "input": None} == \
            {**tcopc, "controller": None, "input": None}
    assert len(seen) == 3                                      # a new draw per rerun
    assert perturbed_scenario(tcopc, spec.perturb, spec.seed + 1, 1, 1)["controller"]["q"] \
        != perturbed_scenario(tcopc, spec.perturb, spec.seed, 1, 1)["controller"]["q"]


def test_rows_keep_the_rerun_and_the_reruns_differ(perturbed):
    out, study, rows = perturbed
    assert len(rows) == 3 * 3 * 2
    assert [(r["run"], r["perturbation"], r["variant"]) for r in rows[:6]] == [
        (0, 0, "tcopc"), (0, 0, "tdpa"), (0, 1, "tcopc"), (0, 1, "tdpa"), (0, 2, "tcopc"),
        (0, 2, "tdpa")]
    by_key = {(r["run"], r["perturbation"], r["variant"]): r for r in rows}
    for variant in ("tcopc", "tdpa"):
        moved = [by_key[(run, p, variant)]["dissipated_total"]
                 != by_key[(run, 0, variant)]["dissipated_total"]
                 for run in range(3) for p in (1, 2)]
        assert any(moved), variant                  # the reruns really are different runs
    # the per-variant statistics are those of the networks as drawn
    assert study["variants"]["tcopc"]["runs"] == 3
    assert study["perturb"] == {"repeats": 2, "relative": 1e-12,
                                "paths": ["controller.q[*]", "input.gain"]}
    sens = study["sensitivity"]["tcopc"]["metrics"]["dissipated_total"]
    assert sens["networks"] == 3 and 0 <= sens["relative"]["median"] <= sens["relative"]["max"]
    [pair] = study["paired_verdicts"]                       # default: the first vs the others
    assert (pair["a"], pair["b"]) == ("tcopc", "tdpa")
    assert set(pair["metrics"]) == {"dissipated_total", "hub_speed_peak", "braked_fraction"}
    report = (out / "report.md").read_text()
    assert "## Sensitivity to round-off-size perturbations" in report
    assert "### `tcopc` vs `tdpa`" in report
    assert (out / "figures" / "sensitivity.png").is_file()


def test_only_q_perturbed_leaves_tdpa_bit_identical(tmp_path):
    """TDPA does not use Q: perturbing Q alone must leave its reruns equal to the bit, while
    TCoPC's reruns differ (the perturbation reaches the run)."""
    spec = parse_study(_study(perturb={"repeats": 2}))
    study = run_study(spec, tmp_path, workers=1, figures=False)
    assert study["sensitivity"]["tdpa"]["metrics"]["dissipated_total"]["identical"] == 1.0
    assert study["sensitivity"]["tcopc"]["metrics"]["dissipated_total"]["identical"] < 1.0


def test_same_seed_same_rows_bit_for_bit(perturbed, tmp_path):
    out, _, _ = perturbed
    run_study(parse_study(PERTURBED), tmp_path, workers=2, figures=False)
    for name in ("results.parquet", "results.csv", "scenarios.jsonl"):
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name


def test_no_perturbation_keeps_the_output_of_a_study_without_perturb(tmp_path):
    plain, zero = tmp_path / "plain", tmp_path / "zero"
    plain.mkdir()
    zero.mkdir()
    one = run_study(parse_study(SMALL), plain, workers=1, figures=False)
    other = run_study(parse_study(_study(perturb={"repeats": 0})), zero, workers=1,
                      figures=False)
    for name in ("results.parquet", "results.csv", "scenarios.jsonl"):
        assert (plain / name).read_bytes() == (zero / name).read_bytes(), name
    assert "perturbation" not in pq.read_table(plain / "results.parquet").column_names
    for study in (one, other):
        assert "sensitivity" not in study and "paired_verdicts" not in study
        assert "perturb" not in study
    timing = ("compute_time_s", "runs_per_compute_s")

    def untimed(study):
        return {name: {k: v for k, v in entry.items() if k not in timing}
                for name, entry in study["variants"].items()}

    assert untimed(one) == untimed(other)
    assert one["paired"] == other["paired"]


def test_replay_writes_the_perturbed_rerun(perturbed, tmp_path, capsys):
    out, _, _ = perturbed
    spec = parse_study(PERTURBED)
    target = tmp_path / "run2-p2.yaml"
    assert study_cli.main(["--replay", str(out), "2", "--variant", "tcopc",
                           "--perturbation", "2", "--out", str(target)]) == 0
    written = yaml.safe_load(target.read_text())
    expected = perturbed_scenario(variant_scenario(sample_network(spec, 2).scenario,
                                                   spec.variants[0]),
                                  spec.perturb, spec.seed, 2, 2)
    assert written["controller"]["q"] == expected["controller"]["q"]   # exactly
    assert written["input"]["gain"] == expected["input"]["gain"]
    with pytest.raises(SystemExit) as exc:
        study_cli.main(["--replay", str(out), "2", "--variant", "tcopc",
                        "--perturbation", "3", "--out", str(target)])
    assert exc.value.code == 2
    assert "--perturbation" in capsys.readouterr().err


def test_command_line_perturb_and_paired(tmp_path, capsys):
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(_study(runs=2)), encoding="utf-8")
    out = tmp_path / "out"
    assert study_cli.main(["--study", str(path), "--out", str(out), "--workers", "1",
                           "--no-figures", "--perturb", "1", "--perturb-path", "input.gain",
                           "--paired", "tdpa,tcopc"]) == 0
    assert "x 2 reruns" in capsys.readouterr().out
    study = json.loads((out / "study.json").read_text())
    assert study["perturb"]["paths"] == ["input.gain"]
    assert study["study"]["perturb"] == {"repeats": 1, "paths": ["input.gain"]}
    assert [(p["a"], p["b"]) for p in study["paired_verdicts"]] == [("tdpa", "tcopc")]


# ------------------------------------------------------------------ the statistics, by hand
def _rows(values: dict[str, list[list[float]]], flags: dict[str, list[list[bool]]] | None = None):
    rows = []
    for variant, table in values.items():
        for run, reruns in enumerate(table):
            for p, x in enumerate(reruns):
                row = {"run": run, "perturbation": p, "variant": variant, "m": x}
                if flags:
                    row["diverged"] = flags[variant][run][p]
                rows.append(row)
    return rows


#: Five networks, three reruns each. A < B in every rerun on networks 0-2, A > B on 3;
#: network 4 flips: A - B = -1, +1, +1 (lower as drawn, higher by the median).
A = [[1, 1, 1], [0.5, 0.5, 0.5], [1.5, 1.5, 1.5], [4, 4, 4], [1, 3, 3]]
B = [[2, 2, 2]] * 5


def test_paired_verdict_on_a_hand_made_table():
    [pair] = paired_verdicts(_rows({"a": A, "b": B}), [("a", "b")], ["m"], 2, seed=0)
    m = pair["metrics"]["m"]
    assert m["networks"] == 5
    assert m["drawn"] == {"a_lower": 4, "a_higher": 1}
    assert m["all"] == {"a_lower": 3, "a_higher": 1, "mixed": 1}
    assert m["median"] == {"a_lower": 3, "a_higher": 2, "tied": 0}
    assert m["flipped"] == 1
    assert m["a_lower_fraction"] == 0.6
    # exact: P(X >= 3 | 5, lo) = 0.025 and P(X <= 3 | 5, hi) = 0.025 (solved by bisection)
    assert m["ci95"] == pytest.approx([0.14663280, 0.94725505], abs=1e-8)
    assert m["a_lower_fraction_per_rerun"] == [0.6, 0.8]
    assert m["sign_test_p"] == 0.625                 # 2 (C(4,0) + C(4,1)) / 2^4
    ratio = m["median_ratio"]
    assert ratio["networks"] == 5
    assert ratio["median"] == 0.75                   # ratios 0.5, 0.25, 0.75, 2, 1.5
    lo, hi = ratio["ci95"]
    assert 0.25 <= lo <= 0.75 <= hi <= 2
    # reproducible
    again = paired_verdicts(_rows({"a": A, "b": B}), [("a", "b")], ["m"], 2, seed=0)
    assert again == [pair]


def test_paired_verdict_drops_networks_with_a_nonfinite_rerun():
    a = [row[:] for row in A]
    a[3][1] = math.nan
    [pair] = paired_verdicts(_rows({"a": a, "b": B}), [("a", "b")], ["m"], 2, seed=0)
    m = pair["metrics"]["m"]
    assert m["networks"] == 4 and m["all"] == {"a_lower": 3, "a_higher": 0, "mixed": 1}
    assert m["sign_test_p"] == 0.25                  # 2 / 2^3


def test_spread_statistics_on_a_hand_made_table():
    flags = {"a": [[False] * 3] * 4 + [[False, True, True]], "b": [[False] * 3] * 5}
    stats = spread_statistics(_rows({"a": A, "b": B}, flags), ["a", "b"], ["m"], 2)
    m = stats["a"]["metrics"]["m"]
    assert m["networks"] == 5 and m["nonfinite"] == 0
    assert m["identical"] == 0.8
    assert m["relative"]["median"] == 0.0
    assert m["relative"]["max"] == pytest.approx(2 / 3)          # (3 - 1) / 3
    assert m["relative"]["q90"] == pytest.approx(0.6 * 2 / 3)     # numpy's linear quantile
    assert m["above_1pct"] == 0.2 and m["above_10pct"] == 0.2
    assert m["population_range"] == pytest.approx(3.5 - 0.6)      # q95 - q05 as drawn
    assert stats["a"]["flags"]["diverged"] == {"networks": 5, "flipped": 0.2}
    assert stats["b"]["metrics"]["m"]["identical"] == 1.0
    assert stats["b"]["metrics"]["m"]["population_range"] == 0.0
    assert stats["b"]["metrics"]["m"]["relative_to_population"] is None


def test_interval_and_sign_test_edges():
    assert clopper_pearson(0, 10) == (0.0, pytest.approx(1 - 0.025 ** 0.1))
    assert clopper_pearson(10, 10) == (pytest.approx(0.025 ** 0.1), 1.0)
    assert clopper_pearson(0, 0) == (0.0, 1.0)
    assert sign_test(0, 0) == 1.0 and sign_test(2, 2) == 1.0
    assert sign_test(0, 10) == 2 / 1024
    assert sign_test(998, 2) < 1e-290
