"""Scenario field paths: ``nodes[*].delay.a``, ``controller.q[1]``, ``nodes`` and friends.

A path names a place in a scenario mapping (the YAML a scenario file holds):
dotted keys, each optionally followed by an index ``[i]`` or by ``[*]`` (every
element: every node, every diagonal entry of Q). Three paths are special:

- ``nodes`` alone is the **number of remote nodes** (see :func:`resize_nodes`);
- ``nodes[i].impedance.m``, ``.b``, ``.k`` and ``.sign`` are the **coefficients** of an
  impedance ``Z(s) = sign·(m·s + b + k/s)`` (see :func:`set_impedance_coefficient`);
- ``controller.q[i]`` and ``controller.alpha_max[i]`` are entries of a diagonal Q and of
  per-link bounds, lists with one entry per node.

Everything here works on plain mappings (``dict``/``list``); the result is
validated by :func:`~tcopc_ros.scenario.parse_scenario` afterwards.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

__all__ = ["FieldPath", "parse_path", "set_value", "get_value", "MISSING", "resize_nodes",
           "impedance_coefficients", "impedance_text", "node_is_active", "apply_overrides",
           "COEFFICIENTS", "PER_NODE_LISTS"]

#: Coefficient names of an impedance ``sign·(m·s + b + k/s)``.
COEFFICIENTS = ("m", "b", "k", "sign")
#: Controller lists with one entry per node (resized with the node count).
PER_NODE_LISTS = ("q", "alpha_max")

_SEGMENT = re.compile(r"(?P<key>[A-Za-z_][A-Za-z0-9_]*)(?:\[(?P<index>\*|[0-9]{1,4})\])?")


@dataclass(frozen=True)
class FieldPath:
    """A parsed path: ``(key, index)`` segments; ``index`` is an int, ``"*"`` or None."""

    text: str
    segments: tuple[tuple[str, int | str | None], ...]

    @property
    def is_node_count(self) -> bool:
        """``nodes`` alone: the number of remote nodes."""
        return self.segments == (("nodes", None),)

    @property
    def node_index(self) -> int | str | None:
        """The node index of a ``nodes[i]....`` path (int or ``"*"``), else None."""
        key, index = self.segments[0]
        return index if key == "nodes" and len(self.segments) > 1 else None

    @property
    def is_coefficient(self) -> bool:
        """``nodes[i].impedance.<m|b|k|sign>``."""
        return (self.node_index is not None and len(self.segments) == 3
                and self.segments[1] == ("impedance", None)
                and self.segments[2][0] in COEFFICIENTS and self.segments[2][1] is None)

    @property
    def per_node_list(self) -> str | None:
        """``q`` or ``alpha_max`` for ``controller.q[i]`` / ``controller.alpha_max[i]``."""
        if (len(self.segments) == 2 and self.segments[0] == ("controller", None)
                and self.segments[1][0] in PER_NODE_LISTS and self.segments[1][1] is not None):
            return self.segments[1][0]
        return None

    @property
    def expands(self) -> bool:
        """True when the path has a ``[*]``: one value per node."""
        return any(index == "*" for _, index in self.segments)

    def concrete(self, i: int) -> str:
        """The path text with ``[*]`` replaced by ``[i]``."""
        return self.text.replace("[*]", f"[{i}]")


def parse_path(text: Any, field: str) -> FieldPath:
    """Parse a path; ConfigError naming ``field`` if it is not one.

    Integer indices may follow any key that holds a list; at most one ``[*]``, and only on
    ``nodes`` or on ``controller.q``/``controller.alpha_max``.
    """
    if not isinstance(text, str) or not 0 < len(text) <= 200:
        raise ConfigError(field, "a scenario field path such as nodes[*].delay.a", text)
    parts = text.split(".")
    segments = []
    for part in parts:
        match = _SEGMENT.fullmatch(part)
        if not match:
            raise ConfigError(field, "a scenario field path such as nodes[*].delay.a "
                              "(keys, each with an optional [index] or [*])", text)
        index = match["index"]
        segments.append((match["key"], None if index is None else
                         (index if index == "*" else int(index))))
    path = FieldPath(text, tuple(segments))
    stars = [i for i, (_, index) in enumerate(segments) if index == "*"]
    if len(stars) > 1 or (stars and not (
            (stars[0] == 0 and segments[0][0] == "nodes")
            or path.per_node_list is not None)):
        raise ConfigError(field, "at most one [*], on nodes or on controller.q / "
                          "controller.alpha_max", text)
    return path


# ------------------------------------------------------------------ setting values
def set_value(raw: dict, path: FieldPath, value: Any, node: int | None = None) -> None:
    """Set ``value`` at ``path`` in the scenario mapping ``raw`` (in place).

    ``node`` replaces a ``[*]``. A node index beyond the network's nodes is skipped (a
    study whose node count varies applies ``nodes[5]...`` only to networks that have a
    sixth node). Missing intermediate mappings are created; the scenario validation
    rejects what is not a scenario field.
    """
    if path.is_node_count:
        resize_nodes(raw, value)
        return
    if path.is_coefficient:
        index = node if path.node_index == "*" else path.node_index
        if index < len(raw["nodes"]):
            set_impedance_coefficient(raw["nodes"][index], path.segments[2][0], value,
                                      f"nodes[{index}].impedance")
        return
    list_name = path.per_node_list
    if list_name is not None:
        index = node if path.segments[1][1] == "*" else path.segments[1][1]
        ctrl = raw.setdefault("controller", {})
        count = len(raw["nodes"])
        if index >= count:
            return
        current = ctrl.get(list_name)
        entries = _per_node_entries(current, count, list_name)
        entries[index] = value
        ctrl[list_name] = entries
        return
    target: Any = raw
    segments = list(path.segments)
    for depth, (key, index) in enumerate(segments):
        last = depth == len(segments) - 1
        if index is None:
            if last:
                target[key] = copy.deepcopy(value)
                return
            if not isinstance(target.get(key), dict):
                target[key] = {}
            target = target[key]
            continue
        items = target.get(key)
        position = node if index == "*" else index
        if not isinstance(items, list):
            raise ConfigError(path.text, f"a list at {key} in the base scenario", items)
        if position >= len(items):
            return
        if last:
            items[position] = copy.deepcopy(value)
            return
        if not isinstance(items[position], dict):
            items[position] = {}
        target = items[position]


#: What :func:`get_value` returns for a node index beyond the network's nodes.
MISSING = object()


def get_value(raw: dict, path: FieldPath, node: int | None = None) -> Any:
    """The value at ``path`` in the scenario mapping ``raw`` (``node`` replaces a ``[*]``).

    ``controller.q[i]`` / ``controller.alpha_max[i]`` read the per-node list as the study
    sets it (an absent Q is all ones, an absent bound infinite). An index beyond a list (a
    node the network does not have) gives :data:`MISSING`.

    Raises
    ------
    ConfigError
        Naming the path when the scenario has no such field.
    """
    list_name = path.per_node_list
    if list_name is not None:
        index = node if path.segments[1][1] == "*" else path.segments[1][1]
        count = len(raw["nodes"])
        if index >= count:
            return MISSING
        current = (raw.get("controller") or {}).get(list_name)
        return _per_node_entries(current, count, list_name)[index]
    target: Any = raw
    for key, index in path.segments:
        if not isinstance(target, dict) or key not in target:
            raise ConfigError(path.text, "a field of the scenario", f"no '{key}' there")
        target = target[key]
        if index is not None:
            position = node if index == "*" else index
            if not isinstance(target, list):
                raise ConfigError(path.text, f"a list at {key}", target)
            if position >= len(target):
                return MISSING
            target = target[position]
    return copy.deepcopy(target)


def _per_node_entries(current: Any, count: int, name: str) -> list:
    """A per-node list of ``count`` entries from a scalar, a list or None (``q`` → ones)."""
    if current is None:
        return [1.0] * count if name == "q" else [math.inf] * count
    if isinstance(current, list) and current and isinstance(current[0], list):
        raise ConfigError(f"controller.{name}", "a diagonal (a list of numbers) in the base "
                          "scenario when a study sets its entries or the node count", current)
    if not isinstance(current, list):
        return [current] * count
    entries = list(current[:count])
    while len(entries) < count:
        entries.append(entries[-1] if entries else 1.0)
    return entries


def resize_nodes(raw: dict, count: Any) -> None:
    """Give the network ``count`` remote nodes (in place).

    Fewer: the first ``count`` nodes are kept. More: the last node is copied, named
    ``node<i+1>`` (``node<i+1>_<j>`` if that name is taken). The per-node controller
    lists (diagonal ``q``, a list ``alpha_max``) are cut or extended with their last entry.
    """
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 64:
        raise ConfigError("nodes", "a node count: an integer from 1 to 64", count)
    nodes = raw["nodes"]
    del nodes[count:]
    names = {n.get("name", f"node{i + 1}") for i, n in enumerate(nodes)}
    while len(nodes) < count:
        template = copy.deepcopy(nodes[-1])
        name, j = f"node{len(nodes) + 1}", 1
        while name in names:
            name, j = f"node{len(nodes) + 1}_{j}", j + 1
        template["name"] = name
        names.add(name)
        nodes.append(template)
    ctrl = raw.get("controller")
    if isinstance(ctrl, dict):
        for name in PER_NODE_LISTS:
            if isinstance(ctrl.get(name), list):
                ctrl[name] = _per_node_entries(ctrl[name], count, name)


# ------------------------------------------------------------------ impedance coefficients
def impedance_coefficients(text: Any, field: str) -> dict[str, float]:
    """``{m, b, k, sign}`` of an impedance text of the form ``m·s + b + k/s`` (sign = 1).

    Raises
    ------
    ConfigError
        When the text is not of that form (e.g. it has a pole other than ``s = 0``).
    """
    import numpy as np

    from ..core.tf_parse import rational_coefficients

    if not isinstance(text, str):
        raise ConfigError(field, "impedance text such as '10*s + 5 + 400/s'", text)
    # the coefficients python-control would hold, without importing it (~2 s)
    num, den = rational_coefficients(text, field)
    num = num / den[0]
    den = den / den[0]
    form = ConfigError(field, "an impedance of the form m*s + b + k/s (to vary its "
                       "coefficients)", text)
    if den.size == 1:          # m s + b  (k = 0)
        padded = np.concatenate([np.zeros(max(0, 2 - num.size)), num])
        if num.size > 2:
            raise form
        m, b, k = padded[0], padded[1], 0.0
    elif den.size == 2 and den[1] == 0.0 and num.size <= 3:
        padded = np.concatenate([np.zeros(3 - num.size), num])
        m, b, k = padded
    else:
        raise form
    return {"m": float(m), "b": float(b), "k": float(k), "sign": 1.0}


def impedance_text(coefficients: dict[str, float]) -> str:
    """The text of ``sign·(m·s + b + k/s)``: ``"10.0*s + 5.0 + 400.0/s"``, zero terms left out.

    Numbers are written with ``repr`` (they read back bit for bit).
    """
    sign = coefficients.get("sign", 1.0)
    m, b, k = (sign * coefficients[c] for c in ("m", "b", "k"))
    terms = [f"{m!r}*s" if m else "", f"{b!r}" if b else "", f"{k!r}/s" if k else ""]
    text = " + ".join(t for t in terms if t) or "0.0"
    return text.replace("+ -", "- ")


def set_impedance_coefficient(node: dict, name: str, value: Any, field: str) -> None:
    """Set one coefficient of a node's impedance (in place); the text is rewritten."""
    if name == "sign":
        if value not in (1, -1) or isinstance(value, bool):
            raise ConfigError(f"{field}.sign", "1 or -1", value)
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        raise ConfigError(f"{field}.{name}", "a finite number", value)
    coefficients = node.get("_coefficients")
    if coefficients is None:
        coefficients = impedance_coefficients(node.get("impedance"), field)
    coefficients = dict(coefficients, **{name: float(value)})
    node["_coefficients"] = coefficients
    node["impedance"] = impedance_text(coefficients)


def node_is_active(node: dict, field: str) -> bool:
    """True when the node's impedance ``sign·(m s + b + k/s)`` has a negative coefficient.

    Such an impedance is not positive real: the node can generate energy (non-passive).
    """
    coefficients = node.get("_coefficients") or impedance_coefficients(node.get("impedance"),
                                                                        field)
    sign = coefficients.get("sign", 1.0)
    return any(sign * coefficients[c] < 0 for c in ("m", "b", "k"))


def strip_private(raw: dict) -> dict:
    """The scenario mapping without the study's bookkeeping keys (``_coefficients``)."""
    clean = copy.deepcopy(raw)
    for node in clean.get("nodes", []):
        if isinstance(node, dict):
            node.pop("_coefficients", None)
    return clean


def apply_overrides(raw: dict, overrides: list[tuple[FieldPath, Any]]) -> dict:
    """A copy of ``raw`` with fixed ``(path, value)`` overrides applied (``[*]``: every node)."""
    out = copy.deepcopy(raw)
    for path, value in overrides:
        if path.is_node_count:
            set_value(out, path, value)
    for path, value in overrides:
        if path.is_node_count:
            continue
        count = len(out["nodes"])
        for i in range(count) if path.expands else [None]:
            set_value(out, path, value, node=i)
    return out
