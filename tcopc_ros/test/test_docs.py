"""The documentation's examples work as written."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from tcopc_ros.scenario import parse_scenario
from tcopc_ros.sim.engine import run
from tcopc_ros.sim.summary import summarize

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_scenario_example_in_docs_parses_and_runs(tmp_path):
    text = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    block = re.search(r"```yaml\n(.*?)```", text, re.S).group(1)
    (tmp_path / "delays.csv").write_text("time,delay\n0,0.05\n5,0.08\n10,0.05\n")
    raw = yaml.safe_load(block)
    raw["duration"] = 1.0
    scenario = parse_scenario(raw, base_dir=tmp_path)
    assert scenario.node_names == ["wall", "tool", "recorded"]
    summary = summarize(run(scenario))
    assert not summary["diverged"]
    assert summary["min_energy"] >= -1e-9


def test_readme_names_the_two_commands():
    readme = (DOCS.parent / "README.md").read_text(encoding="utf-8")
    assert "./scripts/demo" in readme and "./scripts/test" in readme
    for name in ("method.md", "models.md", "scenarios.md", "cli.md", "results.md"):
        assert (DOCS / name).is_file()
        assert f"docs/{name}" in readme
