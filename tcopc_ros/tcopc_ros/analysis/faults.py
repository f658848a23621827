"""The faults of a recorded run: what was injected, what the links, the relay, the hub and the
recorder went through (the ``faults`` section of the report).

Sources (times in s since the run start, as everywhere in the analysis):

- **injected** — every ``relay/info`` message (one per relay start): the fault
  configuration of each link and direction and the seed;
- **streams** — ``relay/log`` status per link and direction: forwarded (1),
  stale (0, dropped by newest-wins), lost by the injected loss model (2),
  silenced by an injected silence window (3). The measured loss rate is
  ``lost / (rows − silenced)`` (the loss model draws for every sample, a
  silence window wins over it); bursts are runs of consecutive status-2
  samples in seq order (a silenced or delivered sample ends one). The
  injected extra delay is ``target_delay − profile.delay(t_send)`` with the
  relay's own delay profile (its ``relay/info``; else the scenario's);
- **outages** — ``hub/state`` ``fresh`` per link: every span of steps without
  a fresh sample, the longest always, and every one longer than
  :data:`OUTAGE_THRESHOLD` listed with its cause (relay restart, relay or
  node silent, silence window, injected loss, delayed samples, relay
  lateness: from the ``relay/log`` samples that were due at the hub in the
  span, see :func:`fault_report`).
  The span before a link's first fresh sample (the start-up round trip) is
  not an outage unless the link never delivered;
- **relay** — restarts: a restarted relay starts its ``seq`` at 0 again, so
  its rows repeat (link, direction, seq) pairs of the previous instance in
  later ``relay/log`` messages; and it publishes ``relay/info`` again (which
  alone shows a restart whose first rows the recording missed);
- **hub_timing** — ``hub/state`` ``wall_time`` against the hub's own time
  ``n·ΔT``: how late each tick ran; the hub's overrun and re-anchoring rule
  (``lag > ΔT``: overrun; ``lag > max_lag``: slip, the schedule is
  re-anchored) is replayed exactly, with ``max_lag`` from the run folder's
  ``params/hub.yaml`` (default 0.02 s);
- **bag** — a cut MCAP file read by the analysis, or a bag rebuilt by
  ``python -m tcopc_ros.wire.bag.recover`` (``metadata.yaml`` custom data
  ``tcopc_ros.recovered``; the damaged original kept as ``*.mcap.truncated``).

``detected`` lists one short line per detected fault and ``summary`` joins
them (the ``faults:`` part of ``tcopc_analyze``'s stdout line).
"""

from __future__ import annotations

import json
import math

import numpy as np
import yaml

from ..core.delay import DelayProfile, delay_profile_from_config
from ..core.faults import BernoulliLoss, GilbertElliottLoss, stream_faults_from_config
from ..errors import ConfigError
from ..wire import topics as T
from .recording import Recording
from .scenario_info import hub_params_file

__all__ = ["fault_report", "relay_instances", "fresh_gaps", "replay_schedule",
           "OUTAGE_THRESHOLD", "MAX_LAG_DEFAULT", "MAX_LISTED"]

#: An outage is a span without a fresh sample at the hub longer than this, s. 50 ms is
#: 50 hub periods at 1 kHz: beyond anything the links do without a fault (a few periods
#: of scheduling jitter), and below every injected fault the tests use (the shortest, a
#: 90 % Bernoulli loss, holds for up to ~0.1 s).
OUTAGE_THRESHOLD = 0.05
#: The hub's default ``max_lag`` (s): when its parameters are not next to the bag.
MAX_LAG_DEFAULT = 0.02
#: Outages listed per link (the longest are kept; ``count`` has them all).
MAX_LISTED = 50
#: Injected extra delays below this are zero (round-off of the profile's delay), s.
_DELAY_TOL = 1e-9

_DIRS = ((T.RELAY_FORWARD, "forward"), (T.RELAY_BACKWARD, "backward"))
_FORWARDED = T.RELAY_STATUS["forwarded"]
_STALE = T.RELAY_STATUS["stale"]
_LOST = T.RELAY_STATUS_FAULT["lost"]
_SILENCED = T.RELAY_STATUS_FAULT["silenced"]

_CAUSES = {
    "relay_restart": "the relay was down (killed and restarted)",
    "silence": "an injected silence window (relay/log status 3)",
    "injected_loss": "injected loss (relay/log status 2)",
    "delayed": "samples delayed and overtaken by newer ones (dropped as stale, status 0)",
    "relay_late": "the relay released the samples due in the span late (relay lateness)",
    "not_used": "samples were forwarded but the hub had no fresh one (late or rejected)",
    "node_silent": "no sample of the node reached the relay (node down or stalled)",
    "relay_silent": "the relay logged nothing (relay down?)",
    "unknown": "no relay/log in the recording",
}
_CAUSE_SHORT = {"relay_restart": "relay down", "silence": "silence window",
                "injected_loss": "injected loss", "delayed": "delayed samples stale",
                "relay_late": "relay released late", "not_used": "forwarded, not used",
                "node_silent": "node silent",
                "relay_silent": "relay silent", "unknown": "cause unknown"}


# --------------------------------------------------------------------------- helpers
def _f(x: float | None) -> float | None:
    """A JSON-friendly float (None for NaN/None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _stats(x: np.ndarray) -> dict:
    """``samples``, ``mean``, ``p50``, ``p99``, ``min``, ``max`` of ``x`` (None when empty)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"samples": 0, "mean": None, "p50": None, "p99": None, "min": None, "max": None}
    return {"samples": int(x.size), "mean": float(x.mean()),
            "p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "min": float(x.min()), "max": float(x.max())}


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the runs of True in ``mask``."""
    padded = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return edges[0::2], edges[1::2]


def _status_counts(status: np.ndarray) -> dict:
    """Rows per relay/log status: ``forwarded``, ``stale``, ``lost_injected``, ``silenced``."""
    return {"forwarded": int((status == _FORWARDED).sum()), "stale": int((status == _STALE).sum()),
            "lost_injected": int((status == _LOST).sum()),
            "silenced": int((status == _SILENCED).sum())}


def _event_time(rows: np.ndarray) -> np.ndarray:
    """When the relay logged each row: its release, or (dropped at receipt) its send time, s."""
    return np.where(np.isfinite(rows[:, 5]), rows[:, 5], rows[:, 3])


# ------------------------------------------------------------------------ injected
def _describe(cfg: dict) -> str:
    """One line for a stream's fault mapping (``FaultConfig.to_dict`` form)."""
    parts = []
    loss = cfg.get("loss")
    if isinstance(loss, dict):
        if loss.get("model") == "gilbert_elliott":
            parts.append(f"Gilbert-Elliott loss (p_gb {loss.get('p_gb'):g}, p_bg "
                         f"{loss.get('p_bg'):g}, loss_good {loss.get('loss_good', 0.0):g}, "
                         f"loss_bad {loss.get('loss_bad', 1.0):g})")
        else:
            parts.append(f"Bernoulli loss p = {loss.get('p'):g}")
    jitter = cfg.get("jitter")
    if isinstance(jitter, dict):
        std = float(jitter.get("std") or 0.0)
        parts.append(f"jitter <= {1e3 * float(jitter.get('max', 0.0)):g} ms "
                     + (f"(half-normal, std {1e3 * std:g} ms)" if std > 0 else "(uniform)"))
    for sp in cfg.get("spikes") or []:
        parts.append(f"delay spike +{sp['extra']:g} s for samples sent in "
                     f"[{sp['start']:g}, {sp['end']:g}) s")
    for w in cfg.get("silence") or []:
        parts.append(f"silence [{w['start']:g}, {w['end']:g}) s")
    return "; ".join(parts) or "none"


def _injected(rec: Recording) -> dict:
    """The ``injected`` part: every relay instance's faults and seed (from relay/info)."""
    t0_epoch = float(rec.info.get("t0_epoch") or 0.0)
    relays, seen = [], set()
    for t_rec, info in rec.relay_infos:
        key = json.dumps(info, sort_keys=True)
        if key in seen:            # the same latched message delivered twice
            continue
        seen.add(key)
        started = info.get("started_epoch")
        faults = info.get("faults") if isinstance(info.get("faults"), dict) else {}
        relays.append({
            "node": info.get("node"), "recorded_at": t_rec,
            "started_at": None if started is None else float(started) - t0_epoch,
            "fault_seed": info.get("fault_seed"), "faults": faults,
            "descriptions": {k: _describe(v) for k, v in faults.items()
                             if isinstance(v, dict)},
        })
    if not relays:
        return {"source": None, "relays": [], "none_injected": None, "faults": {},
                "fault_seed": None,
                "note": "no relay/info in the recording: what was injected is unknown "
                        "(the relay/log statuses below still show injected drops)"}
    last = relays[-1]
    return {"source": "relay/info", "relays": relays,
            "none_injected": all(not r["faults"] for r in relays),
            "faults": last["faults"], "fault_seed": last["fault_seed"],
            "note": "" if all(r["faults"] == last["faults"] for r in relays) else
                    "the relay instances were started with different faults; "
                    "'faults' is the last one's"}


def _relay_profiles(rec: Recording) -> tuple[dict[str, tuple[DelayProfile, DelayProfile]], str]:
    """Delay profiles the relay used (its relay/info), else the scenario's; and the source."""
    info = rec.relay_info or {}
    delay = info.get("delay") if isinstance(info.get("delay"), dict) else {}
    out: dict[str, tuple[DelayProfile, DelayProfile]] = {}
    for name in rec.names:
        cfg = delay.get(name)
        if not isinstance(cfg, dict):
            continue
        try:
            out[name] = (delay_profile_from_config(cfg, "forward", f"relay/info delay.{name}",
                                                   rec.scenario_dir),
                         delay_profile_from_config(cfg, "backward", f"relay/info delay.{name}",
                                                   rec.scenario_dir))
        except (ConfigError, OSError):
            continue
    if len(out) == rec.m:
        return out, "relay/info"
    if rec.profiles:
        return dict(rec.profiles), "scenario"
    return out, "relay/info" if out else ""


def _configured_loss(cfg: dict | None) -> dict | None:
    """Model, mean rate and expected mean burst (samples) of a stream's loss configuration."""
    if not isinstance(cfg, dict) or not cfg.get("loss"):
        return None
    try:
        loss = stream_faults_from_config(cfg).loss
    except ConfigError:
        return None
    if isinstance(loss, BernoulliLoss):
        return {"model": "bernoulli", "rate": loss.p,
                "burst_mean": 1.0 / (1.0 - loss.p) if loss.p < 1.0 else None}
    if isinstance(loss, GilbertElliottLoss):
        burst = 1.0 / loss.p_bg if (loss.loss_good == 0.0 and loss.loss_bad == 1.0
                                    and loss.p_bg > 0) else None
        return {"model": "gilbert_elliott", "rate": loss.mean_loss, "burst_mean": burst}
    return None


# ---------------------------------------------------------------------- relay instances
def relay_instances(rec: Recording) -> np.ndarray:
    """Relay instance (0, 1, ...) of each ``relay/log`` row (:attr:`Recording.relay`).

    A relay numbers the samples of each link and direction 0, 1, ...; a
    restarted one starts again at 0, so its rows repeat (link, direction, seq)
    pairs already seen, in later messages. The first message holding a
    repeated pair starts a new instance (all its rows and the later ones).
    """
    r = rec.relay
    inst = np.zeros(r.shape[0], dtype=np.int64)
    if r.size == 0:
        return inst
    batch = rec.relay_batch if rec.relay_batch.size == r.shape[0] else \
        np.zeros(r.shape[0], dtype=np.int64)
    key = (r[:, 0].astype(np.int64) * 2 + r[:, 1].astype(np.int64)) * (1 << 40) + \
        r[:, 2].astype(np.int64)
    start = int(batch.min())
    for _ in range(int(batch.max()) + 1):
        sel = np.flatnonzero(batch >= start)
        order = sel[np.argsort(batch[sel], kind="stable")]
        _u, first = np.unique(key[order], return_index=True)
        repeated = np.ones(order.size, dtype=bool)
        repeated[first] = False
        if not repeated.any():
            break
        start = int(batch[order[repeated]].min())
        inst[batch >= start] += 1
    return inst


def _restarts(rec: Recording, inst: np.ndarray, injected: dict) -> list[dict]:
    """Relay restarts: when ``relay/log`` went silent and came back, per restart.

    From the seq instances (:func:`relay_instances`) when ``relay/log`` shows them;
    else from the ``relay/info`` of each later relay instance: the ``relay/log``
    silence around its start (a recording can miss a restarted relay's first rows,
    and then the seq numbers of the two instances need not overlap).
    """
    r = rec.relay
    ev = _event_time(r) if r.size else np.zeros(0)
    fwd = r[:, 6] == _FORWARDED if r.size else np.zeros(0, dtype=bool)
    relays = injected["relays"]
    n_log = int(inst.max()) + 1 if inst.size else 0
    out = []
    if n_log > 1:
        for j in range(1, n_log):
            before, after = ev[inst == j - 1], ev[inst == j]
            fwd_after = r[(inst == j) & fwd, 5]
            out.append({"instance": j, "detected_by": "relay/log seq",
                        "last_event_before": float(np.nanmax(before)) if before.size else None,
                        "first_event_after": float(np.nanmin(after)) if after.size else None,
                        "first_forward_after": float(fwd_after.min()) if fwd_after.size
                        else None,
                        "relay_started_at": (relays[j]["started_at"]
                                             if len(relays) == n_log else None)})
        return out
    for j in range(1, len(relays)):
        start = relays[j]["started_at"]
        if start is None:
            start = relays[j]["recorded_at"]
        before, after = ev[ev < start], ev[ev >= start]
        fwd_after = r[fwd & (r[:, 5] >= start), 5] if r.size else np.zeros(0)
        out.append({"instance": j, "detected_by": "relay/info",
                    "last_event_before": float(before.max()) if before.size else None,
                    "first_event_after": float(after.min()) if after.size else None,
                    "first_forward_after": float(fwd_after.min()) if fwd_after.size else None,
                    "relay_started_at": start})
    return out


def _relay_section(rec: Recording, inst: np.ndarray, restarts: list[dict],
                   all_outages: list[dict], injected: dict) -> dict:
    """The ``relay`` part: instances, restarts and the hub's outage around each."""
    n_log = int(inst.max()) + 1 if inst.size else 0
    n_info = len(injected["relays"])
    restart_list = []
    for rs in restarts:
        last, first, first_fwd = (rs["last_event_before"], rs["first_event_after"],
                                  rs["first_forward_after"])
        entry = {k: v for k, v in rs.items() if k != "detected_by"}
        entry["log_gap"] = None if last is None or first is None else first - last
        entry["hub_outage"] = None
        # the longest span with no fresh sample on any link around the restart
        lo = last if last is not None else -math.inf
        hi = first_fwd if first_fwd is not None else math.inf
        near = [o for o in all_outages if o["end_wall"] >= lo and o["start_wall"] <= hi]
        if near:
            o = max(near, key=lambda o: o["duration"])
            entry["hub_outage"] = {k: o[k] for k in ("steps", "duration", "start_time",
                                                     "start_wall", "end_wall",
                                                     "wall_duration", "resumed")}
        restart_list.append(entry)
    detected_by = []
    if n_log > 1:
        detected_by.append("relay/log seq")
    if n_info > 1:
        detected_by.append("relay/info")
    return {"instances": max(n_log, n_info, 1 if rec.relay.size or n_info else 0),
            "restarts": max(n_log, n_info, 1) - 1, "detected_by": detected_by,
            "relay_info_messages": n_info, "relay_log_instances": n_log,
            "restart_list": restart_list}


# --------------------------------------------------------------------------- streams
def _stream_entry(rec: Recording, rows: np.ndarray, inst: np.ndarray, cfg: dict | None,
                  profile: DelayProfile | None, profile_source: str) -> dict:
    """One ``streams.<link>.<direction>`` entry from its relay/log rows (any instance)."""
    status = rows[:, 6] if rows.size else np.zeros(0)
    n = int(status.size)
    counts = _status_counts(status)
    entry: dict = {"rows": n, **counts,
                   "fractions": {k: (v / n if n else None) for k, v in counts.items()},
                   "injected": _describe(cfg) if isinstance(cfg, dict) and cfg else "none"}
    # loss: measured over the samples the loss model decided (silence wins over it)
    eligible = n - counts["silenced"]
    bursts = []
    for j in np.unique(inst) if n else []:
        s = rows[inst == j]
        s = s[np.argsort(s[:, 2], kind="stable")]
        a, b = _runs(s[:, 6] == _LOST)
        bursts.extend((b - a).tolist())
    conf = _configured_loss(cfg)
    measured = counts["lost_injected"] / eligible if eligible else None
    loss = {"configured_model": conf["model"] if conf else None,
            "configured_rate": conf["rate"] if conf else None,
            "samples": eligible, "measured_rate": measured,
            "std_error": None, "bursts": len(bursts),
            "burst_mean": float(np.mean(bursts)) if bursts else None,
            "burst_max": int(max(bursts)) if bursts else None,
            "expected_burst_mean": conf["burst_mean"] if conf else None}
    if conf and conf["model"] == "bernoulli" and eligible:
        p = conf["rate"]
        loss["std_error"] = math.sqrt(p * (1.0 - p) / eligible)
    entry["loss"] = loss
    # injected extra delay: target_delay - the relay's profile delay at t_send
    if profile is None:
        entry["extra_delay"] = None
        entry["extra_delay_note"] = "no delay profile (relay/info or scenario): not computed"
    elif n:
        extra = rows[:, 4] - profile.delays(rows[:, 3])
        extra = np.where(np.abs(extra) < _DELAY_TOL, 0.0, extra)
        delayed = extra > 0.0
        st = _stats(extra[delayed])
        entry["extra_delay"] = {"profile_from": profile_source, "delayed": int(delayed.sum()),
                                "delayed_fraction": float(delayed.mean()),
                                "delayed_stale": int((delayed & (status == _STALE)).sum()),
                                "mean_all": float(extra.mean()),
                                **{k: st[k] for k in ("mean", "p50", "p99", "min", "max")}}
        entry["extra_delay_note"] = ""
    else:
        entry["extra_delay"] = None
        entry["extra_delay_note"] = "no relay/log rows"
    return entry


# --------------------------------------------------------------------------- outages
def fresh_gaps(fresh: np.ndarray, steps: np.ndarray) -> list[tuple[int, int, bool]]:
    """Spans of recorded rows without a fresh sample: ``(start row, stop row, leading)``.

    A span ends at a step gap of the recording too (missing steps are unknown).
    ``leading``: the span before the first fresh sample.
    """
    fresh = np.asarray(fresh, dtype=bool)
    if fresh.size == 0:
        return []
    out = []
    breaks = np.flatnonzero(np.diff(steps) != 1) + 1
    bounds = [0, *breaks.tolist(), int(fresh.size)]
    first_fresh = int(np.argmax(fresh)) if fresh.any() else fresh.size
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        a, b = _runs(~fresh[lo:hi])
        for s, e in zip((a + lo).tolist(), (b + lo).tolist()):
            out.append((s, e, e <= first_fresh))
    return out


def _gap_entry(rec: Recording, s: int, e: int, link: int | None) -> dict:
    """A span of rows ``[s, e)`` without a fresh sample (of ``link``; None: of any link)."""
    steps, wall, dt = rec.steps, rec.wall, rec.dt
    n_steps = int(steps[e - 1] - steps[s] + 1)
    end_wall = float(wall[e]) if e < rec.n else float(wall[e - 1]) + dt
    resumed = bool(e < rec.n and steps[e] == steps[e - 1] + 1)
    out = {"steps": n_steps, "duration": n_steps * dt, "start_step": int(steps[s]),
           "start_time": float(steps[s]) * dt, "start_wall": float(wall[s]),
           "end_wall": end_wall, "wall_duration": end_wall - float(wall[s]),
           "resumed": resumed}
    y = rec.state["output"][s:e]
    out["output_max_abs"] = float(np.abs(y).max()) if y.size else 0.0
    # the hub's longest tick gap from the tick before the last fresh step to the span's end
    # (a stalled hub: the samples of the stall are taken at the first late tick)
    w = wall[max(s - 2, 0):min(e + 1, rec.n)]
    out["hub_tick_gap_max"] = float(np.diff(w).max()) if w.size > 1 else None
    if link is not None:
        dof = rec.dof
        f = rec.state["forces_received"][max(s - 1, 0):e, link * dof:(link + 1) * dof]
        out["force_held"] = bool(np.all(np.ptp(f, axis=0) == 0.0)) if f.size else True
    return out


def _cause(rec: Recording, link: int, w0: float, w1: float, due_t: np.ndarray | None,
           rows_b: np.ndarray, restarts: list[tuple[float, float]]) -> tuple[str, dict]:
    """Why link ``link`` had no fresh sample in ``[w0, w1)`` (wall time, s)."""
    counts = {"forwarded": 0, "stale": 0, "lost_injected": 0, "silenced": 0}
    if rec.relay.size == 0:
        return "unknown", counts
    gap_share = 1.0
    lateness = 0.0
    if due_t is not None and rows_b.size:
        sel = (due_t >= w0) & (due_t < w1)
        counts = _status_counts(rows_b[sel, 6])
        fwd = rows_b[sel & (rows_b[:, 6] == _FORWARDED)]
        if fwd.size:
            lateness = float(np.median(fwd[:, 5] - fwd[:, 3] - fwd[:, 4]))
        # the longest stretch of the span in which no sample of the node was due at all
        # (nothing reached the relay: lost and silenced samples are logged too)
        edges = np.concatenate([[w0], np.sort(due_t[sel]), [w1]])
        gap_share = float(np.diff(edges).max()) / (w1 - w0) if w1 > w0 else 0.0
    if any(lo < w1 and hi > w0 for lo, hi in restarts):
        return "relay_restart", counts
    ev = _event_time(rec.relay)
    if not ((ev >= w0) & (ev < w1)).any():
        return "relay_silent", counts
    if gap_share >= 0.5:
        return "node_silent", counts
    order = ("silenced", "lost_injected", "stale", "forwarded")
    top = max(order, key=lambda k: (counts[k], -order.index(k)))
    if top == "forwarded" and lateness > 0.5 * (w1 - w0):
        return "relay_late", counts
    return {"silenced": "silence", "lost_injected": "injected_loss", "stale": "delayed",
            "forwarded": "not_used"}[top], counts


def _outages(rec: Recording, profiles: dict, restarts: list[tuple[float, float]],
             threshold: float) -> tuple[dict, list[dict]]:
    """``outages.per_link`` and ``outages.all_links`` (spans longer than ``threshold`` s)."""
    fresh = rec.state["fresh"] != 0.0
    per_link: dict = {}
    r = rec.relay
    for i, name in enumerate(rec.names):
        rows_b = r[(r[:, 0] == i) & (r[:, 1] == T.RELAY_BACKWARD)] if r.size else r
        prof = profiles.get(name)
        due_t = None
        if rows_b.size:
            # due without the injected extra delay: the profile's, else the typical target
            delay = prof[1].delays(rows_b[:, 3]) if prof is not None else \
                np.full(rows_b.shape[0], float(np.median(rows_b[:, 4])))
            due_t = rows_b[:, 3] + delay
        gaps = fresh_gaps(fresh[:, i], rec.steps)
        never = not fresh[:, i].any()
        entries = []
        for s, e, leading in gaps:
            if leading and not never:
                continue
            g = _gap_entry(rec, s, e, i)
            g["leading"] = bool(leading)
            entries.append(g)
        longest = max(entries, key=lambda g: g["steps"]) if entries else None
        listed = [g for g in entries if g["duration"] > threshold]
        for g in listed:
            cause, counts = _cause(rec, i, g["start_wall"], g["end_wall"], due_t, rows_b,
                                   restarts)
            g["cause"], g["cause_detail"], g["due"] = cause, _CAUSES[cause], counts
        if longest is not None and "cause" not in longest:
            cause, counts = _cause(rec, i, longest["start_wall"], longest["end_wall"], due_t,
                                   rows_b, restarts)
            longest["cause"], longest["cause_detail"], longest["due"] = \
                cause, _CAUSES[cause], counts
        count = len(listed)
        if len(listed) > MAX_LISTED:
            keep = sorted(listed, key=lambda g: -g["steps"])[:MAX_LISTED]
            listed = sorted(keep, key=lambda g: g["start_step"])
        first = int(np.argmax(fresh[:, i])) if not never else None
        per_link[name] = {
            "fresh_steps": int(fresh[:, i].sum()),
            "first_fresh_step": None if first is None else int(rec.steps[first]),
            "first_fresh_time": None if first is None else float(rec.steps[first]) * rec.dt,
            "never_fresh": never, "longest": longest, "count": count, "outages": listed,
            "total_outage_duration": float(sum(g["duration"] for g in entries
                                               if g["duration"] > threshold)),
        }
    any_fresh = fresh.any(axis=1)
    all_links = []
    for s, e, leading in fresh_gaps(any_fresh, rec.steps):
        if leading and any_fresh.any():
            continue
        g = _gap_entry(rec, s, e, None)
        if g["duration"] > threshold:
            all_links.append(g)
    return per_link, all_links


# ------------------------------------------------------------------------ hub timing
def replay_schedule(late: np.ndarray, dt: float, max_lag: float) -> dict:
    """Replay the hub's overrun/re-anchoring rule on how late each tick ran.

    Parameters
    ----------
    late : ndarray, shape (N,)
        ``wall_time − n·ΔT`` of each step, s (the slips included: the hub's
        ``wall_time`` is measured from the original start).
    dt : float
        Hub period, s.
    max_lag : float
        The hub's ``max_lag``, s: a tick later than this re-anchors the schedule.

    Returns
    -------
    dict
        ``lag`` (ndarray: lateness against the re-anchored schedule before each
        tick's own re-anchoring, s), ``overruns`` (ticks with lag > ΔT),
        ``slips`` (ticks with lag > max_lag), ``slipped`` (their lag summed, s),
        ``slip_steps`` (row indices).
    """
    lag = np.empty(late.size)
    offset = 0.0
    overruns = slips = 0
    slipped = 0.0
    slip_rows = []
    for k, v in enumerate(late.tolist()):
        x = v - offset
        lag[k] = x
        if x > dt:
            overruns += 1
            if x > max_lag:
                slips += 1
                slipped += x
                offset += x
                slip_rows.append(k)
    return {"lag": lag, "overruns": overruns, "slips": slips, "slipped": slipped,
            "slip_steps": slip_rows}


def _hub_summary(rec: Recording) -> dict | None:
    """The run folder's ``logs/hub.summary.json`` (None if missing or unreadable)."""
    if rec.run_dir is None:
        return None
    path = rec.run_dir / "logs" / "hub.summary.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _hub_timing(rec: Recording) -> dict:
    """The ``hub_timing`` part: late ticks, overruns, slips, tick gaps (s)."""
    dt = rec.dt
    params = hub_params_file(rec.run_dir) if rec.run_dir is not None else None
    max_lag, source = MAX_LAG_DEFAULT, "the hub's default (no params/hub.yaml)"
    if params is not None:
        source = "the hub's default (not set in params/hub.yaml)"
        if isinstance(params.get("max_lag"), (int, float)) and \
                not isinstance(params.get("max_lag"), bool):
            max_lag, source = float(params["max_lag"]), "params/hub.yaml"
    wall = rec.wall
    late = wall - rec.steps * dt
    sched = replay_schedule(late, dt, max_lag)
    contiguous = np.diff(rec.steps) == 1
    periods = np.diff(wall)[contiguous] if rec.n > 1 else np.zeros(0)
    at = np.flatnonzero(contiguous)
    k_max = int(at[np.argmax(periods)]) + 1 if periods.size else None
    slips = sched["slip_steps"]
    out = {
        "max_lag": max_lag, "max_lag_source": source,
        "late_max": _f(late.max()) if late.size else None,
        "late_p99": _f(np.percentile(late, 99)) if late.size else None,
        "late_final": _f(late[-1]) if late.size else None,
        "lag_max": _f(sched["lag"].max()) if late.size else None,
        "lag_p99": _f(np.percentile(sched["lag"], 99)) if late.size else None,
        "overruns": sched["overruns"], "slips": sched["slips"], "slipped": sched["slipped"],
        "first_slip_time": float(rec.steps[slips[0]]) * dt if slips else None,
        "period_max": _f(periods.max()) if periods.size else None,
        "period_max_at": None if k_max is None else float(rec.steps[k_max]) * dt,
        "period_p99": _f(np.percentile(periods, 99)) if periods.size else None,
        "long_periods": int((periods > 2.0 * dt).sum()),
        "rate_hz": ((rec.n - 1) / float(wall[-1] - wall[0])
                    if rec.n > 1 and wall[-1] > wall[0] else None),
        "hub_reported": None,
    }
    out["detected"] = bool(out["overruns"] or out["slips"])
    summary = _hub_summary(rec)
    if summary is not None:
        out["hub_reported"] = {k: summary.get(k) for k in
                               ("overruns", "slips", "slipped_s", "period_max", "ticks_per_s",
                                "steps")}
    return out


# -------------------------------------------------------------------------------- bag
def _bag(rec: Recording) -> dict:
    """The ``bag`` part: was the bag recovered (cut file read, or rebuilt by bagrecover)."""
    raw = rec.raw
    folder = raw.path if raw.path.is_dir() else raw.path.parent
    out = {"recovered": False, "recovered_by": None, "truncated": False,
           "messages": raw.message_count, "bytes_used": None, "file_size": None,
           "chunks": None, "truncated_file": None, "truncated_file_size": None,
           "steps_recorded": rec.n, "steps_planned": rec.steps_planned,
           "last_step": int(rec.steps[-1]) if rec.n else None,
           "last_step_time": float(rec.steps[-1]) * rec.dt if rec.n else None,
           "hub_steps": None, "steps_missing_at_end": None, "reason": ""}
    if raw.recovered:
        out.update(recovered=True, recovered_by="tcopc_analyze", truncated=True,
                   bytes_used=raw.recovered.get("bytes_used"),
                   file_size=raw.recovered.get("file_size"),
                   chunks=raw.recovered.get("chunks"), reason=raw.recovered.get("reason", ""))
    meta = folder / "metadata.yaml"
    if meta.is_file():
        try:
            data = yaml.safe_load(meta.read_text(encoding="utf-8")) or {}
            custom = (data.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}
        except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError):
            custom = {}
        if isinstance(custom, dict) and str(custom.get("tcopc_ros.recovered", "")) == "1":
            out.update(recovered=True, recovered_by="bagrecover",
                       reason="rebuilt by python -m tcopc_ros.wire.bag.recover from a file "
                              "without footer (killed recorder)")
    cut = sorted(folder.glob("*.mcap.truncated"))
    if cut:
        out["truncated_file"] = str(cut[0])
        try:
            out["truncated_file_size"] = cut[0].stat().st_size
        except OSError:
            pass
    summary = _hub_summary(rec)
    if summary is not None and isinstance(summary.get("steps"), int) and rec.n:
        out["hub_steps"] = summary["steps"]
        out["steps_missing_at_end"] = max(0, summary["steps"] - (out["last_step"] + 1))
    return out


# ------------------------------------------------------------------------------ main
def _detected(streams: dict, outages: dict, relay: dict, timing: dict, bag: dict,
              injected: dict, threshold: float) -> list[str]:
    """One short line per detected fault (the stdout summary)."""
    lines = []
    for link, dirs in streams.items():
        for direction, e in dirs.items():
            rate = e["loss"]["measured_rate"]
            if e["lost_injected"] and rate is not None:
                conf = e["loss"]["configured_rate"]
                lines.append(f"{link} {direction} {100 * rate:.1f} % injected loss"
                             + (f" (configured {100 * conf:.3g} %)" if conf is not None else ""))
            if e["silenced"]:
                lines.append(f"{link} {direction} {e['silenced']} samples silenced")
            xd = e.get("extra_delay")
            if xd and xd["delayed"]:
                lines.append(f"{link} {direction} extra delay <= {1e3 * xd['max']:.4g} ms on "
                             f"{xd['delayed']} samples, {e['stale']} stale")
            elif xd is None and e["stale"] and isinstance(injected["faults"].get(
                    f"{link}/{direction}"), dict) and (
                    injected["faults"][f"{link}/{direction}"].get("jitter")
                    or injected["faults"][f"{link}/{direction}"].get("spikes")):
                lines.append(f"{link} {direction} injected delay ({e['stale']} stale)")
    if relay["restarts"]:
        outs = [r["hub_outage"]["duration"] for r in relay["restart_list"] if r["hub_outage"]]
        lines.append(f"relay restarted {relay['restarts']}x"
                     + (f" (no fresh force on any link for {max(outs):.3g} s)" if outs else ""))
    for link, o in outages.items():
        g = o["longest"]
        if g is None:
            continue
        if o["never_fresh"]:
            lines.append(f"{link} never delivered a sample")
            continue
        if g["duration"] <= threshold or g.get("cause") in ("injected_loss", "relay_restart"):
            continue
        # hub time (steps·ΔT) and wall time differ when the hub ran late meanwhile
        wall = "" if abs(g["wall_duration"] - g["duration"]) <= 0.1 * g["duration"] else \
            f" of hub time, {g['wall_duration']:.3g} s"
        lines.append(f"{link} outage {g['duration']:.3g} s{wall} (wall {g['start_wall']:.2f}-"
                     f"{g['end_wall']:.2f} s, {_CAUSE_SHORT[g['cause']]}"
                     + (", not resumed" if not g["resumed"] else "") + ")")
    if timing["detected"]:
        lines.append(f"hub late up to {1e3 * (timing['late_max'] or 0.0):.4g} ms "
                     f"({timing['overruns']} overruns, {timing['slips']} slips, longest tick "
                     f"gap {1e3 * (timing['period_max'] or 0.0):.4g} ms)")
    if bag["recovered"]:
        lines.append(f"bag recovered ({bag['recovered_by']}): {bag['messages']} messages, "
                     f"steps 0..{bag['last_step']}")
    return lines


def fault_report(rec: Recording, threshold: float = OUTAGE_THRESHOLD) -> dict:
    """The ``faults`` section of a run's report (see the module docstring and docs/analyze.md).

    Parameters
    ----------
    rec : Recording
        The recorded run.
    threshold : float
        Outage threshold, s: spans without a fresh sample longer than this are listed.

    Returns
    -------
    dict
        ``injected``, ``streams``, ``outages``, ``relay``, ``hub_timing``, ``bag``,
        ``detected`` (list of str) and ``summary`` (str, ``"none"`` if nothing was detected).

    Notes
    -----
    The cause of an outage of link ``i`` in the wall-clock span ``[w0, w1)`` is
    read from its backward ``relay/log`` samples that were *due* at the hub in
    the span (``t_send`` + the profile's delay, i.e. without the injected extra
    delay): mostly silenced → ``silence``, mostly lost → ``injected_loss``,
    mostly stale → ``delayed``, forwarded → ``relay_late`` when their median
    release lateness exceeds half the span, else ``not_used``. Before that: a
    relay restart overlapping the span → ``relay_restart``; no ``relay/log``
    row at all in the span → ``relay_silent``; no sample of the node due
    during at least half of the span (nothing reached the relay, although
    lost and silenced samples are logged too) → ``node_silent``.
    """
    injected = _injected(rec)
    profiles, profile_source = _relay_profiles(rec)
    inst = relay_instances(rec)
    r = rec.relay
    restarts = _restarts(rec, inst, injected)
    # relay down intervals: from the last event before a restart to the first forward after
    restart_spans = [(rs["last_event_before"],
                      math.inf if rs["first_forward_after"] is None else rs["first_forward_after"])
                     for rs in restarts if rs["last_event_before"] is not None]
    streams: dict = {}
    for i, name in enumerate(rec.names):
        streams[name] = {}
        for code, direction in _DIRS:
            sel = (r[:, 0] == i) & (r[:, 1] == code) if r.size else np.zeros(0, dtype=bool)
            prof = profiles.get(name)
            streams[name][direction] = _stream_entry(
                rec, r[sel] if r.size else r, inst[sel] if r.size else inst,
                injected["faults"].get(f"{name}/{direction}"),
                None if prof is None else prof[code], profile_source)
    per_link, all_links = _outages(rec, profiles, restart_spans, threshold)
    relay = _relay_section(rec, inst, restarts, all_links, injected)
    timing = _hub_timing(rec)
    bag = _bag(rec)
    detected = _detected(streams, per_link, relay, timing, bag, injected, threshold)
    return {
        "injected": injected,
        "streams": streams,
        "outages": {"threshold": threshold, "per_link": per_link, "all_links": all_links},
        "relay": relay,
        "hub_timing": timing,
        "bag": bag,
        "detected": detected,
        "summary": "; ".join(detected) if detected else "none",
    }
