"""Network fault models for one link direction: loss, jitter, delay spikes, silence.

Pure Python/numpy (no rclpy): the delay relay applies them to every sample it
receives, and the offline simulator can apply the same models. Time is passed
in explicitly (s since the run start, the relay's ``t_send``) and randomness
comes from a seeded :class:`numpy.random.Generator`, so a fault sequence is a
deterministic function of the configuration, the seed and the send times.

The models, applied to each sample in send order by :class:`StreamFaults`:

* **loss** — :class:`BernoulliLoss` (each sample lost independently with
  probability ``p``) or :class:`GilbertElliottLoss` (a two-state Markov chain:
  good → bad with ``p_gb``, bad → good with ``p_bg`` per sample; a sample is
  lost with ``loss_good`` / ``loss_bad`` in the state it finds the chain in).
* **jitter** — :class:`Jitter`: a random extra delay in ``[0, max]`` s, uniform
  or half-normal. A jittered sample can arrive after a newer one: the
  receiver's newest-wins policy (:class:`tcopc_ros.core.delay.DelayLine`, the
  relay) then drops it as *stale* and counts it.
* **spikes** — :class:`DelaySpike`: samples *sent* in ``[start, end)`` get
  ``extra`` s more delay (windows add up where they overlap).
* **silence** — :class:`SilenceWindow`: the link is down during
  ``[start, end)``: a sample that would be in transit at any time of the window
  (``t_send < end`` and ``t_arrival >= start``) is lost. Nothing arrives during
  the window; the first sample after it is one sent after ``end``.

Configuration (a scenario-style mapping per direction, see
:func:`stream_faults_from_config`, or the relay's flat parameters, see
:func:`stream_faults_from_params`)::

    forward:                     # hub -> node (velocity commands)
      loss: 0.1                  # Bernoulli p
    backward:                    # node -> hub (forces)
      loss: {model: gilbert_elliott, p_gb: 0.02, p_bg: 0.25, loss_good: 0.0, loss_bad: 1.0}
      jitter: {max: 0.02}        # uniform in [0, 0.02] s; {max: 0.05, std: 0.01}: half-normal
      spikes: [{start: 1.0, end: 1.3, extra: 2.0}]      # or [[1.0, 1.3, 2.0]]
      silence: [{start: 2.0, end: 3.0}]                 # or [[2.0, 3.0]]

Every invalid value raises :class:`~tcopc_ros.errors.ConfigError` naming the field.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, UnknownKeyError

__all__ = [
    "DIRECTIONS", "FORWARDED", "LOST", "SILENCED", "VERDICT_NAMES",
    "BernoulliLoss", "GilbertElliottLoss", "Jitter", "DelaySpike", "SilenceWindow",
    "FaultConfig", "StreamFaults", "Verdict", "stream_rng",
    "stream_faults_from_config", "link_faults_from_config", "stream_faults_from_params",
    "ge_stationary_loss", "ge_mean_burst", "PARAM_KEYS", "faulty_release",
]

#: Directions of a link: forward = hub → node (velocity), backward = node → hub (force).
DIRECTIONS = ("forward", "backward")

#: Verdicts of :meth:`StreamFaults.apply`.
FORWARDED = 0   # deliver (after the base delay plus ``extra`` s)
LOST = 1        # lost by the loss model (Bernoulli or Gilbert–Elliott)
SILENCED = 2    # lost because the link was down (a silence window)
VERDICT_NAMES = {FORWARDED: "forwarded", LOST: "lost", SILENCED: "silenced"}

_MAX_TIME = 1e7   # s: bounds for window times and delays (~115 days)


# ------------------------------------------------------------------ validation
def _num(value, field_: str, lower: float, upper: float, what: str = "a number") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)) or not lower <= float(value) <= upper:
        raise ConfigError(field_, f"{what} in [{lower:g}, {upper:g}]", value)
    return float(value)


def _prob(value, field_: str) -> float:
    return _num(value, field_, 0.0, 1.0, "a probability")


def _mapping(value, field_: str, allowed: Sequence[str]) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(field_, "a mapping with keys " + ", ".join(allowed), value)
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise UnknownKeyError(f"{field_}.{unknown[0]}", str(unknown[0]), allowed)
    return value


# ---------------------------------------------------------------------- models
@dataclass(frozen=True)
class BernoulliLoss:
    """Each sample is lost independently with probability ``p``.

    Attributes
    ----------
    p : float
        Loss probability per sample, in [0, 1].
    """

    p: float

    def __post_init__(self) -> None:
        _prob(self.p, "loss.p")

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of samples lost."""
        return self.p

    def new_state(self) -> list:
        """Mutable per-stream state (none for Bernoulli)."""
        return []

    def lost(self, rng: np.random.Generator, state: list) -> bool:  # noqa: ARG002
        """Draw the fate of the next sample; True if it is lost."""
        return bool(rng.random() < self.p)


@dataclass(frozen=True)
class GilbertElliottLoss:
    """Bursty loss: a two-state (good/bad) Markov chain advanced once per sample.

    For each sample the chain's current state decides the loss probability
    (``loss_good`` or ``loss_bad``); then the chain moves (good → bad with
    ``p_gb``, bad → good with ``p_bg``). The chain starts in the good state
    (``start_bad`` False). In the long run the chain is bad a fraction
    ``p_gb/(p_gb+p_bg)`` of the samples and a bad period lasts ``1/p_bg``
    samples on average (geometric).

    Attributes
    ----------
    p_gb, p_bg : float
        Transition probabilities per sample, in [0, 1]; ``p_gb + p_bg > 0``.
    loss_good, loss_bad : float
        Loss probability per sample in the good and the bad state, in [0, 1].
    start_bad : bool
        Start in the bad state.
    """

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    start_bad: bool = False

    def __post_init__(self) -> None:
        for name in ("p_gb", "p_bg", "loss_good", "loss_bad"):
            _prob(getattr(self, name), f"loss.{name}")
        if self.p_gb + self.p_bg <= 0.0:
            raise ConfigError("loss.p_bg", "p_gb + p_bg > 0 (else the chain never moves)",
                              self.p_bg)

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of samples lost (stationary distribution of the chain)."""
        return ge_stationary_loss(self.p_gb, self.p_bg, self.loss_good, self.loss_bad)

    def new_state(self) -> list:
        """Mutable per-stream state: ``[bad]``."""
        return [bool(self.start_bad)]

    def lost(self, rng: np.random.Generator, state: list) -> bool:
        """Draw the fate of the next sample (two draws: loss, then transition)."""
        bad = state[0]
        u_loss, u_move = rng.random(2)
        is_lost = bool(u_loss < (self.loss_bad if bad else self.loss_good))
        state[0] = (u_move >= self.p_bg) if bad else (u_move < self.p_gb)
        return is_lost


def ge_stationary_loss(p_gb: float, p_bg: float, loss_good: float = 0.0,
                       loss_bad: float = 1.0) -> float:
    """Long-run loss fraction of a Gilbert–Elliott chain (dimensionless)."""
    pi_bad = p_gb / (p_gb + p_bg)
    return (1.0 - pi_bad) * loss_good + pi_bad * loss_bad


def ge_mean_burst(p_bg: float) -> float:
    """Mean length of a bad period, samples (``1/p_bg``; with ``loss_bad = 1`` a loss burst)."""
    return math.inf if p_bg <= 0 else 1.0 / p_bg


@dataclass(frozen=True)
class Jitter:
    """Random extra delay per sample, in ``[0, max]`` s.

    Attributes
    ----------
    max : float
        Largest extra delay, s (> 0).
    std : float
        0: uniform in ``[0, max]``. > 0: half-normal ``|N(0, std²)|`` clipped to ``max``, s.
    """

    max: float
    std: float = 0.0

    def __post_init__(self) -> None:
        _num(self.max, "jitter.max", 0.0, _MAX_TIME)
        _num(self.std, "jitter.std", 0.0, _MAX_TIME)

    def draw(self, rng: np.random.Generator) -> float:
        """Extra delay of the next sample, s (exactly one draw from ``rng``)."""
        u = float(rng.random()) if self.std <= 0.0 else abs(float(rng.standard_normal()))
        return self.max * u if self.std <= 0.0 else min(self.max, self.std * u)


@dataclass(frozen=True)
class DelaySpike:
    """Samples sent in ``[start, end)`` s get ``extra`` s more delay."""

    start: float
    end: float
    extra: float

    def __post_init__(self) -> None:
        _window(self.start, self.end, "spikes")
        _num(self.extra, "spikes.extra", 0.0, _MAX_TIME)

    def applies(self, t_send: float) -> bool:
        return self.start <= t_send < self.end


@dataclass(frozen=True)
class SilenceWindow:
    """The link is down during ``[start, end)`` s: nothing sent or in transit gets through."""

    start: float
    end: float

    def __post_init__(self) -> None:
        _window(self.start, self.end, "silence")

    def drops(self, t_send: float, t_arrival: float) -> bool:
        """True if a sample sent at ``t_send`` and due at ``t_arrival`` (s) is in the window."""
        return t_send < self.end and t_arrival >= self.start


def _window(start, end, field_: str) -> None:
    _num(start, f"{field_}.start", -_MAX_TIME, _MAX_TIME)
    _num(end, f"{field_}.end", -_MAX_TIME, _MAX_TIME)
    if not end > start:
        raise ConfigError(f"{field_}.end", f"an end time > start ({start!r} s)", end)


@dataclass(frozen=True)
class FaultConfig:
    """All the faults of one link direction (everything off by default).

    Attributes
    ----------
    loss : BernoulliLoss or GilbertElliottLoss or None
    jitter : Jitter or None
    spikes : tuple of DelaySpike
    silence : tuple of SilenceWindow
    """

    loss: BernoulliLoss | GilbertElliottLoss | None = None
    jitter: Jitter | None = None
    spikes: tuple[DelaySpike, ...] = ()
    silence: tuple[SilenceWindow, ...] = ()

    @property
    def active(self) -> bool:
        """True if any fault is configured."""
        return bool(self.loss is not None or self.jitter is not None or self.spikes
                    or self.silence)

    def to_params(self) -> dict:
        """The relay's flat parameters (keys of :data:`PARAM_KEYS`) for this configuration.

        :func:`stream_faults_from_params` reads them back. A Gilbert–Elliott chain
        starting in the bad state cannot be expressed as relay parameters.
        """
        out: dict = {}
        if isinstance(self.loss, BernoulliLoss):
            out["loss"] = self.loss.p
        elif isinstance(self.loss, GilbertElliottLoss):
            if self.loss.start_bad:
                raise ConfigError("loss.start_bad", "false (the relay parameters start the "
                                  "chain in the good state)", True)
            out["ge"] = [self.loss.p_gb, self.loss.p_bg, self.loss.loss_good, self.loss.loss_bad]
        if self.jitter is not None:
            out["jitter"] = self.jitter.max
            out["jitter_std"] = self.jitter.std
        if self.spikes:
            out["spikes"] = [x for sp in self.spikes for x in (sp.start, sp.end, sp.extra)]
        if self.silence:
            out["silence"] = [x for w in self.silence for x in (w.start, w.end)]
        return out

    def to_dict(self) -> dict:
        """The mapping form (:func:`stream_faults_from_config` reads it back)."""
        out: dict = {}
        if isinstance(self.loss, BernoulliLoss):
            out["loss"] = {"model": "bernoulli", "p": self.loss.p}
        elif isinstance(self.loss, GilbertElliottLoss):
            out["loss"] = {"model": "gilbert_elliott", "p_gb": self.loss.p_gb,
                           "p_bg": self.loss.p_bg, "loss_good": self.loss.loss_good,
                           "loss_bad": self.loss.loss_bad}
        if self.jitter is not None:
            out["jitter"] = {"max": self.jitter.max, "std": self.jitter.std}
        if self.spikes:
            out["spikes"] = [{"start": s.start, "end": s.end, "extra": s.extra}
                             for s in self.spikes]
        if self.silence:
            out["silence"] = [{"start": s.start, "end": s.end} for s in self.silence]
        return out


@dataclass(frozen=True)
class Verdict:
    """What happens to one sample.

    Attributes
    ----------
    status : int
        :data:`FORWARDED`, :data:`LOST` or :data:`SILENCED`.
    extra : float
        Injected extra delay (jitter + spikes), s; the sample is due at
        ``t_send + base delay + extra``.
    """

    status: int
    extra: float


def stream_rng(seed: int, link_index: int, direction: int) -> np.random.Generator:
    """An independent, reproducible generator per (seed, link, direction).

    Parameters
    ----------
    seed : int
        Run seed (>= 0).
    link_index : int
        Index of the link in the run's node list.
    direction : int
        0 forward, 1 backward.
    """
    return np.random.default_rng([int(seed), int(link_index), int(direction)])


@dataclass
class StreamFaults:
    """Applies a :class:`FaultConfig` to the samples of one link direction, in send order.

    Parameters
    ----------
    config : FaultConfig
        The faults.
    rng : numpy.random.Generator
        Seeded source of randomness. Two independent child generators are
        spawned from it, one for the loss model and one for the jitter, so
        each model's draws do not depend on whether the other is configured;
        every sample consumes the same draws whatever its fate.

    Attributes
    ----------
    counts : dict
        Samples seen per verdict name (``forwarded``, ``lost``, ``silenced``).
    """

    config: FaultConfig
    rng: np.random.Generator
    counts: dict = field(default_factory=lambda: {name: 0 for name in VERDICT_NAMES.values()})

    def __post_init__(self) -> None:
        self._loss_rng, self._jitter_rng = self.rng.spawn(2)
        self._loss_state = self.config.loss.new_state() if self.config.loss is not None else []

    def apply(self, t_send: float, delay: float) -> Verdict:
        """Decide the fate of the sample sent at ``t_send`` s with base delay ``delay`` s.

        Call once per sample, in send order (the Gilbert–Elliott chain moves
        once per call).
        """
        cfg = self.config
        lost = cfg.loss.lost(self._loss_rng, self._loss_state) if cfg.loss is not None else False
        extra = cfg.jitter.draw(self._jitter_rng) if cfg.jitter is not None else 0.0
        for spike in cfg.spikes:
            if spike.applies(t_send):
                extra += spike.extra
        arrival = t_send + delay + extra
        if any(w.drops(t_send, arrival) for w in cfg.silence):
            status = SILENCED
        elif lost:
            status = LOST
        else:
            status = FORWARDED
        self.counts[VERDICT_NAMES[status]] += 1
        return Verdict(status, extra)

    def apply_many(self, t_send: Iterable[float], delays: Iterable[float]
                   ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`apply` over arrays: (status (int), extra delay (s)) per sample."""
        out = [self.apply(float(t), float(d)) for t, d in zip(t_send, delays)]
        return (np.array([v.status for v in out], dtype=np.int64),
                np.array([v.extra for v in out], dtype=float))

    def apply_array(self, t_send: np.ndarray, delays: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`apply` for a whole sequence of samples at once, vectorized.

        The same verdicts, extra delays and generator draws as calling :meth:`apply`
        once per sample in order (the relay's path) — a test holds the two equal to the
        bit — so calls of both kinds may be mixed. Returns ``(status (int64), extra (s))``.
        """
        t = np.ascontiguousarray(t_send, dtype=float)
        d = np.ascontiguousarray(delays, dtype=float)
        n = t.shape[0]
        cfg = self.config
        if cfg.loss is None:
            lost = np.zeros(n, dtype=bool)
        elif isinstance(cfg.loss, BernoulliLoss):
            lost = self._loss_rng.random(n) < cfg.loss.p
        else:
            lost = _ge_lost(cfg.loss, self._loss_rng.random(2 * n).reshape(n, 2),
                            self._loss_state)
        if cfg.jitter is None:
            extra = np.zeros(n)
        elif cfg.jitter.std <= 0.0:
            extra = cfg.jitter.max * self._jitter_rng.random(n)
        else:
            extra = np.minimum(cfg.jitter.max,
                               cfg.jitter.std * np.abs(self._jitter_rng.standard_normal(n)))
        for spike in cfg.spikes:
            extra = extra + np.where((spike.start <= t) & (t < spike.end), spike.extra, 0.0)
        arrival = t + d + extra
        silenced = np.zeros(n, dtype=bool)
        for w in cfg.silence:
            silenced |= (t < w.end) & (arrival >= w.start)
        status = np.where(silenced, SILENCED, np.where(lost, LOST, FORWARDED)).astype(np.int64)
        for code, name in VERDICT_NAMES.items():
            self.counts[name] += int(np.count_nonzero(status == code))
        return status, extra


def _ge_lost(model: GilbertElliottLoss, u: np.ndarray, state: list) -> np.ndarray:
    """:meth:`GilbertElliottLoss.lost` for ``u.shape[0]`` samples (``u[:, 0]`` the loss
    draws, ``u[:, 1]`` the transition draws); updates ``state`` to the chain's last state.

    The chain ``s[j+1] = (u_j >= p_bg) if s[j] else (u_j < p_gb)`` without a Python loop:
    where both branches agree the next state is known (a reset); elsewhere it either
    flips (``u_j < p_gb`` and ``u_j < p_bg``) or stays, so a state is the last reset's
    value (or the start) XOR the parity of the flips since.
    """
    n = u.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    go_bad = u[:, 1] < model.p_gb          # next state from good
    stay_bad = u[:, 1] >= model.p_bg       # next state from bad
    reset = go_bad == stay_bad
    flip = go_bad & ~stay_bad
    flips = np.concatenate(([0], np.cumsum(flip)))                 # flips before index k
    last = np.maximum.accumulate(np.where(reset, np.arange(n), -1))  # last reset <= j
    has = last >= 0
    at = np.where(has, last, 0)
    base = np.where(has, go_bad[at], bool(state[0]))
    since = np.where(has, flips[at], 0)
    bad = np.empty(n + 1, dtype=bool)
    bad[0] = bool(state[0])
    bad[1:] = base ^ (((flips[1:] - since) & 1) == 1)
    state[0] = bool(bad[n])
    return u[:, 0] < np.where(bad[:n], model.loss_bad, model.loss_good)


def faulty_release(faults: StreamFaults, t_send: np.ndarray, delays: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Release times of a line's samples under its faults, and their verdicts.

    ``t_send + (delay + extra)`` (s; the relay's ``t_send + target``), ``inf`` for a
    sample lost or silenced (never released); ``status`` as :meth:`StreamFaults.apply`.
    """
    status, extra = faults.apply_array(t_send, delays)
    release = np.asarray(t_send, dtype=float) + (np.asarray(delays, dtype=float) + extra)
    release[status != FORWARDED] = math.inf
    return release, status


# --------------------------------------------------------- config: mapping form
_STREAM_KEYS = ("loss", "jitter", "spikes", "silence")


def _loss_from_config(value, field_: str) -> BernoulliLoss | GilbertElliottLoss | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        return BernoulliLoss(_prob(value, field_))
    model = value.get("model", "bernoulli")
    if model == "bernoulli":
        _mapping(value, field_, ("model", "p"))
        return BernoulliLoss(_prob(value.get("p"), f"{field_}.p"))
    if model in ("gilbert_elliott", "ge"):
        _mapping(value, field_, ("model", "p_gb", "p_bg", "loss_good", "loss_bad", "start_bad"))
        vals = {k: _prob(value.get(k, d), f"{field_}.{k}")
                for k, d in (("p_gb", None), ("p_bg", None), ("loss_good", 0.0),
                             ("loss_bad", 1.0))}
        start_bad = value.get("start_bad", False)
        if not isinstance(start_bad, bool):
            raise ConfigError(f"{field_}.start_bad", "true or false", start_bad)
        try:
            return GilbertElliottLoss(**vals, start_bad=start_bad)
        except ConfigError as exc:
            raise ConfigError(f"{field_}.{exc.field.split('.')[-1]}", exc.expected,
                              exc.actual) from None
    raise ConfigError(f"{field_}.model", "bernoulli or gilbert_elliott", model)


def _jitter_from_config(value, field_: str) -> Jitter | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        return Jitter(_num(value, field_, 0.0, _MAX_TIME, "a jitter bound in s"))
    _mapping(value, field_, ("max", "std"))
    return Jitter(_num(value.get("max"), f"{field_}.max", 0.0, _MAX_TIME, "a jitter bound in s"),
                  _num(value.get("std", 0.0), f"{field_}.std", 0.0, _MAX_TIME, "a std in s"))


def _windows(value, field_: str, keys: tuple[str, ...], cls) -> tuple:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(field_, f"a list of {{{', '.join(keys)}}} windows", value)
    out = []
    for j, item in enumerate(value):
        where = f"{field_}[{j}]"
        if isinstance(item, dict):
            _mapping(item, where, keys)
            missing = [k for k in keys if k not in item]
            if missing:
                raise ConfigError(f"{where}.{missing[0]}", "a time in s", None)
            vals = [item[k] for k in keys]
        elif isinstance(item, (list, tuple)) and len(item) == len(keys):
            vals = list(item)
        else:
            raise ConfigError(where, f"[{', '.join(keys)}] or a mapping with those keys", item)
        nums = [_num(v, f"{where}.{k}", -_MAX_TIME, _MAX_TIME, "a time in s")
                for k, v in zip(keys, vals)]
        try:
            out.append(cls(*nums))
        except ConfigError as exc:
            raise ConfigError(f"{where}.{exc.field.split('.')[-1]}", exc.expected,
                              exc.actual) from None
    return tuple(out)


def stream_faults_from_config(cfg, field_: str = "faults") -> FaultConfig:
    """Build one direction's :class:`FaultConfig` from its mapping (None or {} = no faults).

    Parameters
    ----------
    cfg : dict or None
        Keys ``loss``, ``jitter``, ``spikes``, ``silence`` (see the module docstring).
    field_ : str
        Dotted name used in error messages, e.g. ``"nodes[1].faults.backward"``.
    """
    if cfg is None:
        return FaultConfig()
    _mapping(cfg, field_, _STREAM_KEYS)
    return FaultConfig(
        loss=_loss_from_config(cfg.get("loss"), f"{field_}.loss"),
        jitter=_jitter_from_config(cfg.get("jitter"), f"{field_}.jitter"),
        spikes=_windows(cfg.get("spikes"), f"{field_}.spikes", ("start", "end", "extra"),
                        DelaySpike),
        silence=_windows(cfg.get("silence"), f"{field_}.silence", ("start", "end"),
                         SilenceWindow),
    )


def link_faults_from_config(cfg, field_: str = "faults") -> dict[str, FaultConfig]:
    """Both directions of a link from a ``{forward: ..., backward: ...}`` mapping."""
    if cfg is None:
        return {d: FaultConfig() for d in DIRECTIONS}
    _mapping(cfg, field_, DIRECTIONS)
    return {d: stream_faults_from_config(cfg.get(d), f"{field_}.{d}") for d in DIRECTIONS}


# ----------------------------------------------------- config: flat parameters
#: The relay's flat parameters per link direction: name, default, description.
PARAM_KEYS = (
    ("loss", 0.0, "Bernoulli loss probability per sample (0: off)"),
    ("ge", [], "Gilbert-Elliott loss [p_gb, p_bg] or [p_gb, p_bg, loss_good, loss_bad] "
               "(per-sample probabilities; empty: off)"),
    ("jitter", 0.0, "Random extra delay bound, s (0: off)"),
    ("jitter_std", 0.0, "0: jitter uniform in [0, jitter]; > 0: half-normal |N(0, std^2)| "
                        "clipped to jitter, s"),
    ("spikes", [], "Delay spikes as flat triples [start, end, extra, ...], s: samples sent in "
                   "[start, end) get extra delay"),
    ("silence", [], "Silence windows as flat pairs [start, end, ...], s: the link is down"),
)


def stream_faults_from_params(values: dict, prefix: str) -> FaultConfig:
    """Build a :class:`FaultConfig` from the relay's flat parameter values.

    Parameters
    ----------
    values : dict
        ``{key: value}`` for the keys of :data:`PARAM_KEYS` (missing keys: default).
    prefix : str
        Parameter name prefix for error messages, e.g. ``"parameter fault.node1.backward"``.
    """
    defaults = {k: d for k, d, _ in PARAM_KEYS}
    unknown = [k for k in values if k not in defaults]
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}", "one of " + ", ".join(defaults), unknown[0])
    v = {**defaults, **values}
    loss_p = _prob(v["loss"], f"{prefix}.loss")
    ge = list(v["ge"] or [])
    loss: BernoulliLoss | GilbertElliottLoss | None = None
    if ge:
        if len(ge) not in (2, 4):
            raise ConfigError(f"{prefix}.ge", "[p_gb, p_bg] or [p_gb, p_bg, loss_good, loss_bad]",
                              ge)
        if loss_p > 0.0:
            raise ConfigError(f"{prefix}.ge", "either loss (Bernoulli) or ge (Gilbert-Elliott), "
                              "not both", ge)
        probs = [_prob(x, f"{prefix}.ge") for x in ge] + ([0.0, 1.0] if len(ge) == 2 else [])
        try:
            loss = GilbertElliottLoss(*probs)
        except ConfigError as exc:
            raise ConfigError(f"{prefix}.ge", exc.expected, ge) from None
    elif loss_p > 0.0:
        loss = BernoulliLoss(loss_p)
    j_max = _num(v["jitter"], f"{prefix}.jitter", 0.0, _MAX_TIME, "a jitter bound in s")
    j_std = _num(v["jitter_std"], f"{prefix}.jitter_std", 0.0, _MAX_TIME, "a std in s")
    jitter = Jitter(j_max, j_std) if j_max > 0.0 else None
    spikes = _flat_windows(v["spikes"], f"{prefix}.spikes", 3, DelaySpike,
                           "flat triples [start, end, extra, ...] in s")
    silence = _flat_windows(v["silence"], f"{prefix}.silence", 2, SilenceWindow,
                            "flat pairs [start, end, ...] in s")
    return FaultConfig(loss, jitter, spikes, silence)


def _flat_windows(values, field_: str, width: int, cls, expected: str) -> tuple:
    values = list(values or [])
    if len(values) % width:
        raise ConfigError(field_, expected, values)
    out = []
    for j in range(0, len(values), width):
        nums = [_num(x, field_, -_MAX_TIME, _MAX_TIME, "times in s") for x in values[j:j + width]]
        try:
            out.append(cls(*nums))
        except ConfigError as exc:
            raise ConfigError(field_, f"{expected} ({exc.expected})", values) from None
    return tuple(out)
