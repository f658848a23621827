"""``tcopc_analyze --export foxglove``: a recorded run as ``viewer.mcap`` for Foxglove.

The file holds one message per hub step on each channel of
:mod:`tcopc_ros.wire.viewer` (JSON Schema, JSON messages, written with the official
``mcap`` writer), so a viewer plots every signal by name. The values are the analysis'
own: the recomputed energy and dissipation (:mod:`.accounting`), the
:class:`~tcopc_ros.sim.simulator.SimResult` view of the recording
(:func:`.runsummary.as_sim_result`: forces, α, the followers held onto the steps) and the
relay's per-sample delays (:func:`.network.delay_samples`), each held onto the steps by
the hub's wall clock (the newest sample released by the time the step ran).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..wire import viewer as V
from .recording import Recording

__all__ = ["VIEWER_FILE", "viewer_frame", "held_delays", "write_viewer_mcap"]

#: File name of the export, next to the run's other exports.
VIEWER_FILE = "viewer.mcap"
_DIRECTIONS = ("forward", "backward")


def held_delays(rec: Recording, samples: dict) -> tuple[np.ndarray, np.ndarray]:
    """(delay, lateness) of the newest sample released by each hub step, (N, M, 2), s.

    ``samples``: link → direction → :func:`.network.delay_samples` (what
    :func:`.network.network_metrics` fills); NaN before a link's first release or without
    ``relay/log``.
    """
    delay = np.full((rec.n, rec.m, 2), np.nan)
    late = np.full((rec.n, rec.m, 2), np.nan)
    for i, name in enumerate(rec.names):
        for d, direction in enumerate(_DIRECTIONS):
            relay = samples.get(name, {}).get(direction, {}).get("relay")
            if relay is None:
                continue
            t_send, target, actual = (np.asarray(a, dtype=float) for a in relay)
            release = t_send + actual
            order = np.argsort(release, kind="stable")
            idx = np.searchsorted(release[order], rec.wall + rec.same_time, side="right") - 1
            have = idx >= 0
            pick = order[idx[have]]
            delay[have, i, d] = actual[pick]
            late[have, i, d] = actual[pick] - target[pick]
    return delay, late


def viewer_frame(rec: Recording, result, samples: dict) -> V.Frame:
    """The channels' values of a recording (``result``: :func:`.runsummary.as_sim_result`)."""
    delay, late = held_delays(rec, samples)
    return V.build_frame(
        step=rec.steps, dt=rec.dt, t0_epoch=float(rec.info["t0_epoch"]), y=result.output,
        position=result.hub_position, energy=result.energy,
        operator_force=result.operator_force, braked=result.braked,
        force_received=result.forces_received, force_used=result.forces_modified,
        alpha=result.alpha, dissipated=result.dissipated, delay=delay, lateness=late,
        follower_position=result.follower_position)


def write_viewer_mcap(rec: Recording, result, samples: dict, path: str | Path) -> Path:
    """Write ``path`` (MCAP, zstd chunks): the run's viewer channels; return the path."""
    from mcap.writer import Writer

    path = Path(path)
    frame = viewer_frame(rec, result, samples)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="tcopc_ros")
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        for spec in V.channels(rec.names, rec.dof):
            if spec.schema_name not in schema_ids:
                schema_ids[spec.schema_name] = writer.register_schema(
                    spec.schema_name, V.SCHEMA_ENCODING, spec.schema_bytes)
            channel_ids[spec.topic] = writer.register_channel(
                spec.topic, V.MESSAGE_ENCODING, schema_ids[spec.schema_name],
                {"run": rec.label})
        sequence: dict[str, int] = {}
        dumps = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode
        for log_time, topic, message in V.messages(frame, rec.names):
            seq = sequence[topic] = sequence.get(topic, -1) + 1
            writer.add_message(channel_ids[topic], log_time, dumps(message).encode("utf-8"),
                               log_time, seq)
        writer.finish()
    tmp.replace(path)
    return path
