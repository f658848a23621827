"""The parameter names each process of a run declares: what ``--set`` is checked against.

A node ignores a parameter it does not declare, so a typo in ``--set hub.force_limt=1e3``
would run silently with the default. The runners therefore accept an override only for
a name in :func:`known_parameters`: the names the generated parameter file of that
process holds (:func:`tcopc_ros.wire.node_params.scenario_to_params`), the per-link
families of the relay (``delay.<link>.<key>``, ``fault.<link>.<direction>.<key>``), and
:data:`OPTIONAL_PARAMETERS` — declared parameters the generated files leave at their
node's default. ``tcopc_ros/test/test_param_names.py`` parses every ``P.get("name", ...)``
of the node modules and checks that they and this table agree (no rclpy here).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

from ..core.faults import DIRECTIONS, PARAM_KEYS
from ..errors import ConfigError

__all__ = ["OPTIONAL_PARAMETERS", "DELAY_KEYS", "LINK_TEMPLATES", "process_kind", "flatten",
           "known_parameters", "check_parameter_name"]

#: Declared parameters that the generated parameter files may leave out, per executable.
OPTIONAL_PARAMETERS: dict[str, tuple[str, ...]] = {
    "hub_node": ("input_magnitude", "input_time", "input_gain", "input_omegas", "input_file",
                 "force_limit", "wait_for_ready", "start_delay", "spin_margin",
                 "diagnostics_period", "max_lag", "fault_energy_offset", "fault_after",
                 "relay_name", "follower_names", "strict_graph", "ready_grace",
                 "state_batch", "recorders", "compiled_step"),
    "delay_relay": ("log_period", "publish_log", "spin_margin", "poll_period",
                    "diagnostics_period", "fault.seed", "hub_name", "follower_names",
                    "time_base", "release_window"),
    "remote_node": ("link_name", "command_limit", "diagnostics_period", "relay_name",
                    "hub_name"),
    "recorder": ("extra_topics", "diagnostics_period", "poll_period", "flush_period",
                 "with_relay"),
}
#: Keys of the relay's ``delay.<link>.<key>`` parameters (every link has all of them).
DELAY_KEYS = ("type", "round_trip", "a", "amplitude", "omega", "split", "file")
#: Per-link parameter families (the relay declares each for every link and direction).
LINK_TEMPLATES: dict[str, tuple[str, ...]] = {
    "delay_relay": ("delay.{link}.{key}", "fault.{link}.{direction}.{key}"),
}
_PROCESS_KINDS = {"hub": "hub_node", "delay_relay": "delay_relay", "recorder": "recorder"}


def process_kind(node: str) -> str:
    """The executable of a run's process: ``hub_node``, ``delay_relay``, ``recorder`` or
    ``remote_node`` (every other process is a remote node)."""
    return _PROCESS_KINDS.get(node, "remote_node")


def flatten(params: dict[str, Any], prefix: str = "") -> set[str]:
    """ROS parameter names of a nested parameter mapping (``{"delay": {"a": {...}}}`` →
    ``delay.a.…``, as ROS flattens a parameter file)."""
    names: set[str] = set()
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            names |= flatten(value, name + ".")
        else:
            names.add(name)
    return names


def _link_parameters(kind: str, links: Iterable[str]) -> set[str]:
    if kind != "delay_relay":
        return set()
    links = list(links)
    return ({f"delay.{link}.{key}" for link in links for key in DELAY_KEYS}
            | {f"fault.{link}.{d}.{key}" for link in links for d in DIRECTIONS
               for key, _default, _desc in PARAM_KEYS})


def known_parameters(node: str, generated: dict[str, Any], links: Iterable[str]) -> set[str]:
    """Every parameter name process ``node`` declares.

    Parameters
    ----------
    node : str
        Process name (``hub``, ``delay_relay``, ``recorder`` or a remote node's name).
    generated : dict
        Its generated parameters (:func:`~tcopc_ros.wire.node_params.scenario_to_params`).
    links : iterable of str
        The run's link (remote node) names.
    """
    kind = process_kind(node)
    return flatten(generated) | set(OPTIONAL_PARAMETERS[kind]) | _link_parameters(kind, links)


def check_parameter_name(node: str, name: str, generated: dict[str, Any],
                         links: Iterable[str]) -> None:
    """ConfigError naming ``--set NODE.NAME``, the process and the close matches, unless
    ``node`` declares ``name``."""
    known = known_parameters(node, generated, links)
    if name in known:
        return
    close = difflib.get_close_matches(name, sorted(known), n=3, cutoff=0.6)
    hint = (f"close matches: {', '.join(close)}" if close else
            "no close match; docs/ros.md lists each node's parameters")
    raise ConfigError(f"--set {node}.{name}", f"a parameter the {node} process "
                      f"({process_kind(node)}) declares ({hint})", "an unknown parameter")
