"""``tcopc_sim``: outputs, strict JSON and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tcopc_ros.cli import sim as cli
from tcopc_ros.sim.figures import FIGURES

REQUIRED_KEYS = {"scenario", "controller", "solver", "dt", "steps", "nodes", "diverged",
                 "min_energy", "hub_energy_max", "injected_energy", "hub_speed_peak",
                 "hub_speed_final", "dissipated_energy", "dissipation_share"}


def test_writes_summary_and_figures(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["--scenario", "paper-impulse", "--duration", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert REQUIRED_KEYS <= set(summary)
    assert summary["nodes"] == ["node1", "node2", "node3"]
    assert summary["steps"] == 1000
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_diverged_run_writes_valid_json_with_nulls(tmp_path):
    out = tmp_path / "none"
    code = cli.main(["--scenario", "paper-impulse", "--controller", "none", "--duration", "2",
                     "--no-figures", "--out", str(out)])
    assert code == 0
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    summary = json.loads(text)
    assert summary["diverged"] is True
    assert summary["settling_time"] is None


def test_q_override_and_solver(tmp_path):
    out = tmp_path / "q"
    assert cli.main(["--scenario", "paper-sine", "--q", "1,1e-4,1", "--duration", "8",
                     "--no-figures", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dissipation_share"][1] > 0.999


@pytest.mark.parametrize("args,needle", [
    (["--scenario", "no-such-scenario"], "scenario"),
    (["--scenario", "paper-impulse", "--dt", "0"], "--dt"),
    (["--scenario", "paper-impulse", "--duration", "-3"], "--duration"),
    (["--scenario", "paper-impulse", "--q", "1,2"], "controller.q"),
    (["--scenario", "paper-impulse", "--q", "1,-1,1"], "positive-definite"),
    (["--scenario", "paper-impulse", "--q", "a,b,c"], "--q"),
    (["--scenario", "paper-impulse", "--controller", "pid"], "--controller"),
])
def test_bad_arguments_give_one_line_and_exit_2(tmp_path, args, needle):
    proc = subprocess.run([sys.executable, "-m", "tcopc_ros.cli.sim", *args, "--out",
                           str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "x" / "summary.json").exists()


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = subprocess.run([sys.executable, "-m", "tcopc_ros.cli.sim", "--scenario",
                           "paper-impulse", "--out", str(blocker / "sub")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--out" in proc.stderr
