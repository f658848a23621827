"""``--set KEY=VALUE``: the one definition of the option every command-line front end has.

The runners (``--set NODE.PARAM=VALUE``: one parameter of one process, see
:func:`~tcopc_ros.wire.node_params.parse_param_overrides`), ``tcopc_sim`` and
``tcopc_study`` (``--set PATH=VALUE``: one scenario field, the paths of a study file's
``set:``) all read their items here: the key is everything before the first ``=``, the
value everything after it, read as YAML by the scenario files' loader
(:func:`~tcopc_ros.scenario.yaml_safe_load`: ``1e-3``, ``true``, ``[1, 2]`` keep their
types). Errors are one-line :class:`~tcopc_ros.errors.ConfigError` naming ``--set`` or
``--set KEY``. No rclpy.
"""

from __future__ import annotations

import argparse
from typing import Any

import yaml

from ..errors import ConfigError
from ..scenario import yaml_safe_load

__all__ = ["OPTION", "add_set_argument", "parse_set_items"]

OPTION = "--set"


def add_set_argument(parser: argparse.ArgumentParser, metavar: str, help_text: str) -> None:
    """Add the repeatable ``--set METAVAR`` option (items collected in ``args.set``)."""
    parser.add_argument(OPTION, action="append", default=[], metavar=metavar, help=help_text)


def parse_set_items(items: list[str] | None, form: str) -> list[tuple[str, Any]]:
    """``["a.b=1e-3", ...]`` → ``[("a.b", 0.001), ...]`` in the order given.

    Parameters
    ----------
    items : list of str
        The ``--set`` values as typed.
    form : str
        What one item looks like, for the error (``"PATH=VALUE (e.g. hub.damping=20)"``).

    Raises
    ------
    ConfigError
        ``--set`` (no ``=`` or no key) or ``--set KEY`` (the value is not YAML).
    """
    out: list[tuple[str, Any]] = []
    for item in items or []:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(OPTION, form, item)
        try:
            value = yaml_safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f"{OPTION} {key}", "a YAML scalar or list as the value", text) \
                from None
        out.append((key, value))
    return out
