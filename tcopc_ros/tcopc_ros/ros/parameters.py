"""Node parameters declared with descriptors and read back validated (one-line errors)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from ..errors import ConfigError
from .lifecycle import short_reason

__all__ = ["Params", "NAME_PARAMETERS"]


_TYPES = {
    bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
}


#: Parameters whose values become topic-name tokens and file names: each must be a ROS
#: name (``[A-Za-z][A-Za-z0-9_]*``), checked where they are declared, whichever node does.
NAME_PARAMETERS = ("node_names", "link_name")


class Params:
    """Declare parameters with descriptors and read them back validated.

    Every failure raises :class:`ConfigError` naming the parameter, what was expected
    and the value given (``parameter rate: expected a number >= 0.001 and <= 100000,
    got 0.0``). The names in :data:`NAME_PARAMETERS` are also checked to be ROS names
    (``node_names``: unique, not a process name; see
    :func:`tcopc_ros.scenario.validate_node_names`).
    """

    def __init__(self, node) -> None:
        self.node = node

    def _given(self, name: str) -> Any:
        """The value the user gave for ``name`` (``-p``/``--params-file``), or a description."""
        overrides = getattr(self.node, "_parameter_overrides", None) or {}
        given = overrides.get(name)
        return given.value if given is not None else None

    def get(self, name: str, default: Any, description: str, *, kind: type | str | None = None,
            lower: float | None = None, upper: float | None = None,
            choices: Sequence[str] | None = None, read_only: bool = True) -> Any:
        if kind is None:
            kind = type(default)
        if kind == "double_array":
            ptype = ParameterType.PARAMETER_DOUBLE_ARRAY
        elif kind == "string_array":
            ptype = ParameterType.PARAMETER_STRING_ARRAY
        else:
            ptype = _TYPES[kind]
        desc = ParameterDescriptor(name=name, type=ptype, description=description,
                                   read_only=read_only)
        if choices:
            desc.additional_constraints = "one of: " + ", ".join(choices)
        if kind in (float, "double_array"):
            # accept integers written in YAML (``rate: 500``) for double parameters; the
            # type is checked below instead of by rclpy
            desc.dynamic_typing = True
        if ptype == ParameterType.PARAMETER_DOUBLE and lower is not None and upper is not None \
                and math.isfinite(lower) and math.isfinite(upper):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lower),
                                                            to_value=float(upper), step=0.0)]
        if ptype == ParameterType.PARAMETER_INTEGER and lower is not None and upper is not None:
            desc.integer_range = [IntegerRange(from_value=int(lower), to_value=int(upper), step=1)]
        try:
            value0 = default
            if isinstance(default, list) and not default:
                # an empty list has no type: a dynamic double array starts unset (None)
                value0 = (None if kind == "double_array" else Parameter.Type.STRING_ARRAY)
            param = self.node.declare_parameter(name, value0, desc)
        except Exception as exc:  # InvalidParameterTypeException, InvalidParameterValueException
            given = self._given(name)
            raise ConfigError(f"parameter {name}", _article(_kind_name(kind))
                              + _bounds(lower, upper, choices),
                              short_reason(exc) if given is None else given) from None
        value = param.value
        if kind in (float, "double_array"):
            items = value if kind == "double_array" and isinstance(value, (list, tuple)) \
                else [value]
            if kind == "double_array" and value is None:
                items = []
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
                raise ConfigError(f"parameter {name}", _article(_kind_name(kind))
                                  + _bounds(lower, upper, choices), value)
        if ptype == ParameterType.PARAMETER_DOUBLE_ARRAY:
            value = [float(v) for v in (value or [])]
        elif ptype == ParameterType.PARAMETER_STRING_ARRAY:
            value = [str(v) for v in (value or [])]
        elif kind is float:
            value = float(value)
            if not math.isfinite(value) and not (lower is None and upper is None):
                raise ConfigError(f"parameter {name}", "a finite number", value)
        if kind in (int, float) and ((lower is not None and value < lower)
                                     or (upper is not None and value > upper)):
            raise ConfigError(f"parameter {name}", f"a number{_bounds(lower, upper, None)}", value)
        if choices and value not in choices:
            raise ConfigError(f"parameter {name}", "one of " + ", ".join(choices), value)
        if name in NAME_PARAMETERS:
            _check_names(name, value)
        return value


def _check_names(name: str, value: Any) -> None:
    from ..scenario import NODE_NAME_RE, validate_node_names

    if isinstance(value, list):
        validate_node_names(value, f"parameter {name}")
    elif value and not NODE_NAME_RE.fullmatch(str(value)):
        raise ConfigError(f"parameter {name}", "a ROS name (an ASCII letter, then up to 62 "
                          "letters, digits or underscores) or empty", value)


def _article(noun: str) -> str:
    return ("an " if noun[:1] in "aeiou" else "a ") + noun


def _kind_name(kind) -> str:
    return {bool: "bool", int: "integer", float: "number", str: "string",
            "double_array": "list of numbers",
            "string_array": "list of strings"}.get(kind, str(kind))


def _bounds(lower, upper, choices) -> str:
    if choices:
        return " (one of " + ", ".join(choices) + ")"
    parts = []
    if lower is not None:
        parts.append(f">= {lower:g}")
    if upper is not None:
        parts.append(f"<= {upper:g}")
    return (" " + " and ".join(parts)) if parts else ""

