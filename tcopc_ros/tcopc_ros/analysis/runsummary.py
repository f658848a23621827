"""The ``tcopc_sim`` summary keys for a recording, computed by the simulator's own code.

A :class:`~tcopc_ros.sim.simulator.SimResult` is assembled from the recording
(the energy, dissipation, operator work and hub energy recomputed by
:mod:`.accounting`, where available; the hub's reports otherwise) and passed to
:func:`tcopc_ros.sim.summary.summarize`, so every key has exactly the offline
definition. The followers' velocity and position come from the nodes'
``follower_state`` topics (held onto the hub's steps by time); a follower that does
not publish it (one we did not write, or a recording made before it existed) has NaN
there, and when no link has it the synchronization keys are null (listed in
``metrics_unavailable``). The nodes' forces as sent are their ``force_out``
topics held onto the hub's steps by the recorder's clock (zero before a node's
first message); without them (``--no-links``) the transparency keys are null.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from ..sim.simulator import SimResult
from ..sim.summary import SYNC_KEYS, TRANSPARENCY_KEYS, summarize
from ..wire import topics as T
from .accounting import Recomputed
from .recording import Recording

__all__ = ["as_sim_result", "recorded_summary", "with_channel", "SYNC_UNAVAILABLE",
           "SENT_UNAVAILABLE"]

#: Why a recording has no synchronization metrics.
SYNC_UNAVAILABLE = ("no link's follower_state was recorded (a follower we did not write, or a "
                    "recording made before the nodes published it)")
#: Why a recording may have no transparency metrics.
SENT_UNAVAILABLE = "the nodes' force_out topics were not recorded (--no-links)"


def _scenario_view(rec: Recording) -> SimpleNamespace:
    """The attributes of a Scenario that :func:`summarize` reads."""
    controller = SimpleNamespace(kind=rec.controller, solver=rec.solver, q=rec.q,
                                 weights=rec.weights)
    name = rec.info.get("scenario_name") or (rec.scenario_source or {}).get("name") or "custom"
    seeds = [info.get("fault_seed") for _t, info in rec.relay_infos]
    return SimpleNamespace(name=name, controller=controller, dt=rec.dt, steps=rec.steps_planned,
                           node_names=rec.names, xi=rec.xi, speed_limit=rec.speed_limit,
                           dof=rec.dof, faults_injected=_faults_injected(rec),
                           fault_seed=seeds[-1] if seeds else None)


def _relay_count(rec: Recording, link: int, direction: int, status: float) -> int:
    """relay/log rows of one link direction with ``status``."""
    r = rec.relay
    if not r.size:
        return 0
    return int(np.sum((r[:, 0] == link) & (r[:, 1] == direction) & (r[:, 6] == status)))


def _faults_injected(rec: Recording) -> bool:
    """Whether the relay injected faults (relay/info; without it, its relay/log statuses)."""
    for _t, info in rec.relay_infos:
        if isinstance(info.get("faults"), dict) and info["faults"]:
            return True
    r = rec.relay
    return bool(r.size and np.any(np.isin(r[:, 6], list(T.RELAY_STATUS_FAULT.values()))))


def as_sim_result(rec: Recording, rc: Recomputed) -> SimResult:
    """A SimResult view of a recording (see the module docstring)."""
    st = rec.state
    n, m, dof = rec.n, rec.m, rec.dof
    # per line, in the simulator's order: every forward line, then every backward line
    stale, lost, silenced = [], [], []
    for direction in (0, 1):
        for i in range(m):
            stale.append(_relay_count(rec, i, direction, T.RELAY_STATUS["stale"]))
            lost.append(_relay_count(rec, i, direction, T.RELAY_STATUS_FAULT["lost"]))
            silenced.append(_relay_count(rec, i, direction, T.RELAY_STATUS_FAULT["silenced"]))
    follower_velocity, follower_position = rec.follower_on_hub_steps()
    unavailable = {} if rec.followers else {key: SYNC_UNAVAILABLE for key in SYNC_KEYS}
    forces_sent = _forces_sent(rec)
    if forces_sent is None:
        unavailable.update({key: SENT_UNAVAILABLE for key in TRANSPARENCY_KEYS})
    return SimResult(
        scenario=_scenario_view(rec),  # type: ignore[arg-type]
        time=rec.time,
        operator_force=st["operator_force"],
        output=st["output"],
        hub_position=st["position"],
        forces_received=st["forces_received"].reshape(n, m, dof),
        forces_modified=st["forces_modified"].reshape(n, m, dof),
        alpha=st["alpha"],
        energy=rc.energy,
        energy_uncontrolled=rc.energy_uncontrolled,
        hub_energy=rc.hub_energy if rc.hub_energy is not None else st["hub_energy"][:, 0],
        operator_work=(rc.operator_work if rc.operator_work is not None
                       else st["operator_work"][:, 0]),
        dissipated=rc.dissipated,
        follower_velocity=follower_velocity,
        follower_position=follower_position,
        braked=st["braked"][:, 0] != 0.0,
        diverged=bool(np.any(st["diverged"][:, 0] != 0.0)),
        stale_dropped=stale,
        fault_counts={"lost_injected": lost, "silenced": silenced},
        forces_sent=forces_sent,
        unavailable=unavailable,
    )


def _forces_sent(rec: Recording) -> np.ndarray | None:
    """Each node's ``force_out`` on the hub's steps, (N, M, dof); None if one is not recorded.

    ``wave``: the links carry waves, not forces; the nodes' forces come from their
    ``port_state`` (None without it).
    """
    if rec.controller == "wave":
        from .ports import node_on_hub_steps

        held = node_on_hub_steps(rec)
        return None if held is None else held[0]
    streams = [rec.stream(name, "force_out") for name in rec.names]
    if any(s is None for s in streams):
        return None
    sent = np.stack([rec.on_hub_steps(s) for s in streams], axis=1)
    return np.where(np.isnan(sent), 0.0, sent)  # NaN: before the node's first message


def recorded_summary(rec: Recording, rc: Recomputed) -> dict[str, Any]:
    """``summary.json`` keys of a recording (same definitions as ``tcopc_sim``).

    ``channel_energy_min``/``channel_passive`` come from :func:`.ports.channel_energy` (the
    node sums over the node's own steps, aligned by when their commands were released)
    when every node's ``port_state`` is recorded; null otherwise.
    """
    return with_channel(summarize(as_sim_result(rec, rc)), rec)


def with_channel(out: dict[str, Any], rec: Recording) -> dict[str, Any]:
    """``out`` with ``channel_energy_min``/``channel_passive`` from the recording's
    ``port_state`` (:func:`.ports.channel_energy`), when every node's is recorded."""
    from .ports import channel_energy

    channel = channel_energy(rec)
    if channel is not None and "channel_energy_min" in out:
        mins = [float(np.min(channel[name])) if channel[name].size else 0.0
                for name in rec.names]
        out["channel_energy_min"] = mins
        # tdpn: passive with respect to the reserve E_0 each end may start with
        storage = 2.0 * rec.tdpn_reserve if rec.controller == "tdpn" else 0.0
        out["channel_passive"] = bool(min(mins, default=0.0)
                                      >= -(storage + out["energy_tolerance"]))
        unavailable = out.get("metrics_unavailable")
        if isinstance(unavailable, dict):
            unavailable.pop("channel_energy_min", None)
    return out
