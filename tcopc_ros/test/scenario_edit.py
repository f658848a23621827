"""Built-in scenarios with a few fields changed, for tests (``from scenario_edit import ...``;
pytest puts this folder on ``sys.path``)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import Scenario, load_scenario, parse_scenario


def edited_raw(name: str = "paper-sine", *, hub: dict | None = None,
               controller: dict | None = None, **top) -> dict:
    """The YAML form of built-in scenario ``name`` with ``hub`` and ``controller`` fields
    updated and top-level fields (e.g. ``duration``) replaced; a deep copy."""
    raw = copy.deepcopy(load_scenario(name).source)
    raw.update(top)
    for section, changes in (("hub", hub), ("controller", controller)):
        if changes:
            raw[section] = {**raw.get(section, {}), **changes}
    return raw


def edited(name: str = "paper-sine", **changes) -> Scenario:
    """:func:`edited_raw`, parsed."""
    return parse_scenario(edited_raw(name, **changes))


def edited_file(path: Path, name: str = "paper-sine", **changes) -> Path:
    """:func:`edited_raw` written as a scenario file at ``path``."""
    path.write_text(yaml.safe_dump(edited_raw(name, **changes)), encoding="utf-8")
    return path


def refused(name: str = "paper-sine", **changes) -> ConfigError:
    """The one-line error :func:`edited` raises for ``changes`` (the test fails if none)."""
    with pytest.raises(ConfigError) as err:
        edited(name, **changes)
    assert "\n" not in str(err.value)
    return err.value
