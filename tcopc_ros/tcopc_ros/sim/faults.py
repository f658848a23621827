"""Injected network faults in the offline engines: the delay relay's models, seeded as it does.

A scenario's ``nodes[i].faults`` (:mod:`tcopc_ros.core.faults`) are applied offline
exactly as the network's delay relay applies them (``ros/delay_relay.py``): one
:class:`~tcopc_ros.core.faults.StreamFaults` per link ``i`` and direction ``d``
(0 forward, 1 backward), seeded with ``stream_rng(scenario.fault_seed, i, d)``, deciding
every sample's fate in send order from its send time and profile delay. Offline a
line carries one sample per step, sent at ``n·ΔT``: the same send times give the same
verdicts as the relay draws.

- The reference engine (:mod:`.simulator`) sends through a
  :class:`~tcopc_ros.core.delay.FaultyDelayLine` (the relay's per-sample
  :meth:`~tcopc_ros.core.faults.StreamFaults.apply`).
- The compiled engine (:mod:`.kernel`) turns the verdicts into release times before the
  loop (:func:`~tcopc_ros.core.faults.faulty_release`: lost = never, ``inf``), so the
  compiled loop is unchanged; lines without faults cost nothing extra.

Counts per line, in the engines' line order (every forward line, then every backward
line, as ``SimResult.stale_dropped``): ``lost_injected`` (the loss model, relay status
2) and ``silenced`` (a silence window, relay status 3) — the names of ``tcopc_analyze``'s
``faults.streams`` entries.
"""

from __future__ import annotations

import numpy as np

from ..core.delay import DelayLine, DelayProfile, FaultyDelayLine
from ..core.faults import (
    DIRECTIONS,
    LOST,
    SILENCED,
    StreamFaults,
    faulty_release,
    stream_rng,
)

__all__ = ["COUNT_KEYS", "stream_faults", "has_faults", "delay_line", "line_counts",
           "LineFaults", "fault_summary", "describe_faults"]

#: Per-line fault counts of a run (``SimResult.fault_counts``, ``RunStats.fault_counts``).
COUNT_KEYS = ("lost_injected", "silenced")


def has_faults(scenario) -> bool:
    """True if any link direction of ``scenario`` has a fault configured."""
    return any(cfg.active for spec in scenario.nodes for cfg in spec.faults.values())


def stream_faults(scenario, link: int, direction: int) -> StreamFaults | None:
    """A fresh fault stream of link ``link``, direction ``direction`` (0 forward, 1 backward),
    seeded as the relay seeds it; None when that direction has no fault."""
    cfg = scenario.nodes[link].faults.get(DIRECTIONS[direction])
    if cfg is None or not cfg.active:
        return None
    return StreamFaults(cfg, stream_rng(scenario.fault_seed, link, direction))


def delay_line(scenario, link: int, direction: int, profile: DelayProfile,
               initial: np.ndarray) -> DelayLine:
    """The reference engine's line: a :class:`FaultyDelayLine` when faults are configured."""
    faults = stream_faults(scenario, link, direction)
    if faults is None:
        return DelayLine(profile, initial)
    return FaultyDelayLine(profile, initial, faults)


def line_counts(lines) -> dict[str, list[int]]:
    """``{lost_injected, silenced}`` per line of the reference engine's delay lines."""
    return {"lost_injected": [int(getattr(line, "lost", 0)) for line in lines],
            "silenced": [int(getattr(line, "silenced", 0)) for line in lines]}


class LineFaults:
    """The compiled engine's faults: verdicts per line, release times with ``inf`` for lost.

    ``apply(k, send, delays, release)`` is called once per line ``k`` (forward lines
    ``0..M−1``, backward lines ``M..2M−1``) with its send times and profile delays;
    it returns the release times the schedule is built from, faults applied.
    """

    def __init__(self, scenario) -> None:
        m = len(scenario.nodes)
        self.streams = [stream_faults(scenario, k % m, k // m) for k in range(2 * m)]
        self.active = any(s is not None for s in self.streams)
        #: verdict per sample of each line (None: no faults on that line)
        self.status: list[np.ndarray | None] = [None] * (2 * m)

    def apply(self, k: int, send: np.ndarray, delays: np.ndarray,
              release: np.ndarray) -> np.ndarray:
        stream = self.streams[k]
        if stream is None:
            return release
        out, self.status[k] = faulty_release(stream, send, delays)
        return out

    def counts_until(self, steps: int) -> dict[str, list[int]]:
        """``{lost_injected, silenced}`` per line over the samples sent in the first
        ``steps`` steps (a run cut at divergence sent no more)."""
        out: dict[str, list[int]] = {"lost_injected": [], "silenced": []}
        for status in self.status:
            head = status[:steps] if status is not None else None
            out["lost_injected"].append(int(np.count_nonzero(head == LOST))
                                        if head is not None else 0)
            out["silenced"].append(int(np.count_nonzero(head == SILENCED))
                                   if head is not None else 0)
        return out


def fault_summary(sc, stale_lines, fault_counts) -> dict:
    """The summary's fault keys: ``samples_lost_injected`` and the ``fault_counts`` mapping
    (not ``faults``: ``tcopc_analyze``'s report has its own ``faults`` section).

    ``fault_counts``: ``injected`` (any fault configured), ``seed``, and per direction
    (``forward``, ``backward``) the per-node lists ``lost_injected``, ``silenced`` and
    ``stale`` (dropped by newest-wins). Unknown counts (None) are written as null.
    """
    m = len(sc.node_names)
    injected = getattr(sc, "faults_injected", None)
    if injected is None:
        injected = bool(getattr(sc, "nodes", None) is not None and has_faults(sc))
    counts = dict(fault_counts or {})
    counts["stale"] = list(stale_lines) if stale_lines is not None else None
    out: dict = {"injected": injected, "seed": getattr(sc, "fault_seed", None)}
    for d, direction in enumerate(DIRECTIONS):
        out[direction] = {key: ([int(x) for x in counts[key][d * m:(d + 1) * m]]
                                if counts.get(key) is not None else None)
                          for key in ("lost_injected", "silenced", "stale")}
    total = None
    if fault_counts is not None:
        total = int(sum(fault_counts["lost_injected"]) + sum(fault_counts["silenced"]))
    return {"samples_lost_injected": total, "fault_counts": out}


def describe_faults(summary: dict) -> str | None:
    """One line of a summary's injected-fault counts (None when no fault was injected), e.g.
    ``faults (seed 7): 1603 samples lost; node1 forward 588 lost, 702 stale; ...``."""
    faults = summary.get("fault_counts") or {}
    if not faults.get("injected"):
        return None
    parts = []
    for direction in DIRECTIONS:
        entry = faults.get(direction) or {}
        for i, name in enumerate(summary.get("nodes") or []):
            counts = [(entry.get(key) or [0] * (i + 1))[i] for key in
                      ("lost_injected", "silenced", "stale")]
            words = [f"{c} {w}" for c, w in zip(counts, ("lost", "silenced", "stale")) if c]
            if words:
                parts.append(f"{name} {direction} " + ", ".join(words))
    total = summary.get("samples_lost_injected")
    head = f"faults (seed {faults.get('seed')}): {total} samples lost or silenced"
    return "; ".join([head] + parts)
