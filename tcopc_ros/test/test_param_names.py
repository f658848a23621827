"""``--set`` accepts only parameters the process declares (issue 12, item 2).

The table of parameter names is :mod:`tcopc_ros.wire.param_names` (no rclpy): the names
the generated parameter files contain plus an explicit list of optional ones. A static
check proves the table and the nodes agree: every ``P.get("name", ...)`` call of each
node module, parsed with ``ast``, is in the table and nothing else is.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.wire import param_names as PN
from tcopc_ros.wire.node_params import (
    HUB,
    RECORDER,
    RELAY,
    build_params,
    parse_param_overrides,
    scenario_to_params,
)

ROS = Path(__file__).resolve().parents[1] / "tcopc_ros" / "ros"
MODULES = {"hub_node": "hub_node.py", "delay_relay": "delay_relay.py",
           "remote_node": "remote_node.py", "recorder": "recorder.py"}


# ------------------------------------------------------------------ the nodes' own names
def declared(kind: str) -> tuple[set[str], set[str]]:
    """(names, templates) of the ``P.get(...)`` calls of a node module.

    A template is an f-string name with each replacement field as ``{}``
    (``f"delay.{name}.{key}"`` → ``delay.{}.{}``).
    """
    tree = ast.parse((ROS / MODULES[kind]).read_text(encoding="utf-8"))
    names, templates = set(), set()
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "get" and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "P"):
            continue
        first = node.args[0]
        if isinstance(first, ast.Constant) and isinstance(first.value, str):
            names.add(first.value)
        elif isinstance(first, ast.JoinedStr):
            templates.add("".join(v.value if isinstance(v, ast.Constant) else "{}"
                                  for v in first.values))
        else:  # pragma: no cover - a name the table could not know
            raise AssertionError(f"{kind}: P.get({ast.unparse(first)}): not a literal name")
    assert names, f"no P.get calls found in {MODULES[kind]}"
    return names, templates


def _scenarios():
    """Scenarios whose generated files together hold every generated parameter."""
    sine = load_scenario("paper-sine")
    raw = dict(sine.source)
    raw["input"] = {"type": "trace", "file": "f.csv"}
    raw["files"] = {"f.csv": "0,0\n1,1\n"}
    raw["fault_seed"] = 3
    raw["nodes"] = [dict(n) for n in raw["nodes"]]
    raw["nodes"][0]["faults"] = {"forward": {"loss": 0.1}}
    return [load_scenario("paper-impulse"), sine, parse_scenario(raw)]


def table(kind: str) -> tuple[set[str], set[str]]:
    """(names, templates) of the table for ``kind``, over :func:`_scenarios`."""
    templates = {re.sub(r"\{\w+\}", "{}", t) for t in PN.LINK_TEMPLATES.get(kind, ())}
    pattern = [re.compile("^" + re.escape(t).replace(r"\{\}", r"[^.]+") + "$")
               for t in templates]
    names: set[str] = set(PN.OPTIONAL_PARAMETERS[kind])
    for sc in _scenarios():
        params = scenario_to_params(sc)
        node = {"hub_node": HUB, "delay_relay": RELAY, "recorder": RECORDER}.get(
            kind, sc.node_names[0])
        names |= PN.flatten(params[node])
    return {n for n in names if not any(p.match(n) for p in pattern)}, templates


@pytest.mark.parametrize("kind", sorted(MODULES))
def test_table_and_nodes_agree(kind):
    got_names, got_templates = declared(kind)
    want_names, want_templates = table(kind)
    assert got_names == want_names, (
        f"declared by {MODULES[kind]} only: {sorted(got_names - want_names)}; in the table "
        f"only: {sorted(want_names - got_names)}")
    assert got_templates == want_templates


def test_relay_delay_keys_agree():
    """The keys of ``delay.<link>.<key>``: the relay's ``_DELAY_KEYS`` and the table's."""
    tree = ast.parse((ROS / "delay_relay.py").read_text(encoding="utf-8"))
    assign = next(n for n in tree.body if isinstance(n, ast.Assign)
                  and any(isinstance(t, ast.Name) and t.id == "_DELAY_KEYS" for t in n.targets))
    keys = tuple(k for k, _default, _desc in ast.literal_eval(assign.value))
    assert keys == PN.DELAY_KEYS
    # the fault keys come from the core, for both (one object, no copy to drift)
    imports = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
               and n.module and n.module.endswith("core.faults") for a in n.names}
    assert {"PARAM_KEYS", "DIRECTIONS"} <= imports


# --------------------------------------------------------------------- --set is checked
def _build(*sets: str):
    return build_params(load_scenario("paper-impulse"), overrides=parse_param_overrides(list(sets)))


def test_unknown_parameter_is_refused_naming_process_parameter_and_matches():
    with pytest.raises(ConfigError) as err:
        _build("hub.nonexistent=3")
    text = str(err.value)
    assert text.startswith("--set hub.nonexistent: expected a parameter the hub process "
                           "(hub_node) declares"), text
    assert "\n" not in text and "got 'an unknown parameter'" in text


@pytest.mark.parametrize("item, match", [
    ("hub.force_limt=1e3", "force_limit"),
    ("hub.rates=500", "rate"),
    ("node2.comand_limit=5", "command_limit"),
    ("recorder.flush_perod=0.1", "flush_period"),
    ("delay_relay.log_priod=0.01", "log_period"),
    ("delay_relay.delay.node9.a=0.1", "delay.node1.a"),
    ("delay_relay.fault.node1.forward.los=0.1", "fault.node1.forward.loss"),
])
def test_typos_name_the_close_matches(item, match):
    with pytest.raises(ConfigError) as err:
        _build(item)
    text = str(err.value)
    key = item.split("=")[0]
    assert text.startswith(f"--set {key}: expected a parameter the "), text
    assert "close matches: " in text and match in text.split("close matches: ")[1], text


@pytest.mark.parametrize("item", [
    "hub.force_limit=1e3", "hub.max_lag=0.05", "hub.input_time=0.5", "node1.command_limit=10",
    "node3.link_name=node3", "recorder.flush_period=0.1", "recorder.extra_topics=[]",
    "delay_relay.log_period=0.01", "delay_relay.delay.node2.round_trip=0.1",
    "delay_relay.fault.seed=4", "delay_relay.fault.node1.forward.loss=0.2",
])
def test_declared_parameters_are_accepted(item):
    _build(item)


def test_docs_list_every_declared_parameter():
    """The error for an unknown name points at docs/ros.md: it lists every node's parameters."""
    docs = (Path(__file__).resolve().parents[2] / "docs" / "ros.md").read_text(encoding="utf-8")
    for kind in MODULES:
        names, _templates = declared(kind)
        missing = sorted(n for n in names if f"`{n}`" not in docs)
        assert not missing, (kind, missing)
