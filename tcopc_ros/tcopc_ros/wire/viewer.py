"""The channels a run shows in a viewer (Foxglove, PlotJuggler): names, schemas, messages.

One definition serves the file export (``tcopc_analyze --export foxglove`` writes
``viewer.mcap``) and the live server (``tcopc_monitor --foxglove``): the same topics,
the same JSON Schemas (``jsonschema`` schema encoding, ``json`` message encoding) and the
same message fields. No rclpy, no foxglove import: plain data.

Channels (``<node>`` = a remote node's name; one message per hub step on each):

``/tcopc/hub`` (schema ``tcopc.Hub``)
    ``step``, ``time`` (s, ``n·ΔT``), ``y`` (m/s, per DOF: the hub's output, the
    commanded velocity), ``position`` (m), ``energy`` (J, closed-loop observed energy),
    ``operator_force`` (N), ``braked`` (bool).
``/tcopc/link/<node>`` (``tcopc.Link``)
    ``time``, ``force_received`` (N, the node's force as the hub held it this step),
    ``force_used`` (N, ``u_i + α_i·y``: what the hub applied), ``alpha`` (N·s/m; null
    while the hub is braked, α = ∞), ``dissipated_share`` (cumulative dissipated energy of
    this link over all links'; null until something is dissipated), ``delay_forward`` /
    ``delay_backward`` (s, actual delay of the newest sample the relay had released by the
    step) and ``lateness_forward`` / ``lateness_backward`` (s, that sample's actual minus
    target delay).
``/tcopc/follower/<node>`` (``tcopc.Follower``)
    ``time``, ``position`` (m, the follower's position held onto the step) and
    ``sync_error`` (m, hub position − follower position).

A value that is not finite (NaN: not known yet; ∞) is sent as null: JSON has no NaN.
Every message's log time is the hub step's time on the run's clock,
``t0_epoch + n·ΔT`` (ns since the epoch), so the steps line up with a recorded bag.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["PREFIX", "HUB_TOPIC", "SCHEMA_ENCODING", "MESSAGE_ENCODING", "ChannelSpec",
           "Frame", "channels", "link_topic", "follower_topic", "build_frame", "messages",
           "log_times", "dissipated_shares"]

#: Every channel's topic starts with this.
PREFIX = "/tcopc"
HUB_TOPIC = f"{PREFIX}/hub"
#: MCAP / Foxglove encodings of the schemas and of the messages.
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"


def link_topic(name: str) -> str:
    """Topic of the link to remote node ``name``."""
    return f"{PREFIX}/link/{name}"


def follower_topic(name: str) -> str:
    """Topic of the follower (remote node) ``name``."""
    return f"{PREFIX}/follower/{name}"


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: topic, schema name and JSON Schema (a dict)."""

    topic: str
    schema_name: str
    schema: dict

    @property
    def schema_bytes(self) -> bytes:
        """The schema as UTF-8 JSON (what MCAP and Foxglove carry)."""
        return json.dumps(self.schema, sort_keys=True).encode("utf-8")


def _number(description: str) -> dict:
    return {"type": ["number", "null"], "description": description}


def _vector(description: str, dof: int) -> dict:
    return {"type": "array", "items": {"type": ["number", "null"]}, "minItems": dof,
            "maxItems": dof, "description": description + " (one entry per DOF)"}


def _schema(title: str, description: str, properties: dict) -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, "type": "object", "properties": properties,
            "required": sorted(properties), "additionalProperties": False}


def channels(names: list[str], dof: int) -> list[ChannelSpec]:
    """Every channel of a run with remote nodes ``names`` and ``dof`` DOF, in order."""
    time = {"type": "number", "description": "hub time n·ΔT, s"}
    hub = _schema("tcopc.Hub", "The hub at one step", {
        "step": {"type": "integer", "description": "hub step n"},
        "time": time,
        "y": _vector("hub output y sent to every node (commanded velocity), m/s", dof),
        "position": _vector("hub position after the step, m", dof),
        "energy": _number("closed-loop observed energy, J (>= 0 under TCoPC)"),
        "operator_force": _vector("operator force on the hub, N", dof),
        "braked": {"type": "boolean", "description": "the controller held the hub"},
    })
    link = _schema("tcopc.Link", "One link (hub side) at one hub step", {
        "time": time,
        "force_received": _vector("the node's force as held by the hub this step, N", dof),
        "force_used": _vector("force the hub applied: u_i + alpha_i*y, N", dof),
        "alpha": _number("injected damping alpha_i, N*s/m (null while braked: infinite)"),
        "dissipated_share": _number("this link's share of the energy dissipated so far "
                                    "(null until any is dissipated)"),
        "delay_forward": _number("actual hub->node delay of the newest released sample, s"),
        "delay_backward": _number("actual node->hub delay of the newest released sample, s"),
        "lateness_forward": _number("that forward sample's actual minus target delay, s"),
        "lateness_backward": _number("that backward sample's actual minus target delay, s"),
    })
    follower = _schema("tcopc.Follower", "One follower (remote node) at one hub step", {
        "time": time,
        "position": _vector("follower position held onto the hub step, m", dof),
        "sync_error": _vector("hub position minus follower position, m", dof),
    })
    out = [ChannelSpec(HUB_TOPIC, "tcopc.Hub", hub)]
    out += [ChannelSpec(link_topic(n), "tcopc.Link", link) for n in names]
    out += [ChannelSpec(follower_topic(n), "tcopc.Follower", follower) for n in names]
    return out


@dataclass
class Frame:
    """The channels' values for N hub steps of a run with M links and ``dof`` DOF.

    Attributes
    ----------
    step : ndarray of int, shape (N,)
    time : ndarray, shape (N,)
        ``n·ΔT``, s.
    log_time : ndarray of int64, shape (N,)
        Log time of the step's messages, ns since the epoch.
    y, position, operator_force : ndarray, shape (N, dof)
        m/s, m, N.
    energy : ndarray, shape (N,)
        J. ``braked``: bool, (N,).
    force_received, force_used : ndarray, shape (N, M, dof)
        N.
    alpha, dissipated_share : ndarray, shape (N, M)
        N·s/m; fraction.
    delay, lateness : ndarray, shape (N, M, 2)
        s; ``[..., 0]`` forward, ``[..., 1]`` backward.
    follower_position, sync_error : ndarray, shape (N, M, dof)
        m.
    """

    step: np.ndarray
    time: np.ndarray
    log_time: np.ndarray
    y: np.ndarray
    position: np.ndarray
    energy: np.ndarray
    operator_force: np.ndarray
    braked: np.ndarray
    force_received: np.ndarray
    force_used: np.ndarray
    alpha: np.ndarray
    dissipated_share: np.ndarray
    delay: np.ndarray
    lateness: np.ndarray
    follower_position: np.ndarray
    sync_error: np.ndarray

    @property
    def n(self) -> int:
        return int(self.step.size)


def log_times(step: np.ndarray, dt: float, t0_epoch: float) -> np.ndarray:
    """Log times of hub steps ``step``: ``t0_epoch + n·ΔT`` in ns (int64)."""
    t0_ns = np.int64(round(float(t0_epoch) * 1e9))
    return t0_ns + np.rint(np.asarray(step, dtype=np.int64) * (float(dt) * 1e9)).astype(np.int64)


def dissipated_shares(dissipated: np.ndarray) -> np.ndarray:
    """Each link's share of the cumulative dissipated energy, (N, M); NaN while none is."""
    dissipated = np.asarray(dissipated, dtype=float)
    total = dissipated.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, dissipated / np.where(total > 0, total, 1.0), np.nan)


def build_frame(*, step, dt: float, t0_epoch: float, y, position, energy, operator_force,
                braked, force_received, force_used, alpha, dissipated, delay, lateness,
                follower_position) -> Frame:
    """A :class:`Frame` from per-step arrays (shapes as in :class:`Frame`).

    ``dissipated`` (N, M) is the cumulative dissipated energy per link (J); the shares and
    the synchronization error are computed here, the same way for the export and the live
    server. ``force_received``/``force_used`` may be given flat, (N, M·dof).
    """
    step = np.asarray(step).astype(np.int64).reshape(-1)
    n = step.size
    position = np.asarray(position, dtype=float).reshape(n, -1)
    dof = position.shape[1]
    force_received = np.asarray(force_received, dtype=float).reshape(n, -1, dof)
    m = force_received.shape[1]
    follower_position = np.asarray(follower_position, dtype=float).reshape(n, m, dof)
    return Frame(
        step=step, time=step * float(dt), log_time=log_times(step, dt, t0_epoch),
        y=np.asarray(y, dtype=float).reshape(n, dof), position=position,
        energy=np.asarray(energy, dtype=float).reshape(n),
        operator_force=np.asarray(operator_force, dtype=float).reshape(n, dof),
        braked=np.asarray(braked).reshape(n).astype(bool),
        force_received=force_received,
        force_used=np.asarray(force_used, dtype=float).reshape(n, m, dof),
        alpha=np.asarray(alpha, dtype=float).reshape(n, m),
        dissipated_share=dissipated_shares(np.asarray(dissipated).reshape(n, m)),
        delay=np.asarray(delay, dtype=float).reshape(n, m, 2),
        lateness=np.asarray(lateness, dtype=float).reshape(n, m, 2),
        follower_position=follower_position,
        sync_error=position[:, None, :] - follower_position,
    )


def _json_values(a: np.ndarray) -> list:
    """Nested lists with every non-finite value as None."""
    a = np.asarray(a, dtype=float)
    obj = a.astype(object)
    obj[~np.isfinite(a)] = None
    return obj.tolist()


def messages(frame: Frame, names: list[str]) -> Iterator[tuple[int, str, dict]]:
    """``(log_time_ns, topic, message)`` of every channel, step by step (hub first)."""
    time = frame.time.tolist()
    step = frame.step.tolist()
    log = frame.log_time.tolist()
    braked = frame.braked.tolist()
    y, pos = _json_values(frame.y), _json_values(frame.position)
    energy, op = _json_values(frame.energy), _json_values(frame.operator_force)
    fr, fu = _json_values(frame.force_received), _json_values(frame.force_used)
    alpha, share = _json_values(frame.alpha), _json_values(frame.dissipated_share)
    delay, late = _json_values(frame.delay), _json_values(frame.lateness)
    fpos, sync = _json_values(frame.follower_position), _json_values(frame.sync_error)
    links = [link_topic(n) for n in names]
    followers = [follower_topic(n) for n in names]
    for k in range(frame.n):
        t = time[k]
        yield log[k], HUB_TOPIC, {"step": step[k], "time": t, "y": y[k], "position": pos[k],
                                  "energy": energy[k], "operator_force": op[k],
                                  "braked": braked[k]}
        for i, topic in enumerate(links):
            yield log[k], topic, {
                "time": t, "force_received": fr[k][i], "force_used": fu[k][i],
                "alpha": alpha[k][i], "dissipated_share": share[k][i],
                "delay_forward": delay[k][i][0], "delay_backward": delay[k][i][1],
                "lateness_forward": late[k][i][0], "lateness_backward": late[k][i][1]}
        for i, topic in enumerate(followers):
            yield log[k], topic, {"time": t, "position": fpos[k][i], "sync_error": sync[k][i]}
