"""The parameters of every process of a run, from a scenario (no rclpy import).

This is the contract between a run's configuration and its nodes:
:func:`scenario_to_params` turns a validated :class:`~tcopc_ros.scenario.Scenario`
into the parameters of each process (hub, relay, recorder, one per remote node),
:func:`apply_overrides` merges ``--set`` overrides and validates every process's
parameters with the rules its node applies at start-up, and
:func:`write_param_files` writes one ``--params-file`` YAML per process. Node keys
use the ``/**/<node>`` wildcard so the files keep working when the namespace is
remapped. The runners prepare run folders with :mod:`tcopc_ros.ros.params`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError
from ..scenario import Scenario
from . import topics as T
from .param_names import check_parameter_name
from .set_items import parse_set_items

__all__ = ["HUB", "RELAY", "RECORDER", "OUTPUT_PATH_PARAMETERS", "scenario_to_params",
           "apply_overrides", "build_params", "write_param_files", "parse_param_overrides"]

HUB = "hub"
RELAY = "delay_relay"
RECORDER = "recorder"


def _resolve_delay(cfg: dict, base_dir: str | None) -> dict:
    out = {"type": str(cfg.get("type", "constant"))}
    for key in ("round_trip", "a", "amplitude", "omega", "split"):
        if key in cfg:
            out[key] = float(cfg[key])
    if "file" in cfg:
        path = Path(str(cfg["file"]))
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        out["file"] = str(path.resolve())
    return out


def _max_round_trip(spec) -> float:
    """Largest round-trip delay of a link over its profile (sampled over one minute), s."""
    import numpy as np

    t = np.linspace(0.0, 60.0, 6001)
    return float(np.max(spec.forward.delays(t)) + np.max(spec.backward.delays(t)))


def _input_params(scenario: Scenario) -> dict:
    raw = scenario.source.get("input", {})
    kind = str(raw.get("type"))
    out: dict[str, Any] = {"input_type": kind}
    if kind == "impulse":
        out["input_magnitude"] = float(raw.get("magnitude", 1.0))
        out["input_time"] = float(raw.get("time", 0.0))
    elif kind == "sine":
        out["input_gain"] = float(raw.get("gain", 20.0))
        out["input_omegas"] = [float(w) for w in raw.get("omegas", [math.pi, 0.5 * math.pi])]
    elif kind == "trace":
        path = Path(str(raw.get("file")))
        if scenario.base_dir is not None and not path.is_absolute():
            path = Path(scenario.base_dir) / path
        out["input_file"] = str(path.resolve())
    return out


def scenario_to_params(scenario: Scenario, *, run_dir: str | Path | None = None,
                       wait_for_recorder: bool = True, record_links: bool = False,
                       graph_timeout: float = 60.0,
                       external: list[str] | tuple[str, ...] = (),
                       fanout: bool = True) -> dict[str, dict]:
    """Parameters of every process of a run: ``{node_name: {param: value}}``.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (overrides already applied).
    run_dir : path, optional
        Run folder: summaries go to ``run_dir/logs/<node>.summary.json`` and the
        bag to ``run_dir/bag``. Without it no summary file / bag path is set.
    wait_for_recorder : bool
        The hub starts only when the recorder is subscribed.
    record_links : bool
        The recorder also records the four link topics of every link (``relay/log``
        holds every sample's values without them).
    graph_timeout : float
        How long the hub waits for the network, s.
    external : list of str
        Remote nodes the runner does not start (``--external``): the hub does not insist on
        their ``run/ready`` (``ready_required`` lists the relay and every other node).
    fanout : bool
        Command fan-out where the controller allows it
        (:func:`~tcopc_ros.wire.topics.command_fanout_possible`): the hub publishes ``y`` once
        on ``hub/cmd_out`` and the relay relays it on every link (``command_fanout`` of the
        hub, the relay and the recorder); False: one ``cmd_out`` per link.

    Notes
    -----
    Each remote node gets its discrete model (``model_json``: the matrices with the
    impedance, bandwidth and period they belong to), computed here with the same
    :class:`~tcopc_ros.core.remote.RemoteNode` code the simulator runs, so the node
    does not import python-control at start-up.
    """
    from ..core.remote import RemoteNode

    if scenario.hub_believed is not None:
        # the hub node's core knows one hub model; the analysis recomputes the damping force
        # from it (docs/usable.md, "A model the controller does not know")
        raise ConfigError("hub.model_error", "0 on the node network (a model error is "
                          "simulated by the offline engines only)",
                          scenario.source["hub"]["model_error"])
    if scenario.sensed:
        key = "velocity_noise" if scenario.velocity_noise > 0.0 else "velocity_resolution"
        raise ConfigError(f"hub.{key}", "0 on the node network (velocity sensing is simulated "
                          "by the offline engines only)", scenario.source["hub"][key])
    names = scenario.node_names
    m = len(names)
    cfg = scenario.controller
    rate = 1.0 / scenario.dt
    run = Path(run_dir).resolve() if run_dir is not None else None

    def summary(node: str) -> str:
        return str(run / "logs" / f"{node}.summary.json") if run is not None else ""

    alpha_max = [0.0 if not math.isfinite(a) else float(a) for a in cfg.alpha_max]
    fan = bool(fanout) and T.command_fanout_possible(cfg.kind)
    hub = {
        "node_names": list(names),
        "dof": int(scenario.dof),
        "rate": float(rate),
        "duration": float(scenario.duration),
        "hub_mass": float(scenario.hub.mass),
        "hub_damping": float(scenario.hub.damping),
        "hub_stiffness": float(scenario.hub.stiffness),
        "xi": float(scenario.xi),
        "controller": cfg.kind,
        "solver": cfg.solver,
        "q": [float(x) for x in cfg.q.reshape(-1)],
        "alpha_max": alpha_max,
        "damping_force_max": [0.0 if not math.isfinite(f) else float(f) for f in cfg.force_max],
        "energy_reserve": float(cfg.energy_reserve),
        "reserve_power": float(cfg.reserve_power),
        "model_error_bound": float(cfg.model_error_bound),
        "device_force_max": float(scenario.device_force_max) if scenario.saturating else 0.0,
        "tank_capacity": float(cfg.tank_capacity) if cfg.tanked else 0.0,
        "bound_policy": cfg.bound_policy,
        "hub_index": cfg.hub_index,
        "wave_impedance": [float(b) for b in cfg.wave_impedance],
        "tdpn_reserve": float(cfg.tdpn_reserve),
        "input_source": "scenario",
        **_input_params(scenario),
        "speed_limit": float(scenario.speed_limit),
        "wait_for_graph": True,
        "wait_for_recorder": bool(wait_for_recorder),
        "wait_for_link_recorder": bool(record_links),
        "graph_timeout": float(graph_timeout),
        # the relay and our remote nodes announce run/ready: the hub waits for each (no
        # grace); an external node need not (the contract)
        "ready_required": ["relay", *(n for n in names if n not in set(external))],
        "command_fanout": fan,
        "summary_file": summary(HUB),
        "drain_time": float(1.0 + max(_max_round_trip(spec) for spec in scenario.nodes)),
        "scenario_name": scenario.name,
        # with the traces' contents: run/info's scenario rebuilds without the run folder
        "scenario_json": json.dumps(scenario.self_contained_source(), sort_keys=True),
    }
    # the relay's "dof" is the values per sample it logs: the whole link message, with the
    # energy element of tdpn / wave (docs/contract.md)
    width = int(scenario.dof) + (1 if cfg.ported else 0)
    relay: dict[str, Any] = {
        "node_names": list(names),
        "dof": width,
        "expected_subscribers": 2 if record_links else 1,
        "command_fanout": fan,
        "summary_file": summary(RELAY),
        "delay": {spec.name: _resolve_delay(spec.delay_config, scenario.base_dir)
                  for spec in scenario.nodes},
    }
    faults = {spec.name: {d: cfg.to_params() for d, cfg in spec.faults.items() if cfg.active}
              for spec in scenario.nodes}
    faults = {name: dirs for name, dirs in faults.items() if dirs}
    if faults or scenario.fault_seed:
        # nested: ROS flattens it to fault.seed, fault.<link>.<direction>.<key>
        relay["fault"] = {"seed": int(scenario.fault_seed), **faults}
    recorder = {
        "node_names": list(names),
        "bag_path": str(run / "bag") if run is not None else "bag",
        "record_links": bool(record_links),
        "command_fanout": fan,
        "storage": "mcap",
        "summary_file": summary(RECORDER),
    }
    out = {HUB: hub, RELAY: relay, RECORDER: recorder}
    for i, spec in enumerate(scenario.nodes):
        model = {"impedance": spec.model.impedance,
                 "follower_bandwidth": float(spec.model.follower_bandwidth), "dt": 1.0 / rate,
                 **RemoteNode(spec.model, 1.0 / rate).discrete_model()}
        out[spec.name] = {
            "dof": int(scenario.dof),
            "rate": float(rate),
            "impedance": spec.model.impedance,
            "follower_bandwidth": float(spec.model.follower_bandwidth),
            "model_json": json.dumps(model),
            # the node end of the link's channel (core/ports.py): the kind, and for wave
            # the link's wave impedance
            "controller": cfg.kind,
            "wave_impedance": float(cfg.wave_impedance[i]),
            "tdpn_reserve": float(cfg.tdpn_reserve),
            "expected_subscribers": 2 if record_links else 1,
            "summary_file": summary(spec.name),
        }
    if m == 0:  # pragma: no cover - scenarios always have nodes
        raise ConfigError("nodes", "at least one node", names)
    return out


def parse_param_overrides(items: list[str] | None) -> dict[str, dict[str, Any]]:
    """``["hub.fault_energy_offset=-0.5", ...]`` → ``{"hub": {"fault_energy_offset": -0.5}}``.

    Each item is read by :func:`~tcopc_ros.wire.set_items.parse_set_items` (the value as
    YAML by the scenario files' loader: ``1e-3``, ``true``, ``[1, 2]`` keep their types),
    the reading ``tcopc_sim --set`` and ``tcopc_study --set`` share; it must be a scalar
    or a list of scalars of one type (what a ROS 2 parameter can hold).
    """
    form = "NODE.PARAM=VALUE (e.g. hub.rate=500)"
    out: dict[str, dict[str, Any]] = {}
    for item in items or []:
        key, eq, text = item.partition("=")
        node, dot, name = key.partition(".")
        if not eq or not dot or not node or not name:
            raise ConfigError("--set", form, item)
        ((key, value),) = parse_set_items([item], form)   # the one --set reading (set_items)
        if not _is_parameter_value(value):
            raise ConfigError(f"--set {key}", "a scalar or a list of scalars of one type", text)
        out.setdefault(node, {})[name] = value
    return out


def _is_parameter_value(value: Any) -> bool:
    scalar = (bool, int, float, str)
    if isinstance(value, scalar):
        return not isinstance(value, int) or isinstance(value, bool) or abs(value) < 2**63
    if isinstance(value, list):
        kinds = {bool if isinstance(v, bool) else float if isinstance(v, (int, float))
                 else type(v) for v in value}
        return len(kinds) <= 1 and all(not isinstance(v, list) and _is_parameter_value(v)
                                       for v in value)
    return False


#: Parameters that name files the processes write: an override must stay inside ``--out``.
OUTPUT_PATH_PARAMETERS = ("summary_file", "bag_path")


def _compatible(generated: Any, value: Any) -> str | None:
    """What type ``value`` must have to replace ``generated``, or None if it does."""
    if isinstance(generated, bool):
        return None if isinstance(value, bool) else "true or false"
    if isinstance(generated, int):
        return None if isinstance(value, int) and not isinstance(value, bool) else "an integer"
    if isinstance(generated, float):
        return None if isinstance(value, (int, float)) and not isinstance(value, bool) \
            else "a number"
    if isinstance(generated, str):
        return None if isinstance(value, str) else "a string"
    if isinstance(generated, list):
        if not isinstance(value, list):
            return "a list"
        if generated and isinstance(generated[0], str):
            return None if all(isinstance(v, str) for v in value) else "a list of strings"
        return None if all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           for v in value) else "a list of numbers"
    return None


def apply_overrides(all_params: dict[str, dict], overrides: dict[str, dict[str, Any]] | None,
                    out: str | Path | None = None) -> dict[str, dict]:
    """Merge ``--set`` overrides into the processes' parameters and validate the result.

    Only parameters the process declares are accepted
    (:func:`~tcopc_ros.wire.param_names.check_parameter_name`: the error names the close
    matches). Every process's merged parameters are checked with the rules its node applies at
    start-up (the hub's :func:`~tcopc_ros.wire.hub_driver.hub_core_from_params`, the remote
    node's model, the relay's delay profiles), so a bad ``--set`` is a one-line error
    before anything is started or written. Overrides of output paths
    (:data:`OUTPUT_PATH_PARAMETERS`) must stay inside ``out``.

    Raises
    ------
    ConfigError
        Naming ``--set NODE.PARAM``.
    """
    merged = {node: dict(values) for node, values in all_params.items()}
    links = list(all_params.get(HUB, {}).get("node_names", []))
    for node, values in (overrides or {}).items():
        if node not in merged:
            raise ConfigError("--set", "a process name: " + ", ".join(merged), node)
        for key, value in values.items():
            check_parameter_name(node, key, all_params[node], links)
            field = f"--set {node}.{key}"
            head, dot, rest = key.partition(".")
            if dot and isinstance(merged[node].get(head), dict):
                # e.g. delay_relay.delay.node1.round_trip: into the nested mapping
                target = merged[node][head] = _deep_copy(merged[node][head])
                *parents, leaf = rest.split(".")
                for part in parents:
                    nxt = target.get(part)
                    if not isinstance(nxt, dict):
                        nxt = target[part] = {}
                    target = nxt
                why = _compatible(target[leaf], value) if leaf in target else None
                if why:
                    raise ConfigError(field, why, value)
                target[leaf] = value
                continue
            if key in merged[node]:
                why = _compatible(merged[node][key], value)
                if why:
                    raise ConfigError(field, why, value)
            if key in OUTPUT_PATH_PARAMETERS and value:
                _check_inside(field, str(value), out)
            merged[node][key] = value
    for node, values in merged.items():
        try:
            _check_process(node, values)
        except ConfigError as exc:
            name = exc.field.removeprefix("parameter ")
            raise ConfigError(f"--set {node}.{name}" if overrides and node in overrides
                              else f"parameter {node}.{name}", exc.expected, exc.actual) from None
    return merged


def _deep_copy(value: Any) -> Any:
    return yaml.safe_load(yaml.safe_dump(value))


def _check_inside(field: str, path: str, out: str | Path | None) -> None:
    if out is None:
        return
    root = Path(out).resolve()
    target = Path(path)
    target = (target if target.is_absolute() else Path.cwd() / target).resolve()
    if target != root and root not in target.parents:
        raise ConfigError(field, f"a path inside --out ({root})", path)


def _check_process(node: str, p: dict) -> None:
    """The start-up validation of one process, without rclpy."""
    from ..core.delay import delay_profile_from_config
    from ..core.remote import RemoteNodeModel
    from ..scenario import validate_node_names
    from .hub_driver import MAX_RATE, hub_core_from_params, operator_input_from_params

    if node == HUB:
        hub_core_from_params(p)
        operator_input_from_params(p)
        return
    if node == RELAY:
        names = validate_node_names(p.get("node_names"), "parameter node_names")
        delays = p.get("delay", {})
        for name in names:
            cfg = delays.get(name, {"type": "constant", "round_trip": 0.0})
            for direction in ("forward", "backward"):
                delay_profile_from_config(cfg, direction, f"parameter delay.{name}")
        return
    if node == RECORDER:
        validate_node_names(p.get("node_names"), "parameter node_names")
        if p.get("storage", "mcap") not in ("mcap", "sqlite3"):
            raise ConfigError("parameter storage", "one of mcap, sqlite3", p.get("storage"))
        return
    rate = p.get("rate")
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or \
            not 1e-3 <= rate <= MAX_RATE:
        raise ConfigError("parameter rate", f"a number >= 0.001 and <= {MAX_RATE:g}", rate)
    dof = p.get("dof")
    if isinstance(dof, bool) or not isinstance(dof, int) or not 1 <= dof <= 64:
        raise ConfigError("parameter dof", "an integer >= 1 and <= 64", dof)
    try:
        RemoteNodeModel(node, p.get("impedance"), p.get("follower_bandwidth"))
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc.field.split('.')[-1]}", exc.expected,
                          exc.actual) from None
    from .node_port import check_port_params

    check_port_params(p)


def build_params(scenario: Scenario, *, overrides: dict[str, dict[str, Any]] | None = None,
                 out: str | Path | None = None, **kwargs) -> dict[str, dict]:
    """:func:`scenario_to_params` with the ``overrides`` applied and everything validated."""
    params = apply_overrides(scenario_to_params(scenario, **kwargs), overrides, out)
    fan = {node: params[node].get("command_fanout", False) for node in (HUB, RELAY, RECORDER)
           if node in params}
    if len(set(fan.values())) > 1:
        # a hub on hub/cmd_out with a relay on link/<n>/cmd_out would never connect
        raise ConfigError("--set ...command_fanout", "the same value for hub, delay_relay and "
                          "recorder", ", ".join(f"{k}={v}" for k, v in fan.items()))
    return params


def write_param_files(scenario: Scenario, params_dir: str | Path, *,
                      overrides: dict[str, dict[str, Any]] | None = None,
                      params: dict[str, dict] | None = None,
                      **kwargs) -> dict[str, Path]:
    """Write one ``--params-file`` YAML per process; return ``{node_name: path}``.

    ``overrides`` (from :func:`parse_param_overrides`) replace or add parameters of
    the named processes; ``kwargs`` go to :func:`scenario_to_params`. ``params``:
    already built (and validated) by :func:`build_params`. Nothing is written when a
    value is invalid.
    """
    if params is None:
        params = build_params(scenario, overrides=overrides, **kwargs)
    params_dir = Path(params_dir)
    params_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for node, values in params.items():
        path = params_dir / f"{node}.yaml"
        text = yaml.safe_dump({f"/**/{node}": {"ros__parameters": values}}, sort_keys=False)
        path.write_text(text, encoding="utf-8")
        paths[node] = path
    return paths
