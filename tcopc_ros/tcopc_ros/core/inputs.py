"""Operator inputs: the force the operator applies to the hub, as a function of the step."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["OperatorInput", "ImpulseInput", "SineSumInput", "TraceInput", "input_from_config"]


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

    def force(self, n: int, dt: float) -> float:
        return float(np.interp(n * dt, self.times, self.values, left=0.0, right=0.0))


def input_from_config(cfg: dict, base_dir: Path | None = None) -> OperatorInput:
    """Build the operator input from a scenario's ``input`` mapping."""
    if not isinstance(cfg, dict):
        raise ConfigError("input", "a mapping with 'type'", cfg)
    kind = cfg.get("type")
    if kind == "impulse":
        return ImpulseInput(_finite(cfg.get("magnitude", 1.0), "input.magnitude"),
                            _finite(cfg.get("time", 0.0), "input.time", lower=0.0))
    if kind == "sine":
        omegas = cfg.get("omegas", [math.pi, 0.5 * math.pi])
        if not isinstance(omegas, list) or not omegas:
            raise ConfigError("input.omegas", "a non-empty list of rad/s", omegas)
        return SineSumInput(_finite(cfg.get("gain", 20.0), "input.gain"),
                            tuple(_finite(w, f"input.omegas[{i}]") for i, w in enumerate(omegas)))
    if kind == "trace":
        path = cfg.get("file")
        if not isinstance(path, str):
            raise ConfigError("input.file", "a CSV path of 'time,force' rows", path)
        full = Path(path) if base_dir is None or Path(path).is_absolute() else base_dir / path
        try:
            data = np.loadtxt(full, delimiter=",", ndmin=2, comments="#")
        except (OSError, ValueError) as exc:
            raise ConfigError("input.file", "a readable CSV of 'time,force' numbers",
                              f"{path} ({exc})") from None
        if data.shape[1] < 2:
            raise ConfigError("input.file", "two columns 'time,force'",
                              f"{data.shape[1]} column(s)")
        return TraceInput(data[:, 0], data[:, 1])
    raise ConfigError("input.type", "one of impulse, sine, trace", kind)


def _finite(value, field: str, lower: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < lower:
        bound = f" >= {lower:g}" if lower > -math.inf else ""
        raise ConfigError(field, "a finite number" + bound,
                          value)
    return float(value)
