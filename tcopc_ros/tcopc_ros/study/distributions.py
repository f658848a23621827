"""What a ``vary:`` entry holds: a grid (a sweep) or a distribution (random draws).

Every distribution turns **one** uniform number ``u`` in [0, 1) into a value by
its inverse cumulative distribution, so a draw always consumes exactly one
random number and the same seed gives the same study bit for bit.

=====================================  ==========================================
``[v1, v2, ...]`` or ``{grid: [...]}``  a sweep over the listed values
``{linspace: [lo, hi, n]}``             a sweep over n evenly spaced numbers
``{geomspace: [lo, hi, n]}``            a sweep over n log-spaced numbers (lo, hi > 0)
``{uniform: [lo, hi]}``                 uniform on [lo, hi)
``{loguniform: [lo, hi]}``              log-uniform on [lo, hi), 0 < lo < hi
``{normal: [mean, std]}``               normal; ``bounds: [lo, hi]`` truncates it
``{integer: [lo, hi]}``                 an integer, uniform on lo..hi (both included)
``{choice: [v1, ...]}``                 one of the values; ``weights: [...]`` optional
=====================================  ==========================================

Distributions on a ``[*]`` path draw one value per node; ``shared: true`` draws
one value for all nodes of a network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError, UnknownKeyError

__all__ = ["Grid", "Distribution", "parse_variation", "DISTRIBUTIONS", "MAX_GRID_POINTS"]

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integer", "choice")
_GRIDS = ("grid", "linspace", "geomspace")
_OPTIONS = {"uniform": set(), "loguniform": set(), "normal": {"bounds"}, "integer": set(),
            "choice": {"weights"}}
#: Most values of one grid (a sweep of more points is a distribution's job).
MAX_GRID_POINTS = 10_000


@dataclass(frozen=True)
class Grid:
    """A sweep: the values of one path, each run of the grid product takes one."""

    values: tuple

    def __len__(self) -> int:
        return len(self.values)


@dataclass(frozen=True)
class Distribution:
    """A distribution of one path's value.

    Attributes
    ----------
    kind : str
        One of :data:`DISTRIBUTIONS`.
    params : tuple
        ``(lo, hi)`` for uniform, loguniform and integer; ``(mean, std, lo, hi)`` for
        normal (bounds ``-inf``/``inf`` when absent); the values for choice.
    weights : tuple of float or None
        Normalized choice weights.
    shared : bool
        One draw for every node of a network (``[*]`` paths only).
    """

    kind: str
    params: tuple
    weights: tuple | None = None
    shared: bool = False

    def draw(self, u: float) -> Any:
        """The value at the uniform quantile ``u`` in [0, 1)."""
        if self.kind == "uniform":
            lo, hi = self.params
            return lo + u * (hi - lo)
        if self.kind == "loguniform":
            lo, hi = self.params
            return float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))))
        if self.kind == "integer":
            lo, hi = self.params
            return int(min(hi, lo + math.floor(u * (hi - lo + 1))))
        if self.kind == "choice":
            if self.weights is None:
                return self.params[min(len(self.params) - 1, int(u * len(self.params)))]
            index = int(np.searchsorted(np.cumsum(self.weights), u, side="right"))
            return self.params[min(index, len(self.params) - 1)]
        mean, std, lo, hi = self.params
        from scipy.stats import truncnorm

        a, b = (lo - mean) / std, (hi - mean) / std
        value = float(truncnorm.ppf(max(u, 1e-300), a, b, loc=mean, scale=std))
        return min(max(value, lo), hi)


def _numbers(value: Any, count: int, field: str, what: str) -> list[float]:
    if not isinstance(value, list) or len(value) != count or any(
            isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
            for x in value):
        raise ConfigError(field, f"{what} ({count} finite numbers)", value)
    return [float(x) for x in value]


def parse_variation(spec: Any, field: str, per_node: bool) -> Grid | Distribution:
    """Validate one ``vary:`` value (a list, a grid form or a distribution mapping).

    Parameters
    ----------
    spec : Any
        The YAML value.
    field : str
        ``vary.<path>``, named in errors.
    per_node : bool
        The path has a ``[*]`` (``shared`` is allowed).
    """
    if isinstance(spec, list):
        spec = {"grid": spec}
    if not isinstance(spec, dict):
        raise ConfigError(field, "a grid (a list of values) or a distribution such as "
                          "{uniform: [0.01, 0.3]}", spec)
    kinds = [k for k in spec if k in DISTRIBUTIONS or k in _GRIDS]
    if len(kinds) != 1:
        raise ConfigError(field, "exactly one of " + ", ".join(_GRIDS + DISTRIBUTIONS),
                          sorted(map(str, spec)))
    kind = kinds[0]
    allowed = {kind, "shared"} | _OPTIONS.get(kind, set())
    unknown = sorted(set(map(str, spec)) - allowed)
    if unknown:
        raise UnknownKeyError(f"{field}.{unknown[0]}", unknown[0], allowed)
    shared = spec.get("shared", False)
    if not isinstance(shared, bool):
        raise ConfigError(f"{field}.shared", "true or false", shared)
    if shared and not per_node:
        raise ConfigError(f"{field}.shared", "shared only on a [*] path", shared)
    where = f"{field}.{kind}"
    value = spec[kind]
    if kind in _GRIDS:
        if shared:
            raise ConfigError(f"{field}.shared", "shared only with a distribution (a grid "
                              "value is the same on every node)", shared)
        if kind == "grid":
            if not isinstance(value, list) or not 1 <= len(value) <= MAX_GRID_POINTS:
                raise ConfigError(where, f"a list of 1 to {MAX_GRID_POINTS} values", value)
            return Grid(tuple(value))
        if not isinstance(value, list) or len(value) != 3:
            raise ConfigError(where, "[lo, hi, n]", value)
        lo, hi = _numbers(value[:2], 2, where, "[lo, hi, n]")
        n = value[2]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_GRID_POINTS:
            raise ConfigError(where, f"[lo, hi, n] with n an integer 1..{MAX_GRID_POINTS}", value)
        if kind == "geomspace":
            if not (lo > 0 and hi > 0):
                raise ConfigError(where, "[lo, hi, n] with lo, hi > 0", value)
            return Grid(tuple(float(x) for x in np.geomspace(lo, hi, n)))
        return Grid(tuple(float(x) for x in np.linspace(lo, hi, n)))
    if kind == "choice":
        if not isinstance(value, list) or not 1 <= len(value) <= MAX_GRID_POINTS:
            raise ConfigError(where, f"a list of 1 to {MAX_GRID_POINTS} values", value)
        weights = spec.get("weights")
        if weights is not None:
            weights = _numbers(weights, len(value), f"{field}.weights",
                               "one weight >= 0 per value")
            if any(w < 0 for w in weights) or sum(weights) <= 0:
                raise ConfigError(f"{field}.weights", "weights >= 0, not all zero", weights)
            weights = tuple(w / sum(weights) for w in weights)
        return Distribution(kind, tuple(value), weights, shared)
    if kind == "integer":
        if not isinstance(value, list) or len(value) != 2 or any(
                isinstance(x, bool) or not isinstance(x, int) for x in value) \
                or value[0] > value[1]:
            raise ConfigError(where, "[lo, hi]: two integers, lo <= hi", value)
        return Distribution(kind, (int(value[0]), int(value[1])), None, shared)
    if kind == "normal":
        mean, std = _numbers(value, 2, where, "[mean, std]")
        if std <= 0:
            raise ConfigError(where, "[mean, std] with std > 0", value)
        lo, hi = -math.inf, math.inf
        if "bounds" in spec:
            lo, hi = _numbers(spec["bounds"], 2, f"{field}.bounds", "[lo, hi]")
            if not lo < hi:
                raise ConfigError(f"{field}.bounds", "[lo, hi] with lo < hi", spec["bounds"])
        return Distribution(kind, (mean, std, lo, hi), None, shared)
    lo, hi = _numbers(value, 2, where, "[lo, hi]")
    if not lo < hi:
        raise ConfigError(where, "[lo, hi] with lo < hi", value)
    if kind == "loguniform" and lo <= 0:
        raise ConfigError(where, "[lo, hi] with 0 < lo < hi", value)
    return Distribution(kind, (lo, hi), None, shared)
