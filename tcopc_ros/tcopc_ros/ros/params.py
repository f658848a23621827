"""Scenario → ROS 2 parameter files: the one function both runners use (no rclpy import).

:func:`write_param_files` turns a validated :class:`~tcopc_ros.scenario.Scenario`
into one ``--params-file`` YAML per process (hub, relay, recorder, one per
remote node). :func:`scenario_to_params` gives the same content as plain
dicts. Node keys use the ``/**/<node>`` wildcard so the files keep working
when the namespace is remapped.

Run as a module it prepares a run folder for ``scripts/run_network.sh``::

    python -m tcopc_ros.ros.params --scenario paper-impulse --out DIR [--controller ...]

which writes ``DIR/params/*.yaml`` and ``DIR/scenario.yaml`` and prints
``<process> <node-name> <params-file>`` lines (one line names a failure, exit 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError, TcopcError
from ..scenario import Scenario, load_scenario, parse_q_text

__all__ = ["HUB", "RELAY", "RECORDER", "scenario_to_params", "write_param_files",
           "prepare_scenario", "prepare_run", "parse_param_overrides", "main"]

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
                       wait_for_recorder: bool = True, record_links: bool = True,
                       graph_timeout: float = 60.0) -> dict[str, dict]:
    """Parameters of every process of a run: ``{node_name: {param: value}}``.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (overrides already applied).
    run_dir : path, optional
        Run folder: summaries go to ``run_dir/logs/<node>.summary.json`` and the
        bag to ``run_dir/bag``. Without it no summary file / bag path is set.
    """
    names = scenario.node_names
    m = len(names)
    cfg = scenario.controller
    rate = 1.0 / scenario.dt
    run = Path(run_dir).resolve() if run_dir is not None else None

    def summary(node: str) -> str:
        return str(run / "logs" / f"{node}.summary.json") if run is not None else ""

    alpha_max = [0.0 if not math.isfinite(a) else float(a) for a in cfg.alpha_max]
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
        "input_source": "scenario",
        **_input_params(scenario),
        "speed_limit": float(scenario.speed_limit),
        "wait_for_graph": True,
        "wait_for_recorder": bool(wait_for_recorder),
        "wait_for_link_recorder": bool(record_links),
        "graph_timeout": float(graph_timeout),
        "summary_file": summary(HUB),
        "drain_time": float(1.0 + max(_max_round_trip(spec) for spec in scenario.nodes)),
        "scenario_name": scenario.name,
        "scenario_json": json.dumps(scenario.source, sort_keys=True),
    }
    relay: dict[str, Any] = {
        "node_names": list(names),
        "expected_subscribers": 2 if record_links else 1,
        "summary_file": summary(RELAY),
        "delay": {spec.name: _resolve_delay(spec.delay_config, scenario.base_dir)
                  for spec in scenario.nodes},
    }
    recorder = {
        "node_names": list(names),
        "bag_path": str(run / "bag") if run is not None else "bag",
        "record_links": bool(record_links),
        "storage": "mcap",
        "summary_file": summary(RECORDER),
    }
    out = {HUB: hub, RELAY: relay, RECORDER: recorder}
    for spec in scenario.nodes:
        out[spec.name] = {
            "dof": int(scenario.dof),
            "rate": float(rate),
            "impedance": spec.model.impedance,
            "follower_bandwidth": float(spec.model.follower_bandwidth),
            "expected_subscribers": 2 if record_links else 1,
            "summary_file": summary(spec.name),
        }
    if m == 0:  # pragma: no cover - scenarios always have nodes
        raise ConfigError("nodes", "at least one node", names)
    return out


def parse_param_overrides(items: list[str] | None) -> dict[str, dict[str, Any]]:
    """``["hub.fault_energy_offset=-0.5", ...]`` → ``{"hub": {"fault_energy_offset": -0.5}}``.

    The value is read as YAML (so ``1e-3``, ``true``, ``[1, 2]`` keep their types).
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items or []:
        key, eq, text = item.partition("=")
        node, dot, name = key.partition(".")
        if not eq or not dot or not node or not name:
            raise ConfigError("--set", "NODE.PARAM=VALUE (e.g. hub.rate=500)", item)
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError("--set", "a YAML scalar or list as the value", item) from None
        out.setdefault(node, {})[name] = value
    return out


def write_param_files(scenario: Scenario, params_dir: str | Path, *,
                      overrides: dict[str, dict[str, Any]] | None = None,
                      **kwargs) -> dict[str, Path]:
    """Write one ``--params-file`` YAML per process; return ``{node_name: path}``.

    ``overrides`` (from :func:`parse_param_overrides`) replace or add parameters of
    the named processes; ``kwargs`` go to :func:`scenario_to_params`.
    """
    params_dir = Path(params_dir)
    params_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    all_params = scenario_to_params(scenario, **kwargs)
    for node in overrides or {}:
        if node not in all_params:
            raise ConfigError("--set", "a process name: " + ", ".join(all_params), node)
    for node, values in all_params.items():
        values = {**values, **(overrides or {}).get(node, {})}
        path = params_dir / f"{node}.yaml"
        text = yaml.safe_dump({f"/**/{node}": {"ros__parameters": values}}, sort_keys=False)
        path.write_text(text, encoding="utf-8")
        paths[node] = path
    return paths


def prepare_scenario(scenario: str, controller: str | None = None, q: str | None = None,
                     duration: float | None = None, rate: float | None = None) -> Scenario:
    """Load a scenario and apply the runners' command-line overrides (validated)."""
    sc = load_scenario(scenario)
    dt = None
    if rate is not None:
        if isinstance(rate, bool) or not math.isfinite(rate) or rate <= 0:
            raise ConfigError("--rate", "a rate > 0 Hz", rate)
        dt = 1.0 / rate
    if duration is not None and (not math.isfinite(duration) or duration <= 0):
        raise ConfigError("--duration", "a duration > 0 s", duration)
    q_value = parse_q_text(q) if q is not None else None
    if any(v is not None for v in (controller, q_value, duration, dt)):
        sc = sc.with_overrides(controller=controller, q=q_value, duration=duration, dt=dt)
    return sc


def prepare_run(out: str | Path, scenario: Scenario, **kwargs) -> dict[str, Path]:
    """Create the run folder layout (``params/``, ``logs/``, ``scenario.yaml``) and the params."""
    out = Path(out)
    if (out / "bag").exists():
        raise ConfigError("--out", "a run folder without a previous bag/", str(out))
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "params").mkdir(parents=True, exist_ok=True)
        (out / "scenario.yaml").write_text(yaml.safe_dump(scenario.source, sort_keys=False),
                                           encoding="utf-8")
    except OSError as exc:
        raise ConfigError("--out", "a writable folder", f"{out} ({exc.strerror})") from None
    return write_param_files(scenario, out / "params", run_dir=out, **kwargs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tcopc_ros.ros.params",
                                     description="Write the parameter files of a network run.")
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--controller")
    parser.add_argument("--q")
    parser.add_argument("--duration", type=float)
    parser.add_argument("--rate", type=float)
    parser.add_argument("--out", required=True)
    parser.add_argument("--no-links", action="store_true", help="do not record link topics")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override one parameter of one process (repeatable)")
    args = parser.parse_args(argv)
    try:
        sc = prepare_scenario(args.scenario, args.controller, args.q, args.duration, args.rate)
        paths = prepare_run(args.out, sc, record_links=not args.no_links,
                            overrides=parse_param_overrides(args.set))
    except TcopcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for node, path in paths.items():
        kind = node if node in (HUB, RELAY, RECORDER) else "remote_node"
        exe = {HUB: "hub_node", RELAY: "delay_relay", RECORDER: "recorder"}.get(kind, "remote_node")
        print(f"{exe} {node} {path}")
    print(f"duration {sc.duration!r}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
