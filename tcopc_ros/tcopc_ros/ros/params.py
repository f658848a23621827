"""Prepare a run folder for the runners: scenario, overrides, parameter files (no rclpy import).

:func:`prepare_scenario` loads a scenario and applies the runners' command-line
overrides; :func:`prepare_run` creates the run folder layout and writes the
parameter files (:func:`tcopc_ros.wire.node_params.write_param_files`).

Run as a module it prepares a run folder for ``scripts/run_network.sh``::

    python -m tcopc_ros.ros.params --scenario paper-impulse --out DIR [--controller ...]

which writes ``DIR/params/*.yaml``, ``DIR/scenario.yaml`` and ``DIR/traces/`` and prints
``<process> <node-name> <params-file>`` lines (one line names a failure, exit 2).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from ..core.controller import CONTROLLERS
from ..errors import ConfigError, TcopcError
from ..scenario import Scenario, load_scenario, parse_q_text, save_scenario_folder
from ..wire.node_params import (
    HUB,
    RECORDER,
    RELAY,
    build_params,
    parse_param_overrides,
    write_param_files,
)

__all__ = ["HUB", "RELAY", "RECORDER", "prepare_scenario", "prepare_run", "parse_param_overrides",
           "main"]


def _number_arg(value: Any, field: str, what: str) -> float | None:
    """A command-line number (text or float) as a float; ConfigError unless finite and > 0."""
    if value is None:
        return None
    try:
        number = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError):
        raise ConfigError(field, what, value) from None
    if not math.isfinite(number) or number <= 0:
        raise ConfigError(field, what, value)
    return number


def prepare_scenario(scenario: str, controller: str | None = None, q: str | None = None,
                     duration: float | str | None = None,
                     rate: float | str | None = None) -> Scenario:
    """Load a scenario and apply the runners' command-line overrides (validated).

    Errors name the command-line option (``--rate``, ``--duration``, ``--q``) when it
    is the option's value that is wrong.
    """
    from ..wire.hub_driver import MAX_RATE

    rate_value = _number_arg(rate, "--rate", f"a rate >= 1 and <= {MAX_RATE:g} Hz")
    duration_value = _number_arg(duration, "--duration", "a duration > 0 s")
    if rate_value is not None and not 1.0 <= rate_value <= MAX_RATE:
        raise ConfigError("--rate", f"a rate >= 1 and <= {MAX_RATE:g} Hz", rate)
    if controller is not None and controller not in CONTROLLERS:
        raise ConfigError("--controller", "one of " + ", ".join(CONTROLLERS), controller)
    q_value = parse_q_text(q) if q is not None else None
    sc = load_scenario(scenario)
    dt = 1.0 / rate_value if rate_value is not None else None
    if any(v is not None for v in (controller, q_value, duration_value, dt)):
        try:
            sc = sc.with_overrides(controller=controller, q=q_value, duration=duration_value,
                                   dt=dt)
        except ConfigError as exc:
            option = {"duration": "--duration", "dt": "--rate"}.get(exc.field)
            if option is None:
                raise
            raise ConfigError(option, exc.expected.replace("dt", "1/rate"),
                              duration if option == "--duration" else rate) from None
    return sc


def prepare_run(out: str | Path, scenario: Scenario, *,
                overrides: dict[str, dict[str, Any]] | None = None,
                **kwargs) -> dict[str, Path]:
    """Create the run folder layout (``params/``, ``logs/``, ``scenario.yaml``, ``traces/``).

    Everything is validated first: on a ConfigError nothing has been created or written.
    The folder is self-contained: ``traces/`` holds copies of the scenario's trace files,
    ``scenario.yaml`` names them relative to the folder, the nodes read those copies, and
    the hub's ``scenario_json`` (run/info) embeds their contents
    (:func:`~tcopc_ros.scenario.save_scenario_folder`).
    """
    out = Path(out)
    if (out / "bag").exists():
        raise ConfigError("--out", "a run folder without a previous bag/", str(out))
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", "a folder", f"{out} (a file)")
    build_params(scenario, overrides=overrides, out=out, run_dir=out, **kwargs)  # validate
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "params").mkdir(parents=True, exist_ok=True)
        in_folder = save_scenario_folder(scenario, out)
        params = build_params(in_folder, overrides=overrides, out=out, run_dir=out, **kwargs)
        return write_param_files(in_folder, out / "params", params=params)
    except OSError as exc:
        raise ConfigError("--out", "a writable folder", f"{out} ({exc.strerror})") from None


def build_parser(prog: str = "python -m tcopc_ros.ros.params") -> argparse.ArgumentParser:
    from ..console import OneLineParser

    parser = OneLineParser(prog=prog, description="Write the parameter files of a network run.")
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--controller")
    parser.add_argument("--q")
    parser.add_argument("--duration", help="run length, s")
    parser.add_argument("--rate", help="hub rate, Hz")
    parser.add_argument("--out", required=True)
    parser.add_argument("--record-links", action="store_true",
                        help="also record the four link topics of every link")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override one parameter of one process (repeatable)")
    parser.add_argument("--no-fanout", action="store_true",
                        help="one cmd_out per link instead of hub/cmd_out fanned out by the "
                        "relay")
    parser.add_argument("--external", default="", metavar="NAME[,NAME...]",
                        help="remote nodes not started by the runner (the hub does not insist "
                        "on their run/ready)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    prog = "python -m tcopc_ros.ros.params"
    if argv[:1] == ["--prog"] and len(argv) >= 2:  # the shell runner names itself
        prog, argv = argv[1], argv[2:]
    args = build_parser(prog).parse_args(argv)
    try:
        sc = prepare_scenario(args.scenario, args.controller, args.q, args.duration, args.rate)
        paths = prepare_run(args.out, sc, record_links=args.record_links,
                            overrides=parse_param_overrides(args.set),
                            external=[n for n in args.external.split(",") if n],
                            fanout=not args.no_fanout)
    except TcopcError as exc:
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    for node, path in paths.items():
        kind = node if node in (HUB, RELAY, RECORDER) else "remote_node"
        exe = {HUB: "hub_node", RELAY: "delay_relay", RECORDER: "recorder"}.get(kind, "remote_node")
        print(f"{exe} {node} {path}")
    # plain decimal (never 1e-05): the shell runner does integer arithmetic on it
    print("duration " + (f"{sc.duration:.6f}".rstrip("0").rstrip(".") or "0"))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
