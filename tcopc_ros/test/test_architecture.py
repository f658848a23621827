"""Architecture rules that a refactor could silently break.

- The core and the offline simulator never import rclpy (one core, two drivers).
- The hub's per-tick logic and the relay's delay models do not load python-control
  (its import costs ~2 s of CPU per process; only the remote node's model build needs it).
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
    loaded = _loaded(["tcopc_ros.ros.hub_logic", "tcopc_ros.core.delay", "tcopc_ros.ros.topics",
                      "tcopc_ros.ros.cdr", "tcopc_ros.ros.samples"])
    assert "control" not in loaded
    assert "rclpy" not in loaded
