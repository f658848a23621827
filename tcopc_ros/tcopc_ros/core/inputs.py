"""Operator inputs: the force the operator applies to the hub, as a function of the step."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .traces import MAX_TRACE_BYTES, TraceFiles, read_trace_csv

__all__ = ["OperatorInput", "ImpulseInput", "SineSumInput", "TraceInput", "input_from_config",
           "read_trace_csv", "MAX_FORCE", "MAX_TRACE_BYTES"]

#: Largest operator force (N) or impulse (N*s) a scenario may ask for. Energies are
#: quadratic in the forces; far beyond this, float64 arithmetic overflows.
MAX_FORCE = 1e12


class OperatorInput:
    """Force on the hub at step ``n`` (time ``n·ΔT``)."""

    def force(self, n: int, dt: float) -> float:  # pragma: no cover - interface
        """Operator force in N during step ``n``."""
        raise NotImplementedError

    def forces(self, steps: int, dt: float) -> np.ndarray:
        """Forces for steps ``0 … steps-1`` (N)."""
        return np.array([self.force(n, dt) for n in range(steps)])


@dataclass(frozen=True)
class ImpulseInput(OperatorInput):
    """An impulse of ``magnitude`` N·s at ``time`` s: ``magnitude/ΔT`` for one step."""

    magnitude: float = 1.0
    time: float = 0.0

    def force(self, n: int, dt: float) -> float:
        return self.magnitude / dt if n == int(round(self.time / dt)) else 0.0

    def forces(self, steps: int, dt: float) -> np.ndarray:
        out = np.zeros(steps)
        k = int(round(self.time / dt))
        if 0 <= k < steps:
            out[k] = self.magnitude / dt
        return out


@dataclass(frozen=True)
class SineSumInput(OperatorInput):
    """``gain·Σ sin(ω_k t)``; the paper's ``20(sin πt + sin 0.5πt)`` by default."""

    gain: float = 20.0
    omegas: tuple[float, ...] = (math.pi, 0.5 * math.pi)

    def force(self, n: int, dt: float) -> float:
        t = n * dt
        return self.gain * sum(math.sin(w * t) for w in self.omegas)

    def forces(self, steps: int, dt: float) -> np.ndarray:
        t = np.arange(steps) * dt
        return self.gain * sum(np.sin(w * t) for w in self.omegas)


class TraceInput(OperatorInput):
    """A recorded force: CSV rows of ``time,force`` (s, N), linear interpolation."""

    def __init__(self, times, values) -> None:
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.size < 1 or not np.all(np.isfinite(self.times)) or np.any(
                np.diff(self.times) <= 0) or not np.all(np.isfinite(self.values)):
            raise ConfigError("input.file", "increasing times and finite forces", "invalid trace")
        if np.any(np.abs(self.values) > MAX_FORCE):
            raise ConfigError("input.file", f"forces of magnitude at most {MAX_FORCE:g} N",
                              f"{float(np.max(np.abs(self.values))):g}")

    def force(self, n: int, dt: float) -> float:
        return float(np.interp(n * dt, self.times, self.values, left=0.0, right=0.0))


def input_from_config(cfg: dict, base_dir: Path | None = None,
                      files: TraceFiles | None = None) -> OperatorInput:
    """Build the operator input from a scenario's ``input`` mapping.

    A trace ``file`` is looked up in ``files`` (embedded contents, then disk), by
    default on disk relative to ``base_dir``.
    """
    if not isinstance(cfg, dict):
        raise ConfigError("input", "a mapping with 'type'", cfg)
    kind = cfg.get("type")
    if kind == "impulse":
        return ImpulseInput(_finite(cfg.get("magnitude", 1.0), "input.magnitude",
                                    -MAX_FORCE, MAX_FORCE),
                            _finite(cfg.get("time", 0.0), "input.time", lower=0.0, upper=1e9))
    if kind == "sine":
        omegas = cfg.get("omegas", [math.pi, 0.5 * math.pi])
        if not isinstance(omegas, list) or not omegas or len(omegas) > 1000:
            raise ConfigError("input.omegas", "a list of 1 to 1000 angular frequencies, rad/s",
                              omegas)
        return SineSumInput(_finite(cfg.get("gain", 20.0), "input.gain", -MAX_FORCE, MAX_FORCE),
                            tuple(_finite(w, f"input.omegas[{i}]", -1e9, 1e9)
                                  for i, w in enumerate(omegas)))
    if kind == "trace":
        path = cfg.get("file")
        if not isinstance(path, str) or not path:
            raise ConfigError("input.file", "a CSV path of 'time,force' rows", path)
        files = files if files is not None else TraceFiles(base_dir)
        times, values = files.read(path, "input.file", "time,force")
        try:
            return TraceInput(times, values)
        except ConfigError as exc:
            raise ConfigError(exc.field, f"{exc.expected} in {path}", exc.actual) from None
    raise ConfigError("input.type", "one of impulse, sine, trace", kind)


def _finite(value, field: str, lower: float = -math.inf, upper: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not -1e300 <= value <= 1e300 or not lower <= value <= upper:
        if lower > -math.inf and upper < math.inf:
            bound = (f" >= 0 and <= {upper:g}" if lower == 0
                     else f" between {lower:g} and {upper:g}")
        else:
            bound = f" >= {lower:g}" if lower > -math.inf else ""
        raise ConfigError(field, "a finite number" + bound, value)
    return float(value)
