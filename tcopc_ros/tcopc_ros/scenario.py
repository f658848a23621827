"""Scenario files: YAML, validated field by field, with the paper's built-ins.

A scenario fixes everything a run needs: sampling period, duration, the hub,
the operator input, the controller and the remote nodes with their delays.
See ``docs/scenarios.md`` for the schema. YAML is read with :class:`YamlLoader`
(``safe_load`` with YAML 1.2's floats: ``1e-3`` is a number).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .core.controller import BOUND_POLICIES, CONTROLLERS, SOLVERS, ControllerConfig
from .core.delay import DelayProfile, delay_profile_from_config
from .core.faults import FaultConfig, link_faults_from_config
from .core.hub import HubModel, output_feedback_passivity_index
from .core.inputs import OperatorInput, input_from_config
from .core.remote import DEFAULT_FOLLOWER_BANDWIDTH, RemoteNodeModel
from .core.traces import MAX_TRACE_BYTES, TraceFiles, read_bounded_text
from .errors import ConfigError, UnknownKeyError

__all__ = ["BUILTIN_SCENARIOS", "NODE_NAME_RE", "RESERVED_NODE_NAMES", "NodeSpec", "Scenario",
           "DevicePort",
           "YamlLoader", "check_document", "load_scenario", "load_yaml_file", "load_yaml_text",
           "yaml_safe_load",
           "parse_scenario", "parse_q_text", "validate_node_names"]

BUILTIN_SCENARIOS = ("paper-impulse", "paper-sine")

_TOP_KEYS = {"name", "dt", "duration", "dof", "hub", "input", "controller", "nodes", "divergence",
             "fault_seed", "files", "device"}
_HUB_KEYS = {"model", "mass", "damping", "stiffness", "xi", "model_error",
             "model_error_bound", "velocity_noise", "velocity_resolution", "force_max"}
#: The hub parameters ``hub.model_error`` may name (relative errors of each).
_MODEL_ERROR_KEYS = ("mass", "damping", "stiffness")
_CONTROLLER_KEYS = {"kind", "solver", "q", "alpha_max", "bound_policy", "hub_index",
                    "wave_impedance", "tdpn_reserve", "force_max", "energy_reserve",
                    "reserve_power", "tank_capacity"}
_NODE_KEYS = {"name", "impedance", "follower_bandwidth", "delay", "faults"}
_DIVERGENCE_KEYS = {"speed_limit"}
_DEVICE_KEYS = {"rate", "latency", "operator_force", "watchdog"}
#: How the hub learns the operator's force at the device port.
OPERATOR_FORCE_SOURCES = ("estimated", "measured")

#: Node names become ROS topic-name tokens (``link/<name>/cmd_out``) and file names
#: (``logs/<name>.log``): ASCII letter first, then letters, digits or underscores.
NODE_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")
#: Process names of a network run; a remote node may not take one of them.
RESERVED_NODE_NAMES = ("hub", "delay_relay", "recorder")
#: Limits of a scenario document (a guard against alias bombs and absurd files).
MAX_SCENARIO_BYTES = 1 << 20
MAX_SCENARIO_VALUES = 100_000
MAX_SCENARIO_DEPTH = 32
#: Largest total size of trace files embedded in a run's scenario source (``run/info``), bytes;
#: larger traces travel in the run folder only (``traces/``).
MAX_EMBEDDED_BYTES = 4 << 20
#: Folder of a run folder (or ``tcopc_sim`` output folder) that holds the scenario's trace files.
TRACES_DIR = "traces"


@dataclass(frozen=True)
class NodeSpec:
    """One remote node of a scenario: its model and its link's delay profiles."""

    model: RemoteNodeModel
    delay_config: dict
    forward: DelayProfile
    backward: DelayProfile
    #: injected faults per direction (``forward``/``backward``), applied by the network's
    #: delay relay and by both offline engines alike (see docs/faults.md); all off unless
    #: the scenario sets ``faults:``
    faults: dict[str, FaultConfig] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.model.name


@dataclass(frozen=True)
class DevicePort:
    """``device:``: the hub drives a device it does not simulate (docs/device.md).

    Attributes
    ----------
    rate : float
        The device's servo rate, Hz (default: the hub's).
    latency : float
        How long a command takes from the hub to the device, s (default 0).
    operator_measured : bool
        The device measures the operator's force (CRTK ``measured_cf``); else the hub
        estimates it from the motion (``operator_force: estimated``, the default).
    watchdog : float
        A device state older than this is not used: the hub commands the device limp, s
        (default: 5 hub periods or 2 device periods, the longer).
    """

    rate: float
    latency: float
    operator_measured: bool
    watchdog: float

    @property
    def dt(self) -> float:
        """The device's servo period, s."""
        return 1.0 / self.rate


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
        The simulated hub (device).
    xi : float
        Hub passivity index used by the observer, N·s/m (of the model it believes).
    operator_input : OperatorInput
    controller : ControllerConfig
    nodes : tuple of NodeSpec
    speed_limit : float
        Divergence criterion: the run is declared diverged (and stopped) when
        the hub speed exceeds this, m/s, or any signal becomes non-finite.
    source : dict
        The validated raw mapping (for writing parameter files and reports).
    base_dir : str or None
        Folder relative trace file names are read from.
    trace_texts : dict
        Name (as written in ``source``) → content of every trace file the scenario
        uses (see :meth:`self_contained_source` and :func:`save_scenario_folder`).
    hub_believed : HubModel or None
        ``hub.model_error``: the model the controller believes (its solve's feedthrough,
        prediction and ``xi``); None when it knows ``hub`` exactly.
    device_xi : float or None
        The simulated hub's own passivity index when it differs from the believed one,
        N·s/m: the true closed-loop energy (``true_min_energy``) is counted with it.
    velocity_noise, velocity_resolution : float
        The hub's velocity sensing (:mod:`tcopc_ros.core.sensing`), m/s (0: exact).
    device_force_max : float
        ``hub.force_max``: the largest force the device renders of what the nodes and the
        controller ask, N (``inf``: no limit; docs/method.md §7.5).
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
    fault_seed: int = 0
    trace_texts: dict[str, str] = field(default_factory=dict)
    #: ``hub.model_error``: the hub model the controller believes (None: it knows ``hub``)
    hub_believed: HubModel | None = None
    #: the simulated hub's own passivity index under a model error, N·s/m (None: ``xi``)
    device_xi: float | None = None
    #: ``hub.velocity_noise``: standard deviation of the velocity measurement's noise, m/s
    velocity_noise: float = 0.0
    #: ``hub.velocity_resolution``: the velocity measurement's quantization step, m/s
    velocity_resolution: float = 0.0
    #: ``hub.force_max``: the largest force the device renders, N
    device_force_max: float = math.inf
    #: ``device:``: the hub drives a device it does not simulate (None: it simulates it)
    device_port: DevicePort | None = None

    @property
    def sensed(self) -> bool:
        """Whether the hub's velocity is measured with noise or to a resolution."""
        return self.velocity_noise > 0.0 or self.velocity_resolution > 0.0

    @property
    def device_apart(self) -> bool:
        """Whether the simulated hub is apart from what the controller knows (a model error,
        a measured velocity or a force it cannot render)."""
        return self.hub_believed is not None or self.sensed or self.saturating

    @property
    def true_energy_apart(self) -> bool:
        """Whether the true closed-loop energy differs from the observed one and is tracked
        on its own (``true_min_energy``): the device apart, or a tcopc energy tank (the
        energy it vents was the network's)."""
        c = self.controller
        return self.device_apart or (c.tanked and c.kind == "tcopc") or \
            self.device_port is not None

    @property
    def saturating(self) -> bool:
        """Whether the device's rendered force is limited (``hub.force_max``)."""
        return self.device_force_max < math.inf

    @property
    def steps(self) -> int:
        """Number of hub steps in the run."""
        return int(round(self.duration / self.dt))

    @property
    def node_names(self) -> list[str]:
        return [n.name for n in self.nodes]

    def self_contained_source(self, limit: int = MAX_EMBEDDED_BYTES) -> dict:
        """:attr:`source` with the trace files' contents embedded (``files:``), when they fit.

        Parsed again (any base folder, any machine) it gives the same scenario without
        reading a file: this is the scenario the hub publishes in ``run/info``, so a bag
        carries its traces. Traces larger than ``limit`` bytes in total are left out (the
        run folder's ``traces/`` still has them).
        """
        source = dict(self.source)
        if self.trace_texts and sum(len(t) for t in self.trace_texts.values()) <= limit:
            source["files"] = dict(sorted(self.trace_texts.items()))
        return source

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


def _trace_file_fields(raw: dict) -> list[tuple[dict, str]]:
    """``(mapping, field)`` of every trace ``file`` reference in a scenario mapping."""
    refs = []
    if isinstance(raw.get("input"), dict) and raw["input"].get("type") == "trace":
        refs.append((raw["input"], "input.file"))
    for i, node in enumerate(raw.get("nodes") or []):
        delay = node.get("delay") if isinstance(node, dict) else None
        if isinstance(delay, dict) and delay.get("type") == "trace":
            refs.append((delay, f"nodes[{i}].delay.file"))
    return refs


def _copy_name(name: str, text: str, taken: dict[str, str]) -> str:
    """A file name for the copy of trace ``name`` in ``traces/``, not ``taken`` by other text."""
    base = re.sub(r"[^A-Za-z0-9._-]", "_", Path(name).name).lstrip(".") or "trace.csv"
    stem, dot, suffix = base.rpartition(".")
    stem, suffix = (stem, dot + suffix) if dot and stem else (base, "")
    candidate, k = base, 1
    while taken.get(candidate, text) != text:
        k += 1
        candidate = f"{stem}-{k}{suffix}"
    taken[candidate] = text
    return candidate


def save_scenario_folder(scenario: Scenario, out: str | Path) -> Scenario:
    """Write ``out/scenario.yaml`` and copies of its trace files in ``out/traces/``.

    The written scenario names its traces relative to ``out`` (``traces/d.csv``), so the
    folder can be moved or copied anywhere and still loads. The copies are the texts
    the scenario was built from (:attr:`Scenario.trace_texts`), not a second read.

    Returns
    -------
    Scenario
        The scenario as written (``base_dir`` = ``out``), equal to ``scenario`` in
        everything but its file names.

    Raises
    ------
    OSError
        When ``out`` cannot be written (the caller names its option).
    """
    out = Path(out)
    raw = yaml.safe_load(yaml.safe_dump(scenario.source))
    raw.pop("files", None)
    taken: dict[str, str] = {}
    names = {}
    for mapping, _field in _trace_file_fields(raw):
        name = mapping["file"]
        if name not in names:
            names[name] = f"{TRACES_DIR}/{_copy_name(name, scenario.trace_texts[name], taken)}"
        mapping["file"] = names[name]
    if taken:
        (out / TRACES_DIR).mkdir(parents=True, exist_ok=True)
        for copy, text in taken.items():
            (out / TRACES_DIR / copy).write_text(text, encoding="utf-8")
    (out / "scenario.yaml").write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    embedded = {names[n]: t for n, t in scenario.trace_texts.items() if n in names}
    moved = parse_scenario({**raw, "files": embedded} if embedded else raw, base_dir=out)
    return replace(moved, source=raw)


def validate_node_names(names: Any, field: str) -> list[str]:
    """Check a list of remote-node names: ROS-name-safe, not reserved, unique, 1 to 64.

    The names become topic-name tokens and file names, so ``../x`` or ``a/b``
    must never get that far.

    Raises
    ------
    ConfigError
        Naming ``field``.
    """
    if not isinstance(names, (list, tuple)) or not 1 <= len(names) <= 64:
        raise ConfigError(field, "a list of 1 to 64 remote node names", names)
    for name in names:
        if not isinstance(name, str) or not NODE_NAME_RE.fullmatch(name):
            raise ConfigError(field, "ROS names (an ASCII letter, then up to 62 letters, digits "
                              "or underscores)", list(names))
        if name in RESERVED_NODE_NAMES:
            raise ConfigError(field, "names other than the process names "
                              + ", ".join(RESERVED_NODE_NAMES), list(names))
    if len(set(names)) != len(names):
        raise ConfigError(field, "unique node names", list(names))
    return list(names)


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
        return parse_scenario(load_yaml_text(text, text_name), base_dir=None)
    path = Path(text_name)
    if not path.is_file():
        if path.suffix in (".yaml", ".yml") or "/" in text_name:
            raise ConfigError("scenario", "a readable scenario file", f"{text_name} (not found)")
        raise ConfigError("scenario", "one of " + ", ".join(BUILTIN_SCENARIOS) + " or a YAML file",
                          text_name)
    return parse_scenario(load_yaml_file(path, "scenario"), base_dir=path.parent)


class YamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` (plain data only: nothing is constructed or run) with YAML 1.2 floats.

    PyYAML follows YAML 1.1, whose float pattern needs a dot and a signed exponent, so
    ``1e-3`` or ``1.5e9`` load as strings. YAML 1.2 (and rcl's parameter-file parser) read
    them as numbers; so does this loader. Everything else is ``safe_load``'s.
    """


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)[eE][-+]?[0-9]+$"),
    list("-+.0123456789"))


def yaml_safe_load(text: str) -> Any:
    """``yaml.safe_load`` with :class:`YamlLoader` (raises ``yaml.YAMLError`` as it does)."""
    return yaml.load(text, Loader=YamlLoader)  # noqa: S506 - a SafeLoader subclass


def load_yaml_text(text: str, origin: str, field: str = "scenario") -> Any:
    """Load YAML text with :class:`YamlLoader`; one-line :class:`ConfigError` naming ``field``.

    The one YAML front end for what users write (scenario files, ``--set`` values, and
    any other file that reuses it): numbers in exponent form are numbers everywhere.

    Parameters
    ----------
    text : str
        The document.
    origin : str
        Where it came from (a path or a name), for the error message.
    field : str
        The field the error names (``scenario``, ``study``, ...).
    """
    try:
        return yaml_safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(field, "well-formed YAML", f"<malformed YAML in {origin}{where}>") \
            from None
    except RecursionError:
        raise ConfigError(field, f"YAML nested at most {MAX_SCENARIO_DEPTH} levels deep",
                          f"<too deeply nested YAML in {origin}>") from None


#: The former private name of :func:`load_yaml_text`.
_safe_yaml = load_yaml_text


def load_yaml_file(path: str | Path, field: str = "scenario",
                   max_bytes: int = MAX_SCENARIO_BYTES) -> Any:
    """Read a UTF-8 YAML file of at most ``max_bytes`` bytes with :func:`load_yaml_text`.

    Raises
    ------
    ConfigError
        Naming ``field``: a missing, unreadable, too large, non-UTF-8 or malformed file.
    """
    shown = str(path)
    text = read_bounded_text(path, shown, field, max_bytes, "YAML file",
                             "a readable UTF-8 YAML file")
    return load_yaml_text(text, shown, field)


def check_document(raw: Any) -> None:
    """Refuse documents no scenario needs, before any field is read.

    Walks the loaded YAML (aliases expanded, as the validation would see them):
    at most :data:`MAX_SCENARIO_VALUES` values, :data:`MAX_SCENARIO_DEPTH` levels (a
    recursive alias is infinitely deep), and integers that fit a float (``10**400``
    is refused here rather than overflowing a float conversion later).

    Raises
    ------
    ConfigError
        Naming the path of the offending value (``scenario`` for the size limit).
    """
    count = 0
    stack: list[tuple[Any, str, int]] = [(raw, "", 0)]
    while stack:
        value, where, depth = stack.pop()
        count += 1
        if count > MAX_SCENARIO_VALUES:
            raise ConfigError("scenario", f"at most {MAX_SCENARIO_VALUES} YAML values (aliases "
                              "expanded)", "<a larger document>")
        if depth > MAX_SCENARIO_DEPTH:
            raise ConfigError(where or "scenario", f"YAML nested at most {MAX_SCENARIO_DEPTH} "
                              "levels deep (no recursive aliases)", "<a deeper document>")
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 1e300:
            raise ConfigError(where or "scenario", "a number of magnitude at most 1e300",
                              f"<an integer with {len(str(abs(value)))} digits>")
        if isinstance(value, dict):
            for key, item in value.items():
                name = _key_text(key)
                stack.append((item, f"{where}.{name}" if where else name, depth + 1))
        elif isinstance(value, list):
            for i, item in enumerate(value):
                stack.append((item, f"{where}[{i}]", depth + 1))


def _key_text(key: Any) -> str:
    """A mapping key as it appears in a field name: itself, or its repr when unprintable."""
    text = str(key)
    if not text.strip() or not text.isprintable() or len(text) > 40:
        text = repr(text[:40])  # the field name stays visible and on one line
    return text


def _check_keys(mapping: Any, allowed: set[str], field: str) -> dict:
    if not isinstance(mapping, dict):
        if not field:  # the whole document: describe it, never echo a file that is not ours
            kind = {str: "text", list: "list", type(None): "empty document"}.get(
                type(mapping), type(mapping).__name__)
            raise ConfigError("scenario", "a mapping of scenario fields", f"<YAML {kind}>")
        raise ConfigError(field, "a mapping", mapping)
    unknown = sorted(set(map(str, mapping)) - allowed)
    if unknown:
        key = _key_text(unknown[0])
        raise UnknownKeyError(f"{field}.{key}" if field else key, str(unknown[0]), allowed)
    return mapping


def _real(value: Any, field: str, expected: str, lower: float, upper: float,
          lower_open: bool = False, upper_open: bool = False) -> float:
    """``value`` as a float if it is a finite number within the bounds, else a ConfigError
    naming ``field`` and ``expected``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or value < lower or value > upper or \
            (lower_open and value == lower) or (upper_open and value == upper):
        raise ConfigError(field, expected, value)
    return float(value)


def _positive(value: Any, field: str, unit: str, upper: float = math.inf) -> float:
    bound = f" and <= {upper:g}" if upper < math.inf else ""
    return _real(value, field, f"a number > 0{bound} {unit}".rstrip(), 0.0, upper,
                 lower_open=True)


def parse_scenario(raw: Any, base_dir: Path | None = None) -> Scenario:
    """Validate a scenario mapping (as read from YAML) and build the models.

    Raises
    ------
    ConfigError
        Naming the first invalid field.
    """
    check_document(raw)
    raw = _check_keys(raw, _TOP_KEYS, "")
    for key in ("dt", "duration", "hub", "input", "nodes"):
        if key not in raw:
            raise ConfigError(key, "a value (required field)", None)
    name = raw.get("name", "custom")
    if not isinstance(name, str) or not name or len(name) > 200 or not name.isprintable():
        raise ConfigError("name", "a non-empty single-line string of at most 200 characters",
                          name)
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
    believed = _believed_model(hub, hub_raw.get("model_error", 0.0))
    # the device's own settings: its velocity sensor and the force it renders
    device = {key: _real(hub_raw.get(key, 0.0), f"hub.{key}",
                         "a number >= 0 and <= 1000 m/s (0: exact)", 0.0, 1e3)
              for key in ("velocity_noise", "velocity_resolution")}
    if "force_max" in hub_raw:
        device["device_force_max"] = _real(
            hub_raw["force_max"], "hub.force_max",
            "a finite force > 0 N (leave the key out for no limit)", 0.0, math.inf,
            lower_open=True)
    model_xi = output_feedback_passivity_index(believed or hub)
    xi_raw = hub_raw.get("xi", "auto")
    bound = _real(hub_raw.get("model_error_bound", 0.0), "hub.model_error_bound",
                  "a relative error >= 0 and < 1 (the largest the believed mass, damping, "
                  "stiffness may be off by)", 0.0, 1.0, upper_open=True)
    if bound and xi_raw != "auto":
        raise ConfigError("hub.xi", "'auto' with hub.model_error_bound (the bound sets the "
                          "index)", xi_raw)
    if xi_raw == "auto":
        # the least index of a hub whose damping is within the bound of the believed one
        xi = model_xi / (1.0 + bound)
    else:
        if isinstance(xi_raw, bool) or not isinstance(xi_raw, (int, float)) or \
                not math.isfinite(xi_raw) or xi_raw < 0:
            raise ConfigError("hub.xi", "'auto' or a number >= 0 N*s/m", xi_raw)
        if xi_raw > model_xi * (1 + 1e-9):
            raise ConfigError("hub.xi", f"at most the model's index {model_xi:g} N*s/m "
                              "(a larger value voids the guarantee)", xi_raw)
        xi = float(xi_raw)

    traces = TraceFiles(base_dir, _embedded_files(raw.get("files")))
    operator_input = input_from_config(raw["input"], base_dir, traces)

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
        if not isinstance(node_name, str) or not NODE_NAME_RE.fullmatch(node_name):
            raise ConfigError(f"{field}.name", "a ROS name: an ASCII letter, then up to 62 "
                              "letters, digits or underscores", node_name)
        if node_name in RESERVED_NODE_NAMES:
            raise ConfigError(f"{field}.name", "a name other than the process names "
                              + ", ".join(RESERVED_NODE_NAMES), node_name)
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
        forward = delay_profile_from_config(delay_cfg, "forward", f"{field}.delay", base_dir,
                                            traces)
        backward = delay_profile_from_config(delay_cfg, "backward", f"{field}.delay", base_dir,
                                             traces)
        faults = link_faults_from_config(node_raw.get("faults"), f"{field}.faults")
        nodes.append(NodeSpec(model, dict(delay_cfg), forward, backward, faults))

    ctrl_raw = _check_keys(raw.get("controller", {}), _CONTROLLER_KEYS, "controller")
    kind = ctrl_raw.get("kind", "tcopc")
    if kind not in CONTROLLERS:
        raise ConfigError("controller.kind", "one of " + ", ".join(CONTROLLERS), kind)
    solver = ctrl_raw.get("solver", "exact")
    if solver not in SOLVERS:
        raise ConfigError("controller.solver", "one of " + ", ".join(SOLVERS), solver)
    bound_policy = ctrl_raw.get("bound_policy", "carry")
    if bound_policy not in BOUND_POLICIES:
        raise ConfigError("controller.bound_policy", "one of " + ", ".join(BOUND_POLICIES),
                          bound_policy)
    q = ctrl_raw.get("q", [1.0] * len(nodes))
    try:
        controller = ControllerConfig.build(kind, solver, q, len(nodes), xi,
                                            ctrl_raw.get("alpha_max"), bound_policy,
                                            ctrl_raw.get("hub_index", "none"),
                                            ctrl_raw.get("wave_impedance"),
                                            ctrl_raw.get("tdpn_reserve", 0.01),
                                            ctrl_raw.get("force_max"),
                                            ctrl_raw.get("energy_reserve", 0.0),
                                            ctrl_raw.get("reserve_power", 1.0),
                                            float(bound),
                                            ctrl_raw.get("tank_capacity", math.inf))
    except ConfigError as exc:
        if exc.field in ("q", "alpha_max", "hub_index", "wave_impedance", "tdpn_reserve",
                         "force_max", "energy_reserve", "reserve_power", "tank_capacity"):
            raise ConfigError(f"controller.{exc.field}", exc.expected, exc.actual) from None
        raise

    div_raw = _check_keys(raw.get("divergence", {}), _DIVERGENCE_KEYS, "divergence")
    speed_limit = _positive(div_raw.get("speed_limit", 1000.0), "divergence.speed_limit", "m/s")

    port = _device_port(raw.get("device"), dt, controller)

    fault_seed = raw.get("fault_seed", 0)
    if isinstance(fault_seed, bool) or not isinstance(fault_seed, int) or \
            not 0 <= fault_seed < 2**31:
        raise ConfigError("fault_seed", "an integer 0 .. 2^31-1", fault_seed)

    unused = sorted(set(traces.embedded) - set(traces.texts))
    if unused:
        raise ConfigError(f"files.{_key_text(unused[0])}", "the name of a trace file the scenario "
                          "uses (input.file or nodes[i].delay.file)", "an unused entry")
    source = _plain_copy(raw)
    return Scenario(name, dt, duration, dof, hub, xi, operator_input, controller, tuple(nodes),
                    speed_limit, source, str(base_dir) if base_dir is not None else None,
                    fault_seed=fault_seed, trace_texts=dict(traces.texts),
                    hub_believed=believed,
                    device_xi=output_feedback_passivity_index(hub) if believed else None,
                    device_port=port, **device)


def _device_port(raw: Any, dt: float, controller) -> DevicePort | None:
    """The scenario's ``device:`` section (None: the hub simulates its device)."""
    if raw is None:
        return None
    raw = _check_keys(raw, _DEVICE_KEYS, "device")
    rate = _real(raw.get("rate", 1.0 / dt), "device.rate", "a servo rate > 0 and <= 1e5 Hz",
                 0.0, 1e5, lower_open=True)
    latency = _real(raw.get("latency", 0.0), "device.latency",
                    "a command latency >= 0 and <= 1 s", 0.0, 1.0)
    source = raw.get("operator_force", "estimated")
    if source not in OPERATOR_FORCE_SOURCES:
        raise ConfigError("device.operator_force", "one of " + ", ".join(OPERATOR_FORCE_SOURCES),
                          source)
    watchdog = _real(raw.get("watchdog", max(5.0 * dt, 2.0 / rate)), "device.watchdog",
                     "a time > 0 and <= 10 s", 0.0, 10.0, lower_open=True)
    if controller.kind in ("tdpn", "wave"):
        raise ConfigError("controller.kind", "tcopc, tdpa or none with a device: section (the "
                          "tdpn/wave channel ends need the hub's own period)", controller.kind)
    return DevicePort(rate, latency, source == "measured", watchdog)


def _believed_model(hub: HubModel, raw: Any) -> HubModel | None:
    """The hub model the controller believes under ``hub.model_error`` (None: exact).

    ``raw``: one relative error for mass, damping and stiffness, or a mapping naming
    some of them; the controller believes ``p·(1 + e)`` of the simulated ``p``.
    """
    field = "hub.model_error"
    if isinstance(raw, dict):
        raw = _check_keys(raw, set(_MODEL_ERROR_KEYS), field)
        errors = {key: raw.get(key, 0.0) for key in _MODEL_ERROR_KEYS}
    else:
        errors = dict.fromkeys(_MODEL_ERROR_KEYS, raw)
    for key, value in errors.items():
        errors[key] = _real(value, field if not isinstance(raw, dict) else f"{field}.{key}",
                            "a relative error > -1 and <= 10 (0.2: the controller believes "
                            "20 % more than the simulated hub has)", -1.0, 10.0,
                            lower_open=True)
    if all(value == 0.0 for value in errors.values()):
        return None
    return HubModel(hub.mass * (1.0 + errors["mass"]), hub.damping * (1.0 + errors["damping"]),
                    hub.stiffness * (1.0 + errors["stiffness"]))


def _plain_copy(value: Any) -> Any:
    """A deep copy of YAML data as plain dicts and lists (tuples become lists), as a YAML
    dump and reload would give, without its cost (~8 ms for a scenario)."""
    if isinstance(value, dict):
        return {k: _plain_copy(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain_copy(v) for v in value]
    return value


def _embedded_files(files: Any) -> dict[str, str]:
    """A scenario's ``files:`` mapping (file name → content), validated."""
    if files is None:
        return {}
    if not isinstance(files, dict):
        raise ConfigError("files", "a mapping of trace file names to their CSV text",
                          f"<a YAML {type(files).__name__}>")
    for key, text in files.items():
        if not isinstance(key, str) or not key:
            raise ConfigError("files", "file names (text) as keys", _key_text(key))
        if not isinstance(text, str):
            raise ConfigError(f"files.{_key_text(key)}", "the file's CSV text",
                              f"<a YAML {type(text).__name__}>")
        if len(text) > MAX_TRACE_BYTES:
            raise ConfigError(f"files.{_key_text(key)}", f"at most {MAX_TRACE_BYTES} characters",
                              f"<{len(text)} characters>")
    return dict(files)


def replace_scenario(scenario: Scenario, **changes: Any) -> Scenario:
    """``dataclasses.replace`` for scenarios (no re-validation)."""
    return replace(scenario, **changes)
