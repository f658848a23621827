"""Operator inputs: the force the operator applies to the hub, as a function of the step."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["OperatorInput", "ImpulseInput", "SineSumInput", "TraceInput", "input_from_config",
           "read_trace_csv", "MAX_FORCE"]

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


def input_from_config(cfg: dict, base_dir: Path | None = None) -> OperatorInput:
    """Build the operator input from a scenario's ``input`` mapping."""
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
        if not isinstance(path, str):
            raise ConfigError("input.file", "a CSV path of 'time,force' rows", path)
        full = Path(path) if base_dir is None or Path(path).is_absolute() else base_dir / path
        times, values = read_trace_csv(full, path, "input.file", "time,force")
        return TraceInput(times, values)
    raise ConfigError("input.type", "one of impulse, sine, trace", kind)


#: Largest trace file read (bytes); a recorded force trace is far smaller.
MAX_TRACE_BYTES = 64 << 20


def read_trace_csv(full: Path, shown: str, field: str,
                   columns: str) -> tuple[list[float], list[float]]:
    """Read ``time,value`` rows: ``#`` comment lines, a non-numeric first row is a header.

    Only numbers are read (``float`` of each cell); nothing in the file is
    interpreted otherwise. Errors (unreadable, not UTF-8, a bad row, no rows)
    raise :class:`ConfigError` naming ``field``.
    """
    expected = f"a readable UTF-8 CSV of '{columns}' numbers"
    try:
        size = full.stat().st_size
        if size > MAX_TRACE_BYTES:
            raise ConfigError(field, f"a CSV file of at most {MAX_TRACE_BYTES} bytes",
                              f"{shown} ({size} bytes)")
        text = full.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(field, expected, f"{shown} ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, ValueError):  # ValueError: e.g. a NUL in the path
        raise ConfigError(field, expected, f"{shown} (not UTF-8 text)") from None
    times: list[float] = []
    values: list[float] = []
    first = True
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = stripped.split(",")
        try:
            t, v = float(cells[0]), float(cells[1])
        except (ValueError, IndexError):
            if first and len(cells) >= 2:
                first = False
                continue  # a header row such as "time,force"
            raise ConfigError(field, f"rows of '{columns}' numbers",
                              f"line {lineno}: {stripped[:60]}") from None
        first = False
        times.append(t)
        values.append(v)
    if not times:
        raise ConfigError(field, f"at least one '{columns}' row", f"{shown} (no data rows)")
    return times, values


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
