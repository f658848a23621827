"""Architecture rules that a refactor could silently break.

- The core and the offline simulator never import rclpy (one core, two drivers).
- The hub's per-tick logic and the relay's delay models do not load python-control
  (its import costs ~2 s of CPU per process; only the remote node's model build needs it),
  nor numba (only a compiled hub step loads it).
"""

from __future__ import annotations

import subprocess
import sys

import pytest


def _loaded(modules: list[str]) -> set[str]:
    code = ("import sys\n" + "".join(f"import {m}\n" for m in modules)
            + "print(' '.join(sorted(k.split('.')[0] for k in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    return set(out.stdout.split())


@pytest.mark.parametrize("modules", [
    ["tcopc_ros.core", "tcopc_ros.scenario"],
    ["tcopc_ros.sim.engine", "tcopc_ros.sim.simulator", "tcopc_ros.sim.summary"],
])
def test_core_and_simulator_do_not_import_rclpy(modules):
    assert "rclpy" not in _loaded(modules)


def test_hub_logic_and_delay_models_do_not_load_python_control():
    loaded = _loaded(["tcopc_ros.wire.hub_driver", "tcopc_ros.core.delay", "tcopc_ros.wire.topics",
                      "tcopc_ros.wire.cdr", "tcopc_ros.wire.samples"])
    assert "control" not in loaded
    assert "rclpy" not in loaded
    # numba (≈ 0.75 s of CPU to import and set up) only where the compiled step is asked for
    assert "numba" not in loaded


# ------------------------------------------------------------------ layering
#: What each part of the package may import (besides itself): core ← wire ← nodes,
#: analysis, simulator ← command-line front ends. ``errors`` and ``console`` are the floor.
LAYERS = {
    "core": {"errors"},
    "scenario": {"core", "errors"},
    "wire": {"core", "scenario", "errors"},
    "sim": {"core", "scenario", "wire", "errors", "console"},
    "analysis": {"core", "scenario", "wire", "sim", "errors", "console"},
    "ros": {"core", "scenario", "wire", "errors", "console"},
    "study": {"core", "scenario", "wire", "sim", "errors", "console"},
    "cli": {"core", "scenario", "wire", "sim", "analysis", "ros", "study", "errors", "console"},
    "console": {"errors"},
    "errors": set(),
}


def _package_imports():
    """(part, imported part, file) for every import of another part of tcopc_ros."""
    import ast
    from pathlib import Path

    pkg = Path(__file__).resolve().parents[1] / "tcopc_ros"
    for path in sorted(pkg.rglob("*.py")):
        rel = path.relative_to(pkg).parts
        part = rel[0].removesuffix(".py")
        if part == "__init__":
            continue
        depth = len(rel) - 1  # folders below the package
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    up = node.level - 1
                    base = list(rel[:-1])[:len(rel) - 1 - up] if up <= depth else None
                    if base is None:
                        continue
                    dotted = base + (node.module.split(".") if node.module else [])
                    if not dotted:  # "from .. import x": x is a part
                        dotted = [a.name for a in node.names]
                    targets = [dotted[0]] if node.module or not base else [base[0]]
                elif node.module and node.module.startswith("tcopc_ros."):
                    targets = [node.module.split(".")[1]]
            elif isinstance(node, ast.Import):
                targets = [a.name.split(".")[1] for a in node.names
                           if a.name.startswith("tcopc_ros.")]
            for target in targets:
                if target != part:
                    yield part, target, path.relative_to(pkg)


def test_parts_import_only_the_layers_below():
    wrong = [f"{path}: {part} imports {target}" for part, target, path in _package_imports()
             if target in LAYERS and target not in LAYERS.get(part, set())]
    assert not wrong, "\n".join(wrong)


def test_nothing_below_the_nodes_imports_rclpy():
    loaded = _loaded(["tcopc_ros.wire.topics", "tcopc_ros.wire.cdr", "tcopc_ros.wire.node_params",
                      "tcopc_ros.wire.hub_driver", "tcopc_ros.wire.samples", "tcopc_ros.analysis",
                      "tcopc_ros.console", "tcopc_ros.wire.bag.reader", "tcopc_ros.wire.bag.writer",
                      "tcopc_ros.wire.bag.recover", "tcopc_ros.wire.bag.run_bag"])
    assert "rclpy" not in loaded


def test_a_remote_node_built_from_its_parameters_does_not_load_python_control(tmp_path):
    """The runners give every remote node its discrete model: start-up without python-control
    (its import and c2d cost ~2 s of CPU per process)."""
    import json

    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.wire.node_params import scenario_to_params

    params = scenario_to_params(load_scenario("paper-impulse"))["node3"]
    (tmp_path / "p.json").write_text(json.dumps(params))
    code = ("import json, sys\n"
            "from tcopc_ros.ros.remote_node import model_from_params\n"
            f"p = json.load(open({str(tmp_path / 'p.json')!r}))\n"
            "core, source = model_from_params('node3', p['impedance'], p['follower_bandwidth'], "
            "p['rate'], 1, p['model_json'])\n"
            "print(source, 'control' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.split() == ["parameters", "False"], out.stdout + out.stderr
