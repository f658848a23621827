"""Did the recorded run finish? Steps recorded against planned, and the hub's final status.

A run is **complete** when its recording covers it to its end: every planned step is
recorded (or the hub ended the run itself by detecting divergence), and the hub
reported its final status. The hub publishes that status on ``/diagnostics`` as it
stops (``completed``, ``diverged``, or ``stopped`` when a signal ended it early) and
writes it to ``logs/hub.summary.json`` in its run folder; a hub that was killed leaves
neither. :func:`hub_final_status` looks in the bag first, then in the run folder;
:func:`completion` makes the verdict that ``tcopc_analyze`` prints, reports
(``complete``, ``completion``) and turns into exit status 3.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..wire import topics as T
from .recording import Recording

__all__ = ["FINAL_STATUSES", "hub_final_status", "completion"]

#: Statuses the hub reports when it stops.
FINAL_STATUSES = T.FINAL_HUB_STATUSES
_HUB_STATUS_PREFIX = "tcopc: hub"


def _hub_statuses(rec: Recording) -> list[str]:
    """The ``status`` value of every hub status the recording's ``/diagnostics`` holds."""
    return [d["values"].get("status", "") for d in rec.diagnostics
            if d["name"].startswith(_HUB_STATUS_PREFIX)]


def hub_final_status(rec: Recording, run_dir: Path | None) -> dict:
    """How the hub said it stopped.

    Returns
    -------
    dict
        ``status``: one of :data:`FINAL_STATUSES` or None; ``source``: ``/diagnostics``,
        ``logs/hub.summary.json`` or None; ``expected``: whether the recording should
        hold it (the bag has hub diagnostics, or the run folder has ``logs/``) — when it
        does not, a missing status says nothing.
    """
    statuses = _hub_statuses(rec)
    final = next((s for s in reversed(statuses) if s in FINAL_STATUSES), None)
    if final is not None:
        return {"status": final, "source": T.DIAGNOSTICS, "expected": True}
    logs = run_dir / "logs" if run_dir is not None else None
    summary = logs / "hub.summary.json" if logs is not None else None
    if summary is not None and summary.is_file():
        try:
            status = json.loads(summary.read_text(encoding="utf-8")).get("status")
        except (OSError, ValueError, AttributeError):
            status = None
        if status in FINAL_STATUSES:
            return {"status": status, "source": "logs/hub.summary.json", "expected": True}
    return {"status": None, "source": None,
            "expected": bool(statuses) or (logs is not None and logs.is_dir())}


def completion(rec: Recording, final: dict | None = None) -> dict:
    """The completeness verdict of a recorded run (``report.json``'s ``completion``).

    ``final`` is :func:`hub_final_status` of the recording (looked up when not given).

    Keys: ``complete``; ``steps`` (recorded), ``steps_planned``, ``last_step``;
    ``ended_by_divergence``; ``hub_final_status`` and ``hub_final_source`` (see
    :func:`hub_final_status`); ``hub_final_missing`` (True: the hub's final status
    should be in the recording and is not — it was killed or the recording stopped
    first; None: the recording cannot tell); ``reasons``: why it is incomplete, one
    short phrase each, and ``summary``: them joined (empty when complete).
    """
    final = final or hub_final_status(rec, rec.run_dir)
    steps, planned = rec.n, rec.steps_planned
    last = int(rec.steps[-1]) if rec.n else -1
    diverged = bool(rec.n and rec.state["diverged"][-1, 0] != 0.0) \
        or final["status"] == "diverged"
    status = final["status"]
    unbounded = not int(rec.info.get("steps") or 0)   # a hub run until stopped
    reasons = []
    if status == "stopped" and not unbounded:
        reasons.append("the hub was stopped early (by a signal)")
    if last + 1 < planned and not diverged:
        reasons.append(f"{steps} of {planned} steps recorded")
    missing = None if not final["expected"] else status is None
    if missing:
        reasons.append("the hub's final state is missing: it was killed, or the recording "
                       "stopped first")
    return {"complete": not reasons, "steps": steps, "steps_planned": planned,
            "last_step": last, "ended_by_divergence": diverged,
            "hub_final_status": status, "hub_final_source": final["source"],
            "hub_final_missing": missing, "reasons": reasons, "summary": "; ".join(reasons)}
