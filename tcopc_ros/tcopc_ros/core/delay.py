"""Delay profiles and the delay line that releases samples by time.

A profile gives the one-way delay (s) of a sample *sent* at time t. The
paper's profile is a round-trip delay ``a(0.25 sin(ωt)) + a`` split between
the forward (hub→node) and backward (node→hub) directions.

Ordering policy (both the simulator and the ROS relay): every sample is
released at ``t_send + delay(t_send)``. The receiver holds the newest sample
(by send time) released so far; a sample released after a newer one has
already been released is *stale* and is dropped and counted, never applied.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .faults import LOST, SILENCED
from .traces import TraceFiles

__all__ = ["DelayProfile", "ConstantDelay", "SinusoidDelay", "TraceDelay", "DelayLine",
           "FaultyDelayLine", "delay_profile_from_config"]


class DelayProfile:
    """One-way delay as a function of the send time."""

    def delay(self, t: float) -> float:  # pragma: no cover - interface
        """Delay in s of a sample sent at ``t`` s."""
        raise NotImplementedError

    def delays(self, t: np.ndarray) -> np.ndarray:
        """Vectorized :meth:`delay`."""
        return np.array([self.delay(float(x)) for x in np.asarray(t, dtype=float)])


@dataclass(frozen=True)
class ConstantDelay(DelayProfile):
    """A fixed delay ``value`` in s."""

    value: float

    def delay(self, t: float) -> float:
        return self.value

    def delays(self, t: np.ndarray) -> np.ndarray:
        return np.full(np.shape(t), self.value, dtype=float)


@dataclass(frozen=True)
class SinusoidDelay(DelayProfile):
    """``share · (a·(amplitude·sin(ω t)) + a)``: the paper's round trip, one direction's share.

    Attributes
    ----------
    a : float
        Mean round-trip delay, s.
    amplitude : float
        Relative amplitude (the paper: 0.25).
    omega : float
        Angular frequency, rad/s (the paper: 20).
    share : float
        Fraction of the round trip in this direction (0.5 for a 50/50 split).
    """

    a: float
    amplitude: float = 0.25
    omega: float = 20.0
    share: float = 0.5

    def delay(self, t: float) -> float:
        return self.share * (self.a * self.amplitude * math.sin(self.omega * t) + self.a)

    def delays(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return self.delays_from_sine(np.sin(self.omega * t))

    def delays_from_sine(self, sine: np.ndarray) -> np.ndarray:
        """:meth:`delays` from ``sin(ω t)`` already computed (links that share ω share it)."""
        return self.share * (self.a * self.amplitude * sine + self.a)


class TraceDelay(DelayProfile):
    """A recorded delay trace: piecewise-linear in send time, held past the ends.

    Parameters
    ----------
    times, values : array_like
        Strictly increasing send times (s) and delays (s, >= 0).
    """

    def __init__(self, times, values, share: float = 1.0) -> None:
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float) * share
        if self.times.ndim != 1 or self.times.size < 1 or self.times.shape != self.values.shape:
            raise ConfigError("delay.trace", "matching columns of time and delay", self.times.size)
        if not np.all(np.isfinite(self.times)) or np.any(np.diff(self.times) <= 0):
            raise ConfigError("delay.trace", "finite, strictly increasing times",
                              "non-finite or non-increasing times")
        if not (np.all(np.isfinite(self.values)) and np.all(self.values >= 0)):
            raise ConfigError("delay.trace", "finite delays >= 0 s",
                              "a negative or non-finite delay")

    @classmethod
    def from_csv(cls, path: str | Path, share: float = 1.0, field: str = "delay.file",
                 files: TraceFiles | None = None) -> TraceDelay:
        """Read a CSV of ``time,delay`` rows (s), see :func:`.traces.parse_trace_text`.

        ``files`` (default: the file system) is where ``path`` is looked up.
        """
        files = files if files is not None else TraceFiles()
        name = str(path)
        times, values = files.read(name, field, "time,delay")
        try:
            return cls(times, values, share)
        except ConfigError as exc:
            raise ConfigError(field, f"{exc.expected} in {name}", exc.actual) from None

    def delay(self, t: float) -> float:
        return float(np.interp(t, self.times, self.values))

    def delays(self, t: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t, dtype=float), self.times, self.values)


def delay_profile_from_config(cfg: dict, direction: str, field: str,
                              base_dir: Path | None = None,
                              files: TraceFiles | None = None) -> DelayProfile:
    """Build one direction's profile from a scenario's ``delay`` mapping.

    ``cfg`` has ``type`` (``constant``, ``sinusoid`` or ``trace``) and its
    parameters; ``split`` is the forward share of the round trip (default 0.5).
    ``direction`` is ``"forward"`` or ``"backward"``. A trace ``file`` is looked up in
    ``files`` (embedded contents, then disk), by default on disk relative to ``base_dir``.
    """
    if not isinstance(cfg, dict):
        raise ConfigError(field, "a mapping with 'type'", cfg)
    kind = cfg.get("type")
    split = _number(cfg.get("split", 0.5), f"{field}.split", 0.0, 1.0)
    share = split if direction == "forward" else 1.0 - split
    if kind == "constant":
        round_trip = _number(cfg.get("round_trip", None), f"{field}.round_trip", 0.0, 60.0)
        return ConstantDelay(share * round_trip)
    if kind == "sinusoid":
        a = _number(cfg.get("a", None), f"{field}.a", 0.0, 60.0)
        amplitude = _number(cfg.get("amplitude", 0.25), f"{field}.amplitude", 0.0, 1.0)
        omega = _number(cfg.get("omega", 20.0), f"{field}.omega", 0.0, 1e6)
        return SinusoidDelay(a, amplitude, omega, share)
    if kind == "trace":
        path = cfg.get("file")
        if not isinstance(path, str) or not path:
            raise ConfigError(f"{field}.file", "a CSV path of 'time,round-trip delay' rows", path)
        files = files if files is not None else TraceFiles(base_dir)
        return TraceDelay.from_csv(path, share, f"{field}.file", files)
    raise ConfigError(f"{field}.type", "one of constant, sinusoid, trace", kind)


def _number(value, field: str, lower: float, upper: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not lower <= value <= upper:
        raise ConfigError(field, f"a number in [{lower:g}, {upper:g}]", value)
    return float(value)


class DelayLine:
    """Samples in, samples out after a time-varying delay, newest-wins at the receiver.

    Parameters
    ----------
    profile : DelayProfile
        One-way delay of each sample as a function of its send time.
    initial : ndarray
        Value held by the receiver before the first sample arrives (zeros).
    """

    def __init__(self, profile: DelayProfile, initial: np.ndarray) -> None:
        self.profile = profile
        self._sorted_keys: list[tuple[float, float, int]] = []
        self._items: dict[tuple[float, float, int], tuple[float, np.ndarray]] = {}
        self._sequence = 0
        self.held = np.array(initial, dtype=float)
        self.held_send_time = -math.inf
        self.stale_dropped = 0
        self.released = 0

    def send(self, t_send: float, value: np.ndarray) -> float:
        """Queue ``value`` sent at ``t_send`` s; return its release time in s."""
        release = t_send + self.profile.delay(t_send)
        self._queue(t_send, release, value)
        return release

    def _queue(self, t_send: float, release: float, value: np.ndarray) -> None:
        # The sequence number keeps samples with equal send times apart (and in order).
        self._sequence += 1
        key = (release, t_send, self._sequence)
        bisect.insort(self._sorted_keys, key)
        self._items[key] = (t_send, np.array(value, dtype=float))

    def receive(self, t_now: float) -> np.ndarray:
        """Release everything due by ``t_now`` and return the held value (a copy)."""
        eps = 1e-9
        while self._sorted_keys and self._sorted_keys[0][0] <= t_now + eps:
            key = self._sorted_keys.pop(0)
            t_send, value = self._items.pop(key)
            if t_send >= self.held_send_time:
                self.held = value
                self.held_send_time = t_send
                self.released += 1
            else:
                self.stale_dropped += 1
        return self.held.copy()

    @property
    def in_flight(self) -> int:
        """Number of samples sent but not yet released."""
        return len(self._sorted_keys)


class FaultyDelayLine(DelayLine):
    """A :class:`DelayLine` whose samples meet injected faults (:mod:`.faults`).

    Each sent sample gets the verdict of ``faults`` (a
    :class:`~tcopc_ros.core.faults.StreamFaults`, the delay relay's own model and
    call, once per sample in send order): lost or silenced samples are never
    queued (counted in ``lost`` / ``silenced``); the others are released at
    ``t_send + (delay + extra)`` (jitter, spikes), where the receiver's
    newest-wins rule applies unchanged (a jittered sample overtaken by a newer one
    is stale).
    """

    def __init__(self, profile: DelayProfile, initial: np.ndarray, faults) -> None:
        super().__init__(profile, initial)
        self.faults = faults
        self.lost = 0
        self.silenced = 0

    def send(self, t_send: float, value: np.ndarray) -> float:
        """Queue ``value`` sent at ``t_send`` s unless a fault drops it; its release time
        in s (``inf``: never released)."""
        delay = self.profile.delay(t_send)
        verdict = self.faults.apply(t_send, delay)
        if verdict.status == LOST:
            self.lost += 1
            return math.inf
        if verdict.status == SILENCED:
            self.silenced += 1
            return math.inf
        release = t_send + (delay + verdict.extra)
        self._queue(t_send, release, value)
        return release
