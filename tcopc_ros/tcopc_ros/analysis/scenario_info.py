"""What the analysis needs from a run's scenario, read without building the models.

Parsing a full :class:`~tcopc_ros.scenario.Scenario` imports python-control
(seconds of start-up); the analysis only needs the hub's mass and stiffness
(for its stored energy), the delay profiles (targets when ``relay/log`` is
missing) and the divergence limit. The hub admittance text is evaluated by the
scenario's own parser without python-control
(:func:`tcopc_ros.core.tf_parse.rational_coefficients`): ``1/Y(s) = m·s + b + k/s``
at three real points gives ``m, b, k`` and a fourth point checks the shape. The
full scenario is built only for ``--compare-sim``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from ..core.delay import DelayProfile, delay_profile_from_config
from ..core.tf_parse import rational_coefficients
from ..core.traces import TraceFiles
from ..errors import ConfigError
from ..scenario import load_yaml_file

__all__ = ["hub_parameters", "hub_parameters_info", "hub_parameters_file", "hub_params_file",
           "delay_profiles",
           "speed_limit", "scenario_source"]

def hub_parameters(source: dict | None) -> tuple[float, float, float] | None:
    """``(mass kg, damping N·s/m, stiffness N/m)`` of a scenario's hub, or None if unknown."""
    if not isinstance(source, dict) or not isinstance(source.get("hub"), dict):
        return None
    hub = source["hub"]
    try:
        if "model" not in hub:
            return float(hub["mass"]), float(hub["damping"]), float(hub["stiffness"])
        num, den = rational_coefficients(str(hub["model"]), "hub.model")

        def impedance(s: float) -> float:   # 1/Y(s) = m s + b + k/s
            return float(np.polyval(den, s) / np.polyval(num, s))

        points = (1.0, 2.0, 4.0)
        a = np.array([[s, 1.0, 1.0 / s] for s in points])
        m, b, k = np.linalg.solve(a, np.array([impedance(s) for s in points]))
        s = 3.0
        if not math.isclose(impedance(s), m * s + b + k / s, rel_tol=1e-9, abs_tol=1e-12):
            return None
        return float(m), float(b), float(k)
    except (KeyError, TypeError, ValueError, ConfigError, ZeroDivisionError,
            np.linalg.LinAlgError):
        return None


def hub_parameters_info(info: dict) -> tuple[float, float, float] | None:
    """``(mass, damping, stiffness)`` the hub announced in ``run/info`` (what it ran), or None.

    The first source the analysis uses: the recording describes its own hub. Older bags
    and hand-written ones fall back to ``params/hub.yaml``, then the scenario text.
    """
    try:
        values = tuple(float(info[k]) for k in ("hub_mass", "hub_damping", "hub_stiffness"))
    except (KeyError, TypeError, ValueError):
        return None
    return values if all(math.isfinite(v) for v in values) else None  # type: ignore[return-value]


def hub_params_file(run_dir: Path) -> dict | None:
    """The hub's ROS parameters from a run folder's ``params/hub.yaml`` (None if unreadable)."""
    path = run_dir / "params" / "hub.yaml"
    if not path.is_file():
        return None
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        params = next(iter(data.values()))["ros__parameters"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError, StopIteration,
            KeyError, TypeError):
        return None
    return params if isinstance(params, dict) else None


def hub_parameters_file(run_dir: Path) -> tuple[float, float, float] | None:
    """``(mass, damping, stiffness)`` from a run folder's ``params/hub.yaml`` (what the hub ran)."""
    params = hub_params_file(run_dir)
    if params is None:
        return None
    try:
        return (float(params["hub_mass"]), float(params["hub_damping"]),
                float(params["hub_stiffness"]))
    except (KeyError, TypeError, ValueError):
        return None


def delay_profiles(source: dict | None, names: list[str],
                   base_dir: Path | None) -> dict[str, tuple[DelayProfile, DelayProfile]]:
    """Forward and backward delay profile of each named link (those that can be built)."""
    out: dict[str, tuple[DelayProfile, DelayProfile]] = {}
    if not isinstance(source, dict) or not isinstance(source.get("nodes"), list):
        return out
    embedded = source.get("files")
    files = TraceFiles(base_dir, embedded if isinstance(embedded, dict) else None)
    for i, node in enumerate(source["nodes"]):
        if not isinstance(node, dict):
            continue
        name = node.get("name", f"node{i + 1}")
        if name not in names:
            continue
        cfg = node.get("delay", {"type": "constant", "round_trip": 0.0})
        try:
            out[name] = (delay_profile_from_config(cfg, "forward", f"nodes[{i}].delay", base_dir,
                                                   files),
                         delay_profile_from_config(cfg, "backward", f"nodes[{i}].delay",
                                                   base_dir, files))
        except (ConfigError, OSError):
            continue
    return out


def speed_limit(source: dict | None, info: dict | None = None) -> float:
    """The hub's divergence limit on its speed, m/s: ``run/info``, else the scenario, else 1000."""
    try:
        value = float((info or {})["speed_limit"])
        if value > 0:
            return value
    except (KeyError, TypeError, ValueError):
        pass
    try:
        value = float(source["divergence"]["speed_limit"])  # type: ignore[index]
    except (KeyError, TypeError, ValueError):
        return 1000.0
    return value if value > 0 else 1000.0


def scenario_source(info: dict, run_dir: Path) -> tuple[dict | None, str, Path | None]:
    """The run's scenario mapping: run/info's JSON, else ``run_dir/scenario.yaml``.

    run/info's scenario embeds the contents of its trace files (``files:``, see
    :meth:`tcopc_ros.scenario.Scenario.self_contained_source`), so it rebuilds without
    the run folder; a run folder's scenario.yaml names copies in ``run_dir/traces/``.

    Returns ``(mapping or None, where it came from or why it is missing, base folder)``.
    """
    src = info.get("scenario")
    if isinstance(src, dict) and src:
        return src, "run/info", run_dir
    path = run_dir / "scenario.yaml"
    if path.is_file():
        try:
            loaded = load_yaml_file(path)
        except ConfigError as exc:
            return None, f"run/info has no scenario and {path} is unreadable ({exc})", None
        if isinstance(loaded, dict):
            return loaded, str(path), run_dir
    return None, "run/info has no scenario (and no scenario.yaml next to the bag)", None
