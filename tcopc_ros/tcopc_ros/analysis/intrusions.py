"""The ``intrusions`` section of a report: unexpected publishers and the samples they sent.

Sources: ``hub/state``'s per-link counters ``foreign`` (samples the hub dropped because an
unexpected publisher sent them) and ``intruders`` (unexpected publishers the hub saw on
the link's topics), and the ``INTRUSION`` statuses the hub, the relay and the nodes put on
``/diagnostics`` (recorded), which name each intruder (node, namespace, topic). Recordings
made before these counters existed report ``checked: false``.
"""

from __future__ import annotations

import numpy as np

from .recording import Recording

__all__ = ["intrusion_section"]


def intrusion_section(rec: Recording) -> dict:
    """Counts per link, the intruders named on /diagnostics, and whether sources were checked."""
    st = rec.state
    checked = "foreign" in st and "intruders" in st
    out: dict = {"checked": bool(checked),
                 "sample_sources_checked": rec.info.get("sample_sources_checked"),
                 "foreign_samples": {}, "intruders_seen_by_hub": {}, "reported": [],
                 "detected": False}
    if checked and rec.n:
        last_foreign = np.nan_to_num(st["foreign"][-1])
        last_intruders = np.nan_to_num(st["intruders"][-1])
        for i, name in enumerate(rec.names):
            out["foreign_samples"][name] = int(last_foreign[i])
            out["intruders_seen_by_hub"][name] = int(last_intruders[i])
    seen = set()
    for entry in rec.diagnostics:
        message = entry.get("message", "")
        if "INTRUSION" not in message:
            continue
        key = (entry.get("hardware_id"), message.split("INTRUSION:", 1)[-1].strip())
        if key in seen:
            continue
        seen.add(key)
        out["reported"].append({"time": entry.get("time"), "by": entry.get("hardware_id"),
                                "what": key[1]})
    out["total_foreign_samples"] = int(sum(out["foreign_samples"].values()))
    out["total_intruders_seen_by_hub"] = int(sum(out["intruders_seen_by_hub"].values()))
    out["detected"] = bool(out["reported"] or out["total_foreign_samples"]
                           or out["total_intruders_seen_by_hub"])
    return out
