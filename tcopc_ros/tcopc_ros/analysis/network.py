"""Network figures of a recording: rates and jitter, injected delays, loss, rejections.

Sources (all times in s since the run start):

- hub rate/jitter: ``hub/state`` ``wall_time`` (the hub's monotonic clock);
- remote node rate/jitter: recorder timestamps of its ``link/<name>/force_out``;
- relay rate/jitter per stream: ``relay/log`` ``t_release`` of forwarded samples;
- delay error per link and direction, twice: from ``relay/log``
  (``t_release − t_send − target_delay``, the relay's own account) and,
  independently, from the recorder's timestamps of the link topics
  (``t(*_in) − t(*_out) − target``: each delivered message paired with its sent
  message by the relay's ``seq`` when the counts allow, else by payload (the
  first unpaired sent message with the same values; the target then from the
  scenario's profile at the recorded send time); this includes the DDS and
  recorder latencies;
- loss per link and direction: recorded ``*_out`` (sent) against ``*_in``
  (delivered). Network loss (``lost``, ``loss_fraction``, ``messages_lost``)
  is what is left after the samples the relay dropped on purpose: an
  injected loss or silence window (``relay/log`` status 2/3, counted as
  ``lost_by_injected_fault``) and samples dropped as stale by newest-wins
  (``stale``); in a cut (recovered) bag the samples sent after the last
  delivered one are not counted either (``in_flight_at_cut``);
- rejected: the hub's cumulative ``rejected`` counters (last step).
"""

from __future__ import annotations

import numpy as np

from ..wire import topics as T
from .matching import match_in_order
from .recording import Recording

__all__ = ["network_metrics", "period_stats", "error_stats", "delay_samples"]

_DIRECTIONS = (("forward", "cmd_out", "cmd_in", T.RELAY_FORWARD),
               ("backward", "force_out", "force_in", T.RELAY_BACKWARD))
#: relay/log status codes: 1 forwarded, 0 stale; injected faults (when the relay has them):
#: 2 lost by the loss model, 3 lost in a silence window (never released, t_release NaN).
_FORWARDED = T.RELAY_STATUS["forwarded"]
_STALE = T.RELAY_STATUS["stale"]
_FAULT = getattr(T, "RELAY_STATUS_FAULT", {"lost": 2.0, "silenced": 3.0})


def period_stats(t: np.ndarray, nominal: float, source: str) -> dict:
    """Rate and period jitter of event times ``t`` (s) against a nominal period (s)."""
    t = np.asarray(t, dtype=float)
    out: dict = {"source": source, "messages": int(t.size), "nominal_period": nominal}
    if t.size < 2:
        out.update(rate_hz=None, period_mean=None, period_std=None, period_p50=None,
                   period_p99=None, period_max=None, jitter_p99=None)
        return out
    p = np.diff(np.sort(t))
    span = float(t.max() - t.min())
    out.update(
        rate_hz=(t.size - 1) / span if span > 0 else None,
        period_mean=float(p.mean()), period_std=float(p.std()),
        period_p50=float(np.percentile(p, 50)), period_p99=float(np.percentile(p, 99)),
        period_max=float(p.max()),
        jitter_p99=float(np.percentile(np.abs(p - nominal), 99)),
    )
    return out


def error_stats(actual: np.ndarray, target: np.ndarray) -> dict:
    """Delay statistics (s): target and actual means, error = actual − target."""
    actual = np.asarray(actual, dtype=float)
    target = np.asarray(target, dtype=float)
    out: dict = {"samples": int(actual.size)}
    if actual.size == 0:
        out.update(target_mean=None, actual_mean=None, error_mean=None, error_p50=None,
                   error_p99=None, error_max=None, error_min=None, abs_error_p99=None,
                   abs_error_max=None)
        return out
    err = actual - target
    out.update(
        target_mean=float(target.mean()), actual_mean=float(actual.mean()),
        error_mean=float(err.mean()), error_p50=float(np.percentile(err, 50)),
        error_p99=float(np.percentile(err, 99)), error_max=float(err.max()),
        error_min=float(err.min()), abs_error_p99=float(np.percentile(np.abs(err), 99)),
        abs_error_max=float(np.abs(err).max()),
    )
    return out


def _relay_rows(rec: Recording, link: int, direction: int) -> np.ndarray:
    r = rec.relay
    if r.size == 0:
        return r
    return r[(r[:, 0] == link) & (r[:, 1] == direction)]


def delay_samples(rec: Recording, link: int, direction: str) -> dict:
    """Per-sample delays of one link and direction, for the metrics and the figures.

    Returns
    -------
    dict
        ``relay``: (t_send, target, actual) arrays from relay/log (forwarded
        samples); ``topics``: (t_send, target, actual) from the recorder's
        timestamps and ``payload_mismatches`` (forwarded payload ≠ sent payload);
        ``topics_note``: why the topic-based delays are missing, if they are.
    """
    name = rec.names[link]
    _label, out_kind, in_kind, code = next(d for d in _DIRECTIONS if d[0] == direction)
    rows = _relay_rows(rec, link, code)
    fwd = rows[rows[:, 6] == _FORWARDED] if rows.size else rows
    res: dict = {"relay": None, "topics": None, "payload_mismatches": None, "topics_note": "",
                 "pairing": None, "paired_sent": None}
    if fwd.size:
        res["relay"] = (fwd[:, 3], fwd[:, 4], fwd[:, 5] - fwd[:, 3])
    s_out, s_in = rec.stream(name, out_kind), rec.stream(name, in_kind)
    if s_out is None or s_in is None:
        res["topics_note"] = f"{out_kind}/{in_kind} not recorded"
        return res
    profile = rec.profiles.get(name)
    arrivals = int(rows[:, 2].max()) + 1 if rows.size else None
    if rows.size and s_out.count == arrivals and s_in.count == fwd.shape[0]:
        # seq k = k-th arrival at the relay = k-th recorded *_out message (same order);
        # forwarded samples leave in seq order = recorded *_in order.
        by_seq = fwd[np.argsort(fwd[:, 2], kind="stable")]
        pick = by_seq[:, 2].astype(np.int64)
        target = by_seq[:, 4]
        received = np.arange(s_in.count)
        res["pairing"] = "relay seq"
    else:
        # Samples lost before the relay (or a recorder gap): pair each delivered
        # message with the first unpaired sent message carrying the same payload.
        pick = match_in_order(s_in.values, s_out.values)
        received = np.nonzero(pick >= 0)[0]
        pick = pick[received]
        if pick.size == 0:
            res["topics_note"] = f"no {in_kind} message matches a {out_kind} payload"
            return res
        if rows.size and fwd.shape[0] == s_in.count:
            # k-th delivered = k-th forwarded (seq order): the relay's target for it.
            target = fwd[np.argsort(fwd[:, 2], kind="stable"), 4][received]
        elif profile is not None:
            target = profile[0 if direction == "forward" else 1].delays(s_out.t[pick])
        else:
            res["topics_note"] = "no relay/log matching the delivered messages and no delay " \
                                 "profile in the scenario"
            return res
        res["pairing"] = "payload"
    res["paired_sent"] = pick
    t_send = s_out.t[pick]
    sent_values = s_out.values[pick]
    res["topics"] = (t_send, target, s_in.t[received] - t_send)
    # seq pairing: forwarded payloads that differ from what was sent; payload pairing:
    # delivered messages whose payload was never sent.
    res["payload_mismatches"] = (int(np.any(sent_values != s_in.values[received], axis=1).sum())
                                 + int(s_in.count - received.size))
    return res


def _loss(rec: Recording, link: int, samples: dict) -> dict:
    name = rec.names[link]
    out: dict = {}
    for direction, out_kind, in_kind, code in _DIRECTIONS:
        rows = _relay_rows(rec, link, code)
        status = rows[:, 6] if rows.size else np.zeros(0)
        stale = int((status == _STALE).sum())
        forwarded = int((status == _FORWARDED).sum())
        fault_lost = int((status == _FAULT["lost"]).sum())
        fault_silenced = int((status == _FAULT["silenced"]).sum())
        s_out, s_in = rec.stream(name, out_kind), rec.stream(name, in_kind)
        sent = s_out.count if s_out is not None else None
        received = s_in.count if s_in is not None else None
        injected = fault_lost + fault_silenced
        entry = {"sent": sent, "relay_logged": int(rows.shape[0]), "relay_forwarded": forwarded,
                 "stale": stale, "received": received, "in_flight_at_cut": 0,
                 "not_delivered": None, "lost": None, "loss_fraction": None,
                 "lost_by_injected_fault": injected, "fault_lost": fault_lost,
                 "fault_silenced": fault_silenced, "injected_fraction": None,
                 "lost_not_injected": None}
        if sent is not None and received is not None:
            paired = samples.get(direction, {}).get("paired_sent")
            if rec.raw.recovered and paired is not None and paired.size:
                # A cut bag: samples sent after the last delivered one may have been
                # delivered after the cut; they are not counted as lost.
                entry["in_flight_at_cut"] = int(sent - (int(paired.max()) + 1))
            missing = max(0, sent - received - entry["in_flight_at_cut"])
            # network loss: neither delivered, nor dropped on purpose (stale, injected)
            lost = max(0, missing - stale - injected)
            entry["not_delivered"] = missing
            entry["lost"] = lost
            entry["lost_not_injected"] = lost
            entry["loss_fraction"] = lost / sent if sent else 0.0
            entry["injected_fraction"] = injected / sent if sent else 0.0
        out[direction] = entry
    return out


def network_metrics(rec: Recording, samples_out: dict | None = None) -> dict:
    """The ``network`` section of the report (see the module docstring).

    Parameters
    ----------
    rec : Recording
    samples_out : dict, optional
        Filled with the per-sample delays (link → direction → :func:`delay_samples`)
        for the figures.
    """
    dt = rec.dt
    nodes: dict = {"hub": period_stats(rec.wall, dt, "hub/state wall_time")}
    for name in rec.names:
        s = rec.stream(name, "force_out")
        nodes[name] = (period_stats(s.t, dt, f"recorder timestamps of {T.force_out(name)}")
                       if s is not None else {"source": f"{T.force_out(name)} not recorded"})
    relay_streams = {}
    for i, name in enumerate(rec.names):
        for direction, _o, _i, code in _DIRECTIONS:
            rows = _relay_rows(rec, i, code)
            fwd = rows[rows[:, 6] == _FORWARDED] if rows.size else rows
            relay_streams[f"{name}/{direction}"] = period_stats(
                fwd[:, 5] if fwd.size else np.zeros(0), dt, "relay/log t_release (forwarded)")
    nodes["delay_relay"] = {"source": "relay/log", "streams": relay_streams}

    delays: dict = {}
    loss: dict = {}
    delays_samples: dict = {}
    sent_total = lost_total = injected_total = 0
    for i, name in enumerate(rec.names):
        delays[name] = {}
        for direction, *_rest in _DIRECTIONS:
            samples = delay_samples(rec, i, direction)
            delays_samples.setdefault(name, {})[direction] = samples
            if samples_out is not None:
                samples_out.setdefault(name, {})[direction] = samples
            entry: dict = {"relay_log": None}
            if samples["relay"] is not None:
                _t_send, target, actual = samples["relay"]
                entry["relay_log"] = error_stats(actual, target)
            if samples["topics"] is not None:
                _t_send, target, actual = samples["topics"]
                entry["topics"] = error_stats(actual, target)
                entry["topics"]["payload_mismatches"] = samples["payload_mismatches"]
                entry["topics"]["pairing"] = samples["pairing"]
            else:
                entry["topics"] = None
                entry["topics_note"] = samples["topics_note"]
            delays[name][direction] = entry
        loss[name] = _loss(rec, i, delays_samples.get(name, {}))
        for d in loss[name].values():
            if d["sent"] is not None and d["lost"] is not None:
                sent_total += d["sent"]
                lost_total += d["lost"]
                injected_total += d["lost_by_injected_fault"]
    rejected = rec.state["rejected"][-1] if rec.n else np.zeros(rec.m)
    fresh = rec.state["fresh"].sum(axis=0)
    return {
        "nodes": nodes,
        "delays": delays,
        "loss": loss,
        "messages_sent": sent_total,
        "messages_lost": lost_total,
        "loss_fraction": lost_total / sent_total if sent_total else None,
        "messages_lost_injected": injected_total,
        "injected_loss_fraction": injected_total / sent_total if sent_total else None,
        "stale_dropped": int(sum(d["stale"] for link in loss.values() for d in link.values())),
        "rejected": {"per_link": {n: int(r) for n, r in zip(rec.names, rejected)},
                     "total": int(np.sum(rejected))},
        "samples_used_by_hub": {n: int(f) for n, f in zip(rec.names, fresh)},
        "relay_log_rows": int(rec.relay.shape[0]),
        "relay_log_malformed": rec.relay_malformed,
    }
