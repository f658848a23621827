"""Drawing a study's networks: grid points x random draws, reproducible bit for bit.

Run ``r`` of a study is grid point ``g = r // runs`` and replicate ``j = r % runs``.
The random numbers of a replicate come from generators seeded with
``(seed, j, key(path), attempt)`` — ``key`` a hash of the ``vary:`` entry's path text — so

- the same seed gives the same study, whatever the number of workers;
- the first ``n`` networks of a study of ``N > n`` runs are those of the ``n``-run study;
- every grid point sees the same random networks (common random numbers: a sweep's
  effect is not mixed up with network-to-network variation);
- an entry draws the same values whatever the other entries are: a study that adds a
  sweep to another study's ``vary:`` (same seed) sees that study's networks.

A network that fails ``require:`` is redrawn (``attempt + 1``) until it passes.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from .distributions import Grid
from .paths import (
    MISSING,
    FieldPath,
    apply_overrides,
    get_value,
    node_is_active,
    set_value,
    strip_private,
)
from .spec import Perturbation, StudySpec, Variant

__all__ = ["Network", "sample_network", "sample_networks", "variant_scenario", "value_columns",
           "perturbed_scenario"]

#: Uniform numbers drawn per ``vary:`` entry and network (one per node, at most 64 nodes).
_DRAWS = 64


@dataclass(frozen=True)
class Network:
    """One sampled network (before a variant is applied).

    Attributes
    ----------
    run : int
        Run id, 0-based.
    grid_point, replicate : int
        ``run = grid_point * runs + replicate``.
    values : dict
        Column name (the path, ``[*]`` made concrete) → the value set.
    scenario : dict
        The concrete scenario mapping (the study's bookkeeping removed).
    attempts : int
        Draws needed to meet ``require:`` (1 when it passed at once).
    active_nodes : int or None
        Nodes whose impedance ``sign·(m s + b + k/s)`` has a negative coefficient; None
        when the study neither varies impedance coefficients nor requires active nodes.
    """

    run: int
    grid_point: int
    replicate: int
    values: dict
    scenario: dict
    attempts: int
    active_nodes: int | None = None


def _path_key(text: str) -> int:
    """A stable 64-bit key of a path's text (seeds its random numbers)."""
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


def _grid_indices(spec: StudySpec, grid_point: int) -> list[int]:
    """Index into each grid for a grid point (the last grid varies fastest)."""
    indices = []
    for variation in reversed(spec.grids):
        grid_point, index = divmod(grid_point, len(variation.spec))
        indices.append(index)
    return indices[::-1]


def _column_value(value: Any) -> Any:
    """A value as a result column holds it: numbers and text as they are, the rest as JSON."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value, sort_keys=True)


def _apply(raw: dict, path: FieldPath, values: list, record: dict) -> None:
    """Set one entry's values (one per node on ``[*]`` paths) and record the columns."""
    if path.expands:
        for i in range(len(raw["nodes"])):
            set_value(raw, path, values[i], node=i)
            record[path.concrete(i)] = _column_value(values[i])
    else:
        set_value(raw, path, values[0])
        record[path.text] = _column_value(values[0])


def sample_network(spec: StudySpec, run: int) -> Network:
    """Draw network ``run`` of the study.

    Raises
    ------
    ConfigError
        When ``require:`` cannot be met in ``max_tries`` draws, or a value cannot be set.
    """
    grid_point, replicate = divmod(run, spec.runs)
    grid_values = dict(zip((v.path.text for v in spec.grids), _grid_indices(spec, grid_point)))
    for attempt in range(spec.max_tries):
        raw = copy.deepcopy(spec.base)
        record: dict[str, Any] = {}
        for variation in spec.variations:
            path, dist = variation.path, variation.spec
            if isinstance(dist, Grid):
                values = [dist.values[grid_values[path.text]]] * _DRAWS
            else:
                rng = np.random.default_rng([spec.seed, replicate, _path_key(path.text),
                                             attempt])
                u = rng.random(_DRAWS).tolist()
                values = [dist.draw(u[0])] * _DRAWS if dist.shared else [dist.draw(x)
                                                                          for x in u]
            _apply(raw, path, values, record)
        counted = spec.min_active_nodes > 0 or any(v.path.is_coefficient
                                                    for v in spec.variations)
        active = sum(node_is_active(node, f"nodes[{i}].impedance")
                     for i, node in enumerate(raw["nodes"])) if counted else 0
        if active >= spec.min_active_nodes:
            raw = strip_private(raw)
            raw["name"] = f"{spec.name}-run{run}"
            return Network(run, grid_point, replicate, record, raw, attempt + 1,
                           active if counted else None)
    raise ConfigError("require.min_active_nodes", f"a constraint that sampled networks can meet "
                      f"(network {run} failed it {spec.max_tries} times; raise "
                      "require.max_tries or change vary:)", spec.min_active_nodes)


def sample_networks(spec: StudySpec) -> list[Network]:
    """Every network of the study, run 0 first."""
    return [sample_network(spec, run) for run in range(spec.total_runs)]


def variant_scenario(network: dict, variant: Variant) -> dict:
    """The concrete scenario mapping of a network under a variant (validated later)."""
    raw = apply_overrides(network, list(variant.overrides))
    raw["name"] = f"{network['name']}-{variant.name}"
    return strip_private(raw)


def value_columns(spec: StudySpec) -> list[str]:
    """Names of the sampled-value columns, in ``vary:`` order (``[*]`` over every node)."""
    columns = []
    for variation in spec.variations:
        path = variation.path
        if path.expands:
            columns.extend(path.concrete(i) for i in range(spec.max_nodes))
        else:
            columns.append(path.text)
    return columns


def _perturbed_number(value: Any, u: float, relative: float, field: str) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, "a number (or a list of numbers) to perturb", value)
    if not np.isfinite(value):
        return value                  # an infinite bound stays infinite
    return float(value) * (1.0 + relative * u)


def perturbed_scenario(raw: dict, perturb: Perturbation, seed: int, run: int,
                       index: int) -> dict:
    """Rerun ``index`` of network ``run``: ``raw`` with every number at ``perturb.paths``
    multiplied by ``1 + relative·u``.

    ``u`` is uniform on [-1, 1), from numpy's PCG64 seeded with ``(seed, run, index,
    key("perturb:" + path))``: one per node on a ``[*]`` path, one per element when the
    path holds a list. The same network and rerun get the same ``u`` under every variant
    (a variant's paired comparison sees the same perturbed network). Rerun 0 is ``raw``
    itself. Infinite values stay as they are.

    Raises
    ------
    ConfigError
        Naming ``perturb.paths[i]`` when a path holds no number or list of numbers.
    """
    if index == 0:
        return raw
    out = copy.deepcopy(raw)
    for i, path in enumerate(perturb.paths):
        field = f"perturb.paths[{i}] ({path.text})"
        rng = np.random.default_rng([seed, run, index, _path_key("perturb:" + path.text)])
        u = rng.uniform(-1.0, 1.0, _DRAWS).tolist()
        for k, node in enumerate(range(len(out["nodes"])) if path.expands else [None]):
            try:
                value = get_value(out, path, node)
            except ConfigError as exc:
                raise ConfigError(field, exc.expected, exc.actual) from None
            if value is MISSING:
                continue
            if isinstance(value, list) and not path.expands:
                if len(value) > _DRAWS:
                    raise ConfigError(field, f"a list of at most {_DRAWS} numbers", value)
                new = [_perturbed_number(x, u[j], perturb.relative, field)
                       for j, x in enumerate(value)]
            else:
                new = _perturbed_number(value, u[k], perturb.relative, field)
            if new != value:
                set_value(out, path, new, node=node)
    return out
