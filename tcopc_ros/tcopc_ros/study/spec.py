"""Study files: YAML, validated field by field like scenario files.

A study names a base scenario, how many random networks to draw and from which
seed, the variants to compare on every network, and ``vary:`` — scenario field
paths mapped to grids or distributions. See ``docs/study.md`` for the schema.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..errors import ConfigError, UnknownKeyError
from ..scenario import (
    BUILTIN_SCENARIOS,
    Scenario,
    check_document,
    load_scenario,
    load_yaml_file,
    load_yaml_text,
    parse_scenario,
)
from .distributions import Distribution, Grid, parse_variation
from .paths import (
    FieldPath,
    apply_overrides,
    impedance_coefficients,
    parse_path,
    strip_private,
)

__all__ = ["StudySpec", "Variant", "Variation", "Perturbation", "parse_perturb", "load_study",
           "parse_study", "read_study_yaml", "with_runs",
           "MAX_RUNS", "MAX_ROWS", "VARIANT_NAME_RE"]

_TOP_KEYS = {"name", "description", "base", "set", "runs", "seed", "variants", "vary", "require",
             "report", "perturb"}
_REQUIRE_KEYS = {"min_active_nodes", "max_tries"}
_REPORT_KEYS = {"metrics", "paired"}
_PERTURB_KEYS = {"repeats", "relative", "paths"}
#: Perturbed reruns per network at most, and the default size and paths of a perturbation.
MAX_REPEATS = 100
DEFAULT_PERTURB_RELATIVE = 1.0e-12
DEFAULT_PERTURB_PATHS = ("controller.q[*]",)
#: Most random draws (per grid point) and most result rows (runs x grid points x variants).
MAX_RUNS = 1_000_000
MAX_ROWS = 5_000_000
MAX_VARIANTS = 64
MAX_VARY = 64
VARIANT_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,39}")
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,79}")


@dataclass(frozen=True)
class Variant:
    """One way of running every network: a name and fixed ``(path, value)`` overrides."""

    name: str
    overrides: tuple[tuple[FieldPath, Any], ...]


@dataclass(frozen=True)
class Variation:
    """One ``vary:`` entry: the path and its grid or distribution."""

    path: FieldPath
    spec: Grid | Distribution

    @property
    def is_grid(self) -> bool:
        return isinstance(self.spec, Grid)


@dataclass(frozen=True)
class Perturbation:
    """``perturb:``: every network rerun ``repeats`` times with tiny relative changes.

    Rerun ``p`` (1 … repeats) multiplies each number at each path by ``1 + relative·u``,
    ``u`` uniform on [-1, 1), drawn from PCG64 seeded with ``(seed, run, p, key(path))``
    (one ``u`` per node on ``[*]`` paths, per element of a list). Rerun 0 is the network as
    drawn. See :func:`~tcopc_ros.study.sampling.perturbed_scenario`.
    """

    repeats: int
    relative: float
    paths: tuple[FieldPath, ...]


@dataclass(frozen=True)
class StudySpec:
    """A validated study.

    Attributes
    ----------
    name : str
    runs : int
        Random draws per grid point (1 when nothing is random).
    seed : int
    base : dict
        The base scenario mapping with ``set:`` applied (file paths made absolute).
    variants : tuple of Variant
    variations : tuple of Variation
        In file order; the node count (``nodes``) is applied first.
    min_active_nodes : int
        Each network must have at least this many non-passive nodes (redrawn until it has).
    max_tries : int
        Draws per network before the constraint is declared impossible.
    metrics : tuple of str
        Metric columns the report plots (empty: its default list).
    perturb : Perturbation or None
        Perturbed reruns of every network (None, or ``repeats == 0``: none).
    paired : tuple of (str, str)
        ``report.paired``: variant pairs whose verdicts the report computes (empty: the
        first variant against each other one when the study perturbs, else none).
    source : dict
        The validated study mapping (written to ``study.json``).
    """

    name: str
    runs: int
    seed: int
    base: dict
    variants: tuple[Variant, ...]
    variations: tuple[Variation, ...]
    min_active_nodes: int
    max_tries: int
    metrics: tuple[str, ...]
    source: dict
    perturb: Perturbation | None = None
    paired: tuple[tuple[str, str], ...] = ()

    @property
    def repeats(self) -> int:
        """Perturbed reruns per network (0: the study does not perturb)."""
        return self.perturb.repeats if self.perturb is not None else 0

    @property
    def verdict_pairs(self) -> tuple[tuple[str, str], ...]:
        """The pairs the report's paired verdicts compare (see ``paired``)."""
        if self.paired:
            return self.paired
        if self.repeats and len(self.variants) > 1:
            first = self.variants[0].name
            return tuple((first, v.name) for v in self.variants[1:])
        return ()

    @property
    def base_public(self) -> dict:
        """The base scenario mapping without the study's bookkeeping keys."""
        return strip_private(self.base)

    @property
    def grids(self) -> tuple[Variation, ...]:
        return tuple(v for v in self.variations if v.is_grid)

    @property
    def grid_points(self) -> int:
        """Number of points of the grid product (1 without grids)."""
        return math.prod(len(v.spec) for v in self.grids)

    @property
    def total_runs(self) -> int:
        """Networks of the study: grid points x runs."""
        return self.grid_points * self.runs

    @property
    def max_nodes(self) -> int:
        """Largest node count a network of the study can have."""
        for v in self.variations:
            if v.path.is_node_count:
                values = v.spec.values if v.is_grid else (
                    v.spec.params if v.spec.kind == "choice" else (v.spec.params[1],))
                return max(int(x) for x in values)
        return len(self.base["nodes"])


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study YAML file.

    Raises
    ------
    ConfigError
        Unreadable or malformed file, or an invalid field (named).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("--study", "a readable study YAML file", f"{path} (not found)")
    return parse_study(load_yaml_file(path, "--study"), base_dir=path.parent,
                       default_name=path.stem)


def read_study_yaml(text: str, origin: str) -> Any:
    """Load study YAML with the scenarios' loader (safe, YAML 1.2 numbers); one-line errors."""
    return load_yaml_text(text, origin, "study")


def _check_keys(mapping: Any, allowed: set[str], field: str) -> dict:
    if not isinstance(mapping, dict):
        raise ConfigError(field, "a mapping", mapping)
    unknown = sorted(set(map(str, mapping)) - allowed)
    if unknown:
        raise UnknownKeyError(f"{field}.{unknown[0]}" if field != "study" else unknown[0],
                              unknown[0], allowed)
    return mapping


def _integer(value: Any, field: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(field, f"an integer from {lo} to {hi}", value)
    return value


def _overrides(mapping: Any, field: str) -> tuple[tuple[FieldPath, Any], ...]:
    if mapping is None:
        return ()
    if not isinstance(mapping, dict):
        raise ConfigError(field, "a mapping of scenario field paths to values", mapping)
    out = []
    for key, value in mapping.items():
        path = parse_path(key, f"{field}.{key}")
        out.append((path, value))
    return tuple(out)


def _absolute_files(raw: Any, base_dir: Path | None) -> Any:
    """Make every relative ``file:`` value absolute (so a concrete scenario runs anywhere)."""
    if isinstance(raw, dict):
        out = {}
        for key, value in raw.items():
            if key == "file" and isinstance(value, str) and base_dir is not None \
                    and not Path(value).is_absolute():
                out[key] = str((base_dir / value).resolve())
            else:
                out[key] = _absolute_files(value, base_dir)
        return out
    if isinstance(raw, list):
        return [_absolute_files(v, base_dir) for v in raw]
    return raw


def _load_base(value: Any, base_dir: Path | None) -> Scenario:
    if isinstance(value, dict):
        try:
            return parse_scenario(value, base_dir=base_dir)
        except ConfigError as exc:
            raise ConfigError(f"base.{exc.field}", exc.expected, exc.actual) from None
    if not isinstance(value, str):
        raise ConfigError("base", "a built-in scenario (" + ", ".join(BUILTIN_SCENARIOS)
                          + "), a scenario file or an inline scenario mapping", value)
    target = value
    if value not in BUILTIN_SCENARIOS and base_dir is not None and not Path(value).is_absolute():
        target = str(base_dir / value)
    try:
        return load_scenario(target)
    except ConfigError as exc:
        if exc.field == "scenario":
            raise ConfigError("base", exc.expected, exc.actual) from None
        raise ConfigError(f"base ({value}): {exc.field}", exc.expected, exc.actual) from None


def parse_study(raw: Any, base_dir: Path | None = None, default_name: str = "study") -> StudySpec:
    """Validate a study mapping (as read from YAML).

    Parameters
    ----------
    raw : Any
        The loaded YAML.
    base_dir : Path, optional
        Folder of the study file: ``base:`` file paths are relative to it.
    default_name : str
        Name when the file has none (the file's stem).

    Raises
    ------
    ConfigError
        Naming the first invalid field.
    """
    try:
        check_document(raw)
    except ConfigError as exc:
        raise ConfigError("study" if exc.field == "scenario" else exc.field, exc.expected,
                          exc.actual) from None
    raw = _check_keys(raw, _TOP_KEYS, "study")
    if "base" not in raw:
        raise ConfigError("base", "a base scenario (required field)", None)
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ConfigError("name", "a name of letters, digits, '_', '.', '+' or '-' (at most 80)",
                          name)
    description = raw.get("description", "")
    if not isinstance(description, str) or len(description) > 10_000:
        raise ConfigError("description", "text of at most 10000 characters", description)
    seed = _integer(raw.get("seed", 0), "seed", 0, 2**63 - 1)

    base_scenario = _load_base(raw["base"], base_dir)
    scenario_dir = Path(base_scenario.base_dir) if base_scenario.base_dir else base_dir
    base = _absolute_files(copy.deepcopy(base_scenario.source), scenario_dir)
    fixed = _overrides(raw.get("set"), "set")
    base = apply_overrides(base, list(fixed))

    variants_raw = raw.get("variants", {"base": {}})
    if not isinstance(variants_raw, dict) or not 1 <= len(variants_raw) <= MAX_VARIANTS:
        raise ConfigError("variants", f"a mapping of 1 to {MAX_VARIANTS} variant names to "
                          "scenario overrides", variants_raw)
    variants = []
    for vname, overrides in variants_raw.items():
        if not isinstance(vname, str) or not VARIANT_NAME_RE.fullmatch(vname):
            raise ConfigError("variants", "variant names of letters, digits, '_', '.', '+' or "
                              "'-' (at most 40)", vname)
        variants.append(Variant(vname, _overrides(overrides or {}, f"variants.{vname}")))

    vary_raw = raw.get("vary", {})
    if not isinstance(vary_raw, dict) or len(vary_raw) > MAX_VARY:
        raise ConfigError("vary", f"a mapping of at most {MAX_VARY} scenario field paths to grids "
                          "or distributions", vary_raw)
    variations = []
    coefficient_nodes = set()
    for key, value in vary_raw.items():
        path = parse_path(key, f"vary.{key}")
        spec = parse_variation(value, f"vary.{key}", per_node=path.expands)
        if path.is_node_count:
            values = spec.values if isinstance(spec, Grid) else (
                spec.params if spec.kind == "choice" else
                spec.params if spec.kind == "integer" else None)
            if values is None or any(isinstance(v, bool) or not isinstance(v, int) or
                                     not 1 <= v <= 64 for v in values):
                raise ConfigError(f"vary.{key}", "node counts: a grid, a choice or an integer "
                                  "distribution of integers from 1 to 64", value)
        if path.is_coefficient:
            coefficient_nodes.add(path.node_index)
        variations.append(Variation(path, spec))
    # the node count first, the rest in file order
    variations.sort(key=lambda v: not v.path.is_node_count)

    require = _check_keys(raw.get("require", {}), _REQUIRE_KEYS, "require")
    min_active = _integer(require.get("min_active_nodes", 0), "require.min_active_nodes", 0, 64)
    max_tries = _integer(require.get("max_tries", 1000), "require.max_tries", 1, 1_000_000)
    if min_active or coefficient_nodes:
        for i, node in enumerate(base["nodes"]):
            field = f"base: nodes[{i}].impedance"
            node["_coefficients"] = impedance_coefficients(node.get("impedance"), field)

    report = _check_keys(raw.get("report", {}), _REPORT_KEYS, "report")
    metrics = report.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) and 0 < len(m) <= 100
                                                for m in metrics) or len(metrics) > 32:
        raise ConfigError("report.metrics", "a list of at most 32 result column names", metrics)

    names = [v.name for v in variants]
    paired_raw = report.get("paired", [])
    if not isinstance(paired_raw, list) or len(paired_raw) > 64:
        raise ConfigError("report.paired", "a list of at most 64 pairs [A, B] of variant names",
                          paired_raw)
    paired = []
    for i, pair in enumerate(paired_raw):
        if (not isinstance(pair, list) or len(pair) != 2 or pair[0] == pair[1]
                or any(p not in names for p in pair)):
            raise ConfigError(f"report.paired[{i}]", "a pair [A, B] of two different variants "
                              "(" + ", ".join(names) + ")", pair)
        paired.append((pair[0], pair[1]))
    perturb = parse_perturb(raw.get("perturb"))

    has_random = any(not v.is_grid for v in variations)
    runs = _integer(raw.get("runs", 1), "runs", 1, MAX_RUNS)
    if "runs" in raw and runs > 1 and not has_random:
        raise ConfigError("runs", "1 (nothing in vary: is random, every run would be the same)",
                          runs)
    spec = StudySpec(name=name, runs=runs, seed=seed, base=base, variants=tuple(variants),
                     variations=tuple(variations), min_active_nodes=min_active,
                     max_tries=max_tries, metrics=tuple(metrics),
                     source=copy.deepcopy(raw), perturb=perturb, paired=tuple(paired))
    if spec.grid_points > MAX_ROWS or \
            spec.total_runs * len(variants) * (spec.repeats + 1) > MAX_ROWS:
        raise ConfigError("runs", f"at most {MAX_ROWS} result rows (runs x grid points x "
                          "variants x (perturb.repeats + 1))",
                          f"{spec.total_runs} x {len(variants)} x {spec.repeats + 1}")
    if min_active > spec.max_nodes:
        raise ConfigError("require.min_active_nodes", f"at most the largest node count "
                          f"{spec.max_nodes}", min_active)
    return spec


def parse_perturb(value: Any, field: str = "perturb") -> Perturbation | None:
    """Validate a ``perturb:`` mapping (None when absent).

    Raises
    ------
    ConfigError
        Naming the invalid field.
    """
    if value is None:
        return None
    value = _check_keys(value, _PERTURB_KEYS, field)
    repeats = _integer(value.get("repeats", 0), f"{field}.repeats", 0, MAX_REPEATS)
    relative = value.get("relative", DEFAULT_PERTURB_RELATIVE)
    if isinstance(relative, bool) or not isinstance(relative, (int, float)) \
            or not 0 < relative <= 0.1:
        raise ConfigError(f"{field}.relative", "a number in (0, 0.1] (1e-12: round-off size)",
                          relative)
    texts = value.get("paths", list(DEFAULT_PERTURB_PATHS))
    if not isinstance(texts, list) or not 1 <= len(texts) <= 16:
        raise ConfigError(f"{field}.paths", "a list of 1 to 16 scenario field paths", texts)
    paths = []
    for i, text in enumerate(texts):
        path = parse_path(text, f"{field}.paths[{i}]")
        if path.is_node_count or path.is_coefficient:
            raise ConfigError(f"{field}.paths[{i}]", "a path to a number or a list of numbers "
                              "(not the node count or an impedance coefficient)", text)
        paths.append(path)
    return Perturbation(repeats, float(relative), tuple(paths))


def with_runs(spec: StudySpec, runs: int, field: str = "--runs") -> StudySpec:
    """The study with another number of random draws per grid point (same seed, same draws).

    Raises
    ------
    ConfigError
        When nothing is random (``runs`` must then be 1) or the rows would exceed the limit.
    """
    if runs > 1 and all(v.is_grid for v in spec.variations):
        raise ConfigError(field, "1 (nothing in vary: is random)", runs)
    source = dict(spec.source, runs=runs)
    changed = replace(spec, runs=runs, source=source)
    if changed.total_runs * len(spec.variants) * (spec.repeats + 1) > MAX_ROWS:
        raise ConfigError(field, f"at most {MAX_ROWS} result rows (runs x grid points x "
                          "variants)", runs)
    return changed
