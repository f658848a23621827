"""Family studies (issue 16): several families of networks under one set of variants.

* the shipped studies/baselines.yaml is valid: five families, the same seven variants;
* a small family study through the CLI writes every family's study, the combined table
  with a ``family`` column, families.json with the family x variant table and a report;
* each family's rows are those of the same family run as an ordinary study (bit for bit);
* bad family files are one-line errors naming the field.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tcopc_ros.cli import study as study_cli
from tcopc_ros.errors import ConfigError
from tcopc_ros.study.families import (
    TABLE_COLUMNS,
    family_table,
    load_family_study,
    markdown_table,
)
from tcopc_ros.study.spec import MAX_VARIANTS

ROOT = Path(__file__).resolve().parents[2]


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


FAMILY = """
base: paper-sine
set: {{duration: 0.3}}
runs: 3
seed: {seed}
vary:
  nodes: {{integer: [2, 3]}}
  nodes[*].impedance.sign: {{choice: [{signs}]}}
  nodes[*].delay.a: {{uniform: [0.01, 0.1]}}
"""


@pytest.fixture
def family_study(tmp_path) -> Path:
    (tmp_path / "fam").mkdir()
    write(tmp_path / "fam" / "a.yaml", FAMILY.format(seed=1, signs="1, -1"))
    write(tmp_path / "fam" / "b.yaml", FAMILY.format(seed=2, signs="1"))
    return write(tmp_path / "families.yaml", """
name: fams
families:
  mixed: fam/a.yaml
  passive: fam/b.yaml
variants:
  tcopc: {controller.kind: tcopc}
  tdpn: {controller.kind: tdpn}
  wave: {controller.kind: wave, controller.wave_impedance: 50}
""")


def test_shipped_baselines_study_is_valid():
    fs = load_family_study(ROOT / "studies" / "baselines.yaml")
    assert [name for name, _ in fs.families] == ["mixed", "passive", "channel", "hub-index",
                                                   "many"]
    assert fs.variants == ["tcopc", "tcopc-bounded", "tdpa", "tdpa-hub-index", "tdpn", "wave",
                           "none"]
    for _, spec in fs.families:
        assert [v.name for v in spec.variants] == fs.variants
    channel = dict(fs.families)["channel"]
    paths = {v.path.text for v in channel.variations}
    assert "nodes[*].faults.backward.loss" in paths and "fault_seed" in paths


def test_family_study_through_the_cli(family_study, tmp_path, capsys):
    out = tmp_path / "out"
    assert study_cli.main(["--study", str(family_study), "--out", str(out), "--workers", "1",
                           "--no-figures"]) == 0
    printed = capsys.readouterr().out
    assert "fams: 18 runs in 2 families" in printed and "| passive | wave |" in printed
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 18 and list(table[0])[0] == "family"
    assert {r["family"] for r in table} == {"mixed", "passive"}
    result = json.loads((out / "families.json").read_text())
    assert result["families_order"] == ["mixed", "passive"]
    for family in ("mixed", "passive"):
        study = json.loads((out / family / "study.json").read_text())
        assert result["families"][family]["table"] == family_table(study)
        rows = pq.read_table(out / family / "results.parquet").to_pylist()
        mine = [{k: v for k, v in r.items() if k != "family"} for r in table
                if r["family"] == family]
        assert [{k: v for k, v in r.items() if k in row} for r, row in zip(mine, rows)] == rows
    passive = result["families"]["passive"]["table"]
    assert passive["tdpn"]["channel_passive"] == 1.0 and passive["wave"]["channel_passive"] == 1.0
    assert set(passive["tcopc"]) == {key for key, _, _ in TABLE_COLUMNS}
    report = (out / "report.md").read_text()
    assert markdown_table(result) in report


def test_each_family_equals_its_own_study(family_study, tmp_path):
    out = tmp_path / "out"
    study_cli.main(["--study", str(family_study), "--out", str(out), "--workers", "1",
                    "--no-figures"])
    single = write(tmp_path / "single.yaml", (tmp_path / "fam" / "b.yaml").read_text() + """
name: fams-passive
variants:
  tcopc: {controller.kind: tcopc}
  tdpn: {controller.kind: tdpn}
  wave: {controller.kind: wave, controller.wave_impedance: 50}
""")
    (tmp_path / "fam" / "single.yaml").write_text(single.read_text())
    study_cli.main(["--study", str(tmp_path / "fam" / "single.yaml"), "--out",
                    str(tmp_path / "one"), "--workers", "1", "--no-figures"])
    drop = {"compute_time_s"}
    a = pq.read_table(out / "passive" / "results.parquet").to_pylist()
    b = pq.read_table(tmp_path / "one" / "results.parquet").to_pylist()
    assert [{k: v for k, v in r.items() if k not in drop} for r in a] == \
        [{k: v for k, v in r.items() if k not in drop} for r in b]


def test_shipped_usable_study_is_valid():
    """studies/usable.yaml: every variant it names is one the study limit allows."""
    fs = load_family_study(ROOT / "studies" / "usable.yaml")
    assert fs.variants[0] == "tdpa" and len(fs.variants) > 32      # more than the old limit
    assert "tcopc-robust-reserve" in fs.variants


@pytest.mark.parametrize("count, ok", [(MAX_VARIANTS, True), (MAX_VARIANTS + 1, False)])
def test_the_variant_limit(tmp_path, count, ok):
    (tmp_path / "fam").mkdir()
    write(tmp_path / "fam" / "a.yaml", FAMILY.format(seed=1, signs="1"))
    variants = "".join(f"  v{i}: {{input.gain: {i + 1}}}\n" for i in range(count))
    path = write(tmp_path / "f.yaml", "families: {a: fam/a.yaml}\nvariants:\n" + variants)
    if ok:
        assert len(load_family_study(path).variants) == count
        return
    with pytest.raises(ConfigError) as info:
        load_family_study(path)
    assert info.value.field == "variants" and str(MAX_VARIANTS) in str(info.value)


@pytest.mark.parametrize("text, field", [
    ("families: {a: missing.yaml}", "families.a"),
    ("families: []", "families"),
    ("families: {a: fam/a.yaml}\nruns: 3", "study.runs"),
    ("families: {a: fam/bad.yaml}", "families.a.variants"),
])
def test_bad_family_studies_name_the_field(tmp_path, text, field):
    (tmp_path / "fam").mkdir()
    write(tmp_path / "fam" / "a.yaml", FAMILY.format(seed=1, signs="1"))
    write(tmp_path / "fam" / "bad.yaml", FAMILY.format(seed=1, signs="1")
          + "variants: {x: {controller.kind: tcopc}}\n")
    path = write(tmp_path / "f.yaml", text)
    with pytest.raises(ConfigError) as info:
        load_family_study(path)
    assert info.value.field == field


def test_bad_family_study_through_the_cli_is_one_line(tmp_path, capsys):
    path = write(tmp_path / "f.yaml", "families: {a: nothing.yaml}")
    with pytest.raises(SystemExit) as exit_info:
        study_cli.main(["--study", str(path), "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "families.a" in err
