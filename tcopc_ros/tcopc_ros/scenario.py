"""Scenario files: YAML, validated field by field, with the paper's built-ins.

A scenario fixes everything a run needs: sampling period, duration, the hub,
the operator input, the controller and the remote nodes with their delays.
See ``docs/scenarios.md`` for the schema. YAML is read with ``safe_load``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .core.controller import CONTROLLERS, SOLVERS, ControllerConfig
from .core.delay import DelayProfile, delay_profile_from_config
from .core.hub import HubModel, output_feedback_passivity_index
from .core.inputs import OperatorInput, input_from_config
from .core.remote import DEFAULT_FOLLOWER_BANDWIDTH, RemoteNodeModel
from .errors import ConfigError

__all__ = ["BUILTIN_SCENARIOS", "NodeSpec", "Scenario", "load_scenario", "parse_scenario",
           "parse_q_text"]

BUILTIN_SCENARIOS = ("paper-impulse", "paper-sine")

_TOP_KEYS = {"name", "dt", "duration", "dof", "hub", "input", "controller", "nodes", "divergence"}
_HUB_KEYS = {"model", "mass", "damping", "stiffness", "xi"}
_CONTROLLER_KEYS = {"kind", "solver", "q", "alpha_max"}
_NODE_KEYS = {"name", "impedance", "follower_bandwidth", "delay"}
_DIVERGENCE_KEYS = {"speed_limit"}


@dataclass(frozen=True)
class NodeSpec:
    """One remote node of a scenario: its model and its link's delay profiles."""

    model: RemoteNodeModel
    delay_config: dict
    forward: DelayProfile
    backward: DelayProfile

    @property
    def name(self) -> str:
        return self.model.name


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    name : str
    dt : float
        Sampling period, s.
    duration : float
        Run length, s.
    dof : int
        Degrees of freedom of the exchanged signals.
    hub : HubModel
    xi : float
        Hub passivity index used by the observer, N·s/m.
    operator_input : OperatorInput
    controller : ControllerConfig
    nodes : tuple of NodeSpec
    speed_limit : float
        Divergence criterion: the run is declared diverged (and stopped) when
        the hub speed exceeds this, m/s, or any signal becomes non-finite.
    source : dict
        The validated raw mapping (for writing parameter files and reports).
    """

    name: str
    dt: float
    duration: float
    dof: int
    hub: HubModel
    xi: float
    operator_input: OperatorInput
    controller: ControllerConfig
    nodes: tuple[NodeSpec, ...]
    speed_limit: float
    source: dict
    base_dir: str | None = None

    @property
    def steps(self) -> int:
        """Number of hub steps in the run."""
        return int(round(self.duration / self.dt))

    @property
    def node_names(self) -> list[str]:
        return [n.name for n in self.nodes]

    def with_overrides(self, controller: str | None = None, solver: str | None = None,
                       q: Any = None, duration: float | None = None,
                       dt: float | None = None) -> Scenario:
        """A copy with command-line overrides applied and re-validated."""
        raw = yaml.safe_load(yaml.safe_dump(self.source))
        ctrl = raw.setdefault("controller", {})
        if controller is not None:
            ctrl["kind"] = controller
        if solver is not None:
            ctrl["solver"] = solver
        if q is not None:
            ctrl["q"] = q.tolist() if isinstance(q, np.ndarray) else q
        if duration is not None:
            raw["duration"] = duration
        if dt is not None:
            raw["dt"] = dt
        return parse_scenario(raw, base_dir=Path(self.base_dir) if self.base_dir else None)


def parse_q_text(text: str, field: str = "--q") -> list[float]:
    """Parse ``"1,1e-4,1"`` into a list of floats (a diagonal Q)."""
    try:
        values = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise ConfigError(field, "comma-separated numbers such as 1,1e-4,1", text) from None
    if not values or not all(math.isfinite(v) for v in values):
        raise ConfigError(field, "comma-separated finite numbers", text)
    return values


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a scenario YAML file by path.

    Raises
    ------
    ConfigError
        Unknown name, unreadable file, malformed YAML or an invalid field.
    """
    text_name = str(name_or_path)
    if text_name in BUILTIN_SCENARIOS:
        text = resources.files("tcopc_ros").joinpath("scenarios", f"{text_name}.yaml").read_text(
            encoding="utf-8")
        return parse_scenario(_safe_yaml(text, text_name), base_dir=None)
    path = Path(text_name)
    if not path.is_file():
        if path.suffix in (".yaml", ".yml") or "/" in text_name:
            raise ConfigError("scenario", "a readable scenario file", f"{text_name} (not found)")
        raise ConfigError("scenario", "one of " + ", ".join(BUILTIN_SCENARIOS) + " or a YAML file",
                          text_name)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("scenario", "a readable UTF-8 YAML file",
                          f"{text_name} ({exc})") from None
    return parse_scenario(_safe_yaml(text, text_name), base_dir=path.parent)


def _safe_yaml(text: str, origin: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError("scenario", "well-formed YAML", f"<malformed YAML in {origin}{where}>") \
            from None


def _check_keys(mapping: Any, allowed: set[str], field: str) -> dict:
    if not isinstance(mapping, dict):
        raise ConfigError(field or "scenario", "a mapping" + ("" if field else " of scenario fields"),
                          mapping)
    unknown = sorted(set(map(str, mapping)) - allowed)
    if unknown:
        raise ConfigError(f"{field}.{unknown[0]}" if field else unknown[0],
                          "one of the keys " + ", ".join(sorted(allowed)), "an unknown key")
    return mapping


def _positive(value: Any, field: str, unit: str, upper: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0 or value > upper:
        bound = f" and <= {upper:g}" if upper < math.inf else ""
        raise ConfigError(field, f"a number > 0{bound} {unit}".rstrip(), value)
    return float(value)


def parse_scenario(raw: Any, base_dir: Path | None = None) -> Scenario:
    """Validate a scenario mapping (as read from YAML) and build the models.

    Raises
    ------
    ConfigError
        Naming the first invalid field.
    """
    raw = _check_keys(raw, _TOP_KEYS, "")
    for key in ("dt", "duration", "hub", "input", "nodes"):
        if key not in raw:
            raise ConfigError(key, "a value (required field)", None)
    name = raw.get("name", "custom")
    if not isinstance(name, str) or not name:
        raise ConfigError("name", "a non-empty string", name)
    dt = _positive(raw["dt"], "dt", "s", upper=1.0)
    duration = _positive(raw["duration"], "duration", "s", upper=86400.0)
    if duration < dt:
        raise ConfigError("duration", f"at least one step (>= dt = {dt:g} s)", duration)
    dof = raw.get("dof", 1)
    if isinstance(dof, bool) or not isinstance(dof, int) or not 1 <= dof <= 64:
        raise ConfigError("dof", "an integer between 1 and 64", dof)

    hub_raw = _check_keys(raw["hub"], _HUB_KEYS, "hub")
    if "model" in hub_raw:
        if any(k in hub_raw for k in ("mass", "damping", "stiffness")):
            raise ConfigError("hub", "either 'model' or mass/damping/stiffness, not both",
                              sorted(hub_raw))
        hub = HubModel.from_text(hub_raw["model"], "hub.model")
    else:
        for key in ("mass", "damping", "stiffness"):
            if key not in hub_raw:
                raise ConfigError(f"hub.{key}", "a number (or give hub.model)", None)
        hub = HubModel(hub_raw["mass"], hub_raw["damping"], hub_raw["stiffness"])
    model_xi = output_feedback_passivity_index(hub)
    xi_raw = hub_raw.get("xi", "auto")
    if xi_raw == "auto":
        xi = model_xi
    else:
        if isinstance(xi_raw, bool) or not isinstance(xi_raw, (int, float)) or \
                not math.isfinite(xi_raw) or xi_raw < 0:
            raise ConfigError("hub.xi", "'auto' or a number >= 0 N*s/m", xi_raw)
        if xi_raw > model_xi * (1 + 1e-9):
            raise ConfigError("hub.xi", f"at most the model's index {model_xi:g} N*s/m "
                              "(a larger value voids the guarantee)", xi_raw)
        xi = float(xi_raw)

    operator_input = input_from_config(raw["input"], base_dir)

    nodes_raw = raw["nodes"]
    if not isinstance(nodes_raw, list) or not nodes_raw:
        raise ConfigError("nodes", "a non-empty list of remote nodes", nodes_raw)
    if len(nodes_raw) > 64:
        raise ConfigError("nodes", "at most 64 remote nodes", len(nodes_raw))
    nodes: list[NodeSpec] = []
    seen: set[str] = set()
    for i, node_raw in enumerate(nodes_raw):
        field = f"nodes[{i}]"
        node_raw = _check_keys(node_raw, _NODE_KEYS, field)
        node_name = node_raw.get("name", f"node{i + 1}")
        if not isinstance(node_name, str) or not node_name.isidentifier():
            raise ConfigError(f"{field}.name", "an identifier (letters, digits, underscore)",
                              node_name)
        if node_name in seen:
            raise ConfigError(f"{field}.name", "a name not used by another node", node_name)
        seen.add(node_name)
        if "impedance" not in node_raw:
            raise ConfigError(f"{field}.impedance", "impedance text such as '10*s + 5 + 400/s'",
                              None)
        if not isinstance(node_raw["impedance"], str):
            raise ConfigError(f"{field}.impedance", "impedance text such as '10*s + 5 + 400/s'",
                              node_raw["impedance"])
        wf = node_raw.get("follower_bandwidth", DEFAULT_FOLLOWER_BANDWIDTH)
        wf = _positive(wf, f"{field}.follower_bandwidth", "rad/s", upper=1e6)
        try:
            model = RemoteNodeModel(node_name, node_raw["impedance"], wf)
        except ConfigError as exc:
            raise ConfigError(exc.field.replace(f"nodes[{node_name}]", field), exc.expected,
                              exc.actual) from None
        delay_cfg = node_raw.get("delay", {"type": "constant", "round_trip": 0.0})
        forward = delay_profile_from_config(delay_cfg, "forward", f"{field}.delay", base_dir)
        backward = delay_profile_from_config(delay_cfg, "backward", f"{field}.delay", base_dir)
        nodes.append(NodeSpec(model, dict(delay_cfg), forward, backward))

    ctrl_raw = _check_keys(raw.get("controller", {}), _CONTROLLER_KEYS, "controller")
    kind = ctrl_raw.get("kind", "tcopc")
    if kind not in CONTROLLERS:
        raise ConfigError("controller.kind", "one of " + ", ".join(CONTROLLERS), kind)
    solver = ctrl_raw.get("solver", "exact")
    if solver not in SOLVERS:
        raise ConfigError("controller.solver", "one of " + ", ".join(SOLVERS), solver)
    q = ctrl_raw.get("q", [1.0] * len(nodes))
    try:
        controller = ControllerConfig.build(kind, solver, q, len(nodes), xi,
                                            ctrl_raw.get("alpha_max"))
    except ConfigError as exc:
        if exc.field in ("q", "alpha_max"):
            raise ConfigError(f"controller.{exc.field}", exc.expected, exc.actual) from None
        raise

    div_raw = _check_keys(raw.get("divergence", {}), _DIVERGENCE_KEYS, "divergence")
    speed_limit = _positive(div_raw.get("speed_limit", 1000.0), "divergence.speed_limit", "m/s")

    source = yaml.safe_load(yaml.safe_dump(raw))
    return Scenario(name, dt, duration, dof, hub, xi, operator_input, controller, tuple(nodes),
                    speed_limit, source, str(base_dir) if base_dir is not None else None)


def replace_scenario(scenario: Scenario, **changes: Any) -> Scenario:
    """``dataclasses.replace`` for scenarios (no re-validation)."""
    return replace(scenario, **changes)
