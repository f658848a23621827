"""``tcopc_sim --set PATH=VALUE`` and ``tcopc_study --set PATH=VALUE``: scenario fields.

The items are read by :func:`tcopc_ros.wire.set_items.parse_set_items` (the reading the
runners' ``--set NODE.PARAM=VALUE`` uses too); a PATH is a scenario field path, as in a
study file's ``set:`` (:mod:`tcopc_ros.study.paths`: ``hub.damping``, ``controller.q[1]``,
``nodes[2].delay.a``, ``nodes[*].follower_bandwidth``), and the result is validated like a
scenario file. An error about a field that a ``--set`` wrote names ``--set FIELD``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..scenario import Scenario, parse_scenario
from ..study.paths import FieldPath, apply_overrides, parse_path
from ..wire.set_items import OPTION, add_set_argument, parse_set_items

__all__ = ["FORM", "add_scenario_set", "scenario_set_items", "apply_scenario_set",
           "renamed_for_set"]

#: What one ``--set`` item of a scenario looks like.
FORM = "PATH=VALUE with a scenario field path (e.g. hub.xi=10, nodes[1].delay.a=0.2)"


def add_scenario_set(parser) -> None:
    """The ``--set PATH=VALUE`` option of tcopc_sim and tcopc_study."""
    add_set_argument(parser, "PATH=VALUE",
                     "set one scenario field, e.g. hub.xi=10, controller.q[1]=1e-4 or "
                     "nodes[*].delay.a=0.2 (repeatable; the value is read as YAML; the paths "
                     "of a study file's set:)")


def scenario_set_items(items: list[str] | None) -> list[tuple[FieldPath, Any]]:
    """The parsed ``--set`` items: (path, value); ConfigError naming ``--set [PATH]``."""
    return [(parse_path(key, f"{OPTION} {key}"), value)
            for key, value in parse_set_items(items, FORM)]


def renamed_for_set(exc: ConfigError, paths: list[FieldPath]) -> ConfigError:
    """``exc`` naming ``--set FIELD`` when FIELD is (inside) one of the ``--set`` paths."""
    for path in paths:
        pattern = re.escape(path.text).replace(re.escape("[*]"), r"\[[0-9]+\]")
        if re.fullmatch(pattern + r"([.\[].*)?", exc.field):
            return ConfigError(f"{OPTION} {exc.field}", exc.expected, exc.actual)
    return exc


def apply_scenario_set(scenario: Scenario, items: list[str] | None) -> Scenario:
    """``scenario`` with the ``--set`` items applied and validated (itself when none)."""
    paths = scenario_set_items(items)
    if not paths:
        return scenario
    raw = apply_overrides(scenario.source, paths)
    try:
        return parse_scenario(raw, base_dir=Path(scenario.base_dir) if scenario.base_dir
                              else None)
    except ConfigError as exc:
        raise renamed_for_set(exc, [p for p, _v in paths]) from None
