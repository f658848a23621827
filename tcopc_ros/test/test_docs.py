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


def _anchors(md: str) -> set[str]:
    """GitHub-style anchors of a markdown file's headings."""
    out = set()
    for line in md.splitlines():
        if line.startswith("#"):
            text = line.lstrip("#").strip().lower()
            text = re.sub(r"[^\w\- ]", "", text).replace(" ", "-")
            out.add(text)
    return out


def test_relative_links_in_the_docs_resolve():
    """Every relative link of README.md and docs/*.md names a file that exists (and a heading)."""
    root = DOCS.parent
    broken = []
    for page in [root / "README.md", *sorted(DOCS.glob("*.md"))]:
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://|mailto:", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.name}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(
                    dest.read_text(encoding="utf-8")):
                broken.append(f"{page.name}: {target} (no such heading)")
    assert not broken, "\n".join(broken)
