"""tcopc_analyze says when a run is incomplete (issue 12, item 3): line, report, exit 3.

Synthetic bags of a run whose hub was killed part-way (``run/info`` plans the whole
scenario, ``hub/state`` stops, no final hub status in ``/diagnostics``), stopped by a
signal, that diverged (complete: the hub ended the run itself), and complete ones.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from tcopc_ros.analysis import analyze
from tcopc_ros.analysis.api import EXIT_INCOMPLETE, EXIT_INVARIANT, EXIT_OK
from tcopc_ros.analysis.synthetic import synthesize


def _analyze(bags: list[Path], out: Path) -> tuple[int, dict, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    code = analyze(bags, out, figures=False, stdout=stdout, stderr=stderr)
    report = json.loads((out / "report.json").read_text())
    return code, report, stdout.getvalue(), (out / "report.md").read_text()


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    base = tmp_path_factory.mktemp("incomplete")
    made = {
        # killed after its first diagnostics (the hub publishes them once per second)
        "killed": synthesize(base / "killed" / "bag", "paper-sine", duration=3.0,
                             stop_after=1.5, diagnostics=True),
        "stopped": synthesize(base / "stopped" / "bag", "paper-sine", duration=2.0,
                              stop_after=0.7, stopped_by="SIGINT", diagnostics=True),
        "complete": synthesize(base / "complete" / "bag", "paper-sine", duration=1.2,
                               diagnostics=True),
        "diverged": synthesize(base / "diverged" / "bag", "paper-sine", duration=2.0,
                               controller="none", diagnostics=True),
        "lying": synthesize(base / "lying" / "bag", "paper-sine", duration=2.0,
                            stop_after=0.7, fault_energy_offset=-0.5, fault_after=0.3,
                            diagnostics=True),
        "nodiag": synthesize(base / "nodiag" / "bag", "paper-sine", duration=2.0,
                             stop_after=0.7),
    }
    return base, made


def test_killed_hub_is_incomplete_in_line_report_and_exit_code(bags, tmp_path):
    base, made = bags
    code, r, line, md = _analyze([base / "killed" / "bag"], tmp_path / "out")
    assert made["killed"].steps == 1500
    assert code == EXIT_INCOMPLETE == 3
    assert r["complete"] is False and r["exit_code"] == 3
    c = r["completion"]
    assert (c["steps"], c["steps_planned"]) == (1500, 3000)
    assert c["hub_final_status"] is None and c["hub_final_missing"] is True
    assert r["invariants"]["hold"]                   # what was recorded is still correct
    assert "INCOMPLETE" in line and "1500 of 3000 steps" in line, line
    assert "final state" in line and "invariants hold" in line, line
    assert "**Incomplete run:**" in md and "1500 of 3000" in md, md[:600]


def test_stopped_by_a_signal_is_incomplete(bags, tmp_path):
    base, _made = bags
    code, r, line, _md = _analyze([base / "stopped" / "bag"], tmp_path / "out")
    assert code == EXIT_INCOMPLETE and r["complete"] is False
    c = r["completion"]
    assert c["hub_final_status"] == "stopped" and c["hub_final_missing"] is False
    assert "stopped" in line and "700 of 2000 steps" in line, line


@pytest.mark.parametrize("name, status", [("complete", "completed"), ("diverged", "diverged")])
def test_complete_and_diverged_runs_are_complete(bags, tmp_path, name, status):
    base, made = bags
    code, r, line, md = _analyze([base / name / "bag"], tmp_path / "out")
    assert code == EXIT_OK and r["complete"] is True, r["completion"]
    assert r["completion"]["hub_final_status"] == status
    assert r["completion"]["hub_final_source"] == "/diagnostics"
    assert "INCOMPLETE" not in line and "Incomplete" not in md
    if name == "diverged":
        assert made[name].steps < 2000          # ended by the hub itself, not cut short


def test_failed_invariant_wins_over_incomplete(bags, tmp_path):
    base, _made = bags
    code, r, line, _md = _analyze([base / "lying" / "bag"], tmp_path / "out")
    assert code == EXIT_INVARIANT and r["complete"] is False and r["exit_code"] == 1
    assert "INCOMPLETE" in line and "FAILED" in line, line


def test_without_diagnostics_the_steps_decide(bags, tmp_path):
    base, _made = bags
    code, r, line, _md = _analyze([base / "nodiag" / "bag"], tmp_path / "out")
    assert code == EXIT_INCOMPLETE and r["complete"] is False
    c = r["completion"]
    assert c["hub_final_status"] is None and c["hub_final_missing"] is None   # not recorded
    assert "700 of 2000 steps" in line


def test_run_folder_summary_is_the_fallback(bags, tmp_path):
    """No hub status in /diagnostics, but the run folder's logs/hub.summary.json has it."""
    import shutil

    base, _made = bags
    run = tmp_path / "run"
    shutil.copytree(base / "nodiag", run)
    (run / "logs").mkdir()
    (run / "logs" / "hub.summary.json").write_text(json.dumps({"status": "stopped",
                                                                "steps": 700}))
    _code, r, _line, _md = _analyze([run], tmp_path / "out")
    c = r["completion"]
    assert c["hub_final_status"] == "stopped" and c["hub_final_source"] == "logs/hub.summary.json"


def test_several_runs_exit_3_when_one_is_incomplete(bags, tmp_path):
    base, _made = bags
    code, r, line, md = _analyze([base / "complete" / "bag", base / "killed" / "bag"],
                                 tmp_path / "out")
    assert code == EXIT_INCOMPLETE and r["complete"] is False and r["exit_code"] == 3
    assert r["incomplete"] == ["killed"]
    assert "INCOMPLETE" in md


def test_cli_exit_status(bags, tmp_path):
    from tcopc_ros.cli.analyze import main

    base, _made = bags
    assert main([str(base / "killed" / "bag"), "--out", str(tmp_path / "o"), "--no-figures",
                 "--quiet"]) == 3
    assert main([str(base / "complete" / "bag"), "--out", str(tmp_path / "p"), "--no-figures",
                 "--quiet"]) == 0
