"""``tcopc_monitor --foxglove``: the viewer channels of a running network, served live.

The monitor's :class:`~tcopc_ros.ros.monitor.RunView` hands what it receives
(``run/info``, ``hub/state`` rows, ``relay/log`` rows, the followers' ``follower_state``
rows) to a :class:`LiveViewer`, which serves the channels of :mod:`tcopc_ros.wire.viewer`
(the same topics, schemas and fields as the ``viewer.mcap`` export) over the Foxglove
WebSocket protocol with ``foxglove-sdk``: bound to 127.0.0.1 by default, no client
publishing, no services, no parameters (read-only).

A hub step is sent once the rows of every source (each link's relay stream in both
directions, each follower) covering its wall time have arrived (they come in batches,
every ~50 ms), so the delays and follower positions at a step are the ones the analysis of
the recording holds onto it. A source that is silent, or whose rows reach the monitor late,
delays a step by at most :attr:`LiveViewer.hold` seconds of hub time, after which the step
goes out with the newest values known and is counted in :attr:`LiveViewer.sent_uncovered`:
only those steps can differ from the recording. No rclpy here.
"""

from __future__ import annotations

import bisect
import json
from typing import Any

import numpy as np

from ..wire import viewer as V

__all__ = ["LiveViewer", "DEFAULT_PORT", "DEFAULT_HOST"]

DEFAULT_HOST = "127.0.0.1"
#: The ``hub/state`` fields the channels are made of.
_STATE_FIELDS = {"step", "wall_time", "output", "position", "energy", "operator_force", "braked",
                 "forces_received", "forces_modified", "alpha", "dissipated"}
DEFAULT_PORT = 8765


def _free_port(host: str, port: int) -> int:
    """``port`` if it can be bound on ``host`` (0: a free one); OSError if it cannot."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.bind((host, port))
        return int(sock.getsockname()[1])


class _Held:
    """The newest value of one source at increasing query times (zero-order hold)."""

    def __init__(self, width: int, rest: float = np.nan) -> None:
        self.times: list[float] = []
        self.values: list[np.ndarray] = []
        self.current = np.full(width, np.nan)
        #: the value before the first one, once the source has sent anything (a follower
        #: is at rest, 0, before its first command; a delay is unknown, NaN)
        self.rest = np.full(width, rest)
        self.latest = -np.inf          # newest time received
        self.seen = False
        self.consumed = False

    def add(self, t: float, value: np.ndarray) -> None:
        k = bisect.bisect_right(self.times, t)
        self.times.insert(k, t)
        self.values.insert(k, np.asarray(value, dtype=float))
        self.latest = max(self.latest, t)
        self.seen = True

    def at(self, t: float) -> np.ndarray:
        """The newest value with time ≤ ``t`` (the pending ones up to it are consumed)."""
        k = bisect.bisect_right(self.times, t)
        if k:
            self.current = self.values[k - 1]
            self.consumed = True
            del self.times[:k], self.values[:k]
        if not self.consumed and self.seen:
            return self.rest
        return self.current


class LiveViewer:
    """A Foxglove WebSocket server with the run's viewer channels.

    Parameters
    ----------
    host : str
        Address to bind (default 127.0.0.1: this machine only).
    port : int
        TCP port (0: any free one; :attr:`port` tells which). It is checked at once; the
        server starts when the run's ``run/info`` arrives.
    hold : float
        Longest a hub step waits for the relay's and followers' rows, s (hub wall time).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 hold: float = 0.25) -> None:
        import foxglove

        self._fx = foxglove
        self.hold = hold
        self.context = foxglove.Context()
        self.host = host
        self._port = _free_port(host, port)
        #: started once the run's channels exist (see :meth:`_start`)
        self.server: Any = None
        self.channels: dict[str, Any] = {}
        self.layout: tuple | None = None
        #: hub steps sent so far
        self.sent = 0
        #: of those, steps sent before every source's rows covering them had arrived (by the
        #: hold, at the end, or while a source had sent nothing yet — a follower that never
        #: publishes makes every step count): the only steps whose delays or follower
        #: positions may differ from the recording's
        self.sent_uncovered = 0
        self._pending: list[dict[str, np.ndarray]] = []
        self._newest_wall, self._first_wall = -np.inf, np.inf
        self._encode = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode

    @property
    def port(self) -> int:
        return int(self.server.port) if self.server is not None else self._port

    def _start(self) -> None:
        """Start the server after the channels exist: a client then gets them all in its
        first advertisement (a channel created while a client is connected can, with
        foxglove-sdk 0.30.3, refuse a subscription sent right after its advertisement:
        "Unknown channel ID")."""
        if self.server is None:
            self.server = self._fx.start_server(
                name="tcopc_monitor", host=self.host, port=self._port, capabilities=[],
                context=self.context, message_backlog_size=1 << 16)

    @property
    def pending(self) -> int:
        """Hub steps received and not sent yet (waiting for the rows covering them)."""
        return len(self._pending)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # ------------------------------------------------------------------ inputs
    def on_info(self, info: dict) -> None:
        """A run's ``run/info``: (re)create the channels for its nodes."""
        names = [str(n) for n in info.get("node_names") or []]
        dof = int(info.get("dof") or 1)
        dt = float(info["dt"]) if info.get("dt") else 1.0 / float(info.get("rate") or 1.0)
        layout = (tuple(names), dof, dt, float(info.get("t0_epoch") or 0.0))
        if layout == self.layout:
            return
        for channel in self.channels.values():
            channel.close()
        self.layout = layout
        self.channels = {}
        for spec in V.channels(names, dof):
            schema = self._fx.Schema(name=spec.schema_name, encoding=V.SCHEMA_ENCODING,
                                     data=spec.schema_bytes)
            self.channels[spec.topic] = self._fx.Channel(
                spec.topic, schema=schema, message_encoding=V.MESSAGE_ENCODING,
                context=self.context)
        m = len(names)
        self._relay = {(i, d): _Held(2) for i in range(m) for d in (0, 1)}
        self._followers = {i: _Held(dof, rest=0.0) for i in range(m)}
        self._pending = []
        self._newest_wall, self._first_wall = -np.inf, np.inf
        self._start()

    def on_relay(self, link: np.ndarray, direction: np.ndarray, t_send: np.ndarray,
                 target: np.ndarray, t_release: np.ndarray) -> None:
        """Forwarded ``relay/log`` samples: link index, direction (0/1), times (s)."""
        if self.layout is None:
            return
        for i, d, ts, tg, tr in zip(link, direction, t_send, target, t_release):
            held = self._relay.get((int(i), int(d)))
            if held is not None and np.isfinite(tr):
                actual = tr - ts
                held.add(float(tr), np.array([actual, actual - tg]))

    def on_follower(self, link: int, t: np.ndarray, position: np.ndarray) -> None:
        """``follower_state`` rows of link ``link``: command times (s since the run start)
        and positions (K, dof), m."""
        if self.layout is None or link not in self._followers:
            return
        for tk, xk in zip(t, position):
            self._followers[link].add(float(tk), xk)

    def on_state(self, rows: dict[str, np.ndarray]) -> None:
        """``hub/state`` rows (field → (N, size)), in any order; sent when covered."""
        if self.layout is None or not _STATE_FIELDS <= rows.keys():
            return                        # a layout without the fields the channels need
        n = rows["wall_time"].shape[0]
        for k in range(n):
            self._pending.append({name: v[k] for name, v in rows.items()})
        self._newest_wall = max(self._newest_wall, float(np.max(rows["wall_time"][:, 0])))
        self._first_wall = min(self._first_wall, float(np.min(rows["wall_time"][:, 0])))
        self.flush()

    # ------------------------------------------------------------------ output
    def _covered(self, strict: bool = False) -> float:
        """Hub wall time before which every source has sent all its rows, s.

        A source that has sent nothing yet (its ``latest`` is -inf) covers nothing: it holds
        every step back until the hub is :attr:`hold` past its first step, and from then on
        is taken as one that does not publish (a follower without ``follower_state``) —
        unless ``strict``, the coverage a step must have not to count in
        :attr:`sent_uncovered` (the silent source's first rows may still come)."""
        keep_unseen = strict or self._newest_wall - self._first_wall <= self.hold
        sources = (*self._relay.values(), *self._followers.values())
        return min((h.latest for h in sources if h.seen or keep_unseen), default=np.inf)

    def flush(self, everything: bool = False) -> int:
        """Send the pending steps that are covered (``everything``: all); return how many."""
        if not self._pending or self.layout is None:
            return 0
        names, dof, dt, t0_epoch = self.layout
        self._pending.sort(key=lambda r: r["step"][0])
        same = 0.01 * dt
        # a step is covered when every source has a row later than the step's own time
        # (rows come in time order per source; within ``same`` counts as the step's own)
        limit = max(self._covered() - same, self._newest_wall - self.hold)
        covered = self._covered(strict=True) - same
        ready = self._pending if everything else \
            [r for r in self._pending if r["wall_time"][0] < limit]
        if not ready:
            return 0
        self._pending = [] if everything else \
            [r for r in self._pending if r["wall_time"][0] >= limit]
        self.sent_uncovered += sum(1 for r in ready if not r["wall_time"][0] < covered)
        m = len(names)
        delay = np.full((len(ready), m, 2), np.nan)
        late = np.full((len(ready), m, 2), np.nan)
        follower = np.full((len(ready), m, dof), np.nan)
        for k, r in enumerate(ready):
            w = float(r["wall_time"][0]) + same
            for (i, d), held in self._relay.items():
                delay[k, i, d], late[k, i, d] = held.at(w)
            for i, held in self._followers.items():
                follower[k, i] = held.at(w)

        wanted = {topic for topic, channel in self.channels.items() if channel.has_sinks()}
        if not wanted:                   # nobody is watching: nothing to encode
            self.sent += len(ready)
            return len(ready)

        def col(name: str) -> np.ndarray:
            return np.stack([r[name] for r in ready])

        frame = V.build_frame(
            step=col("step")[:, 0], dt=dt, t0_epoch=t0_epoch, y=col("output"),
            position=col("position"), energy=col("energy")[:, 0],
            operator_force=col("operator_force"), braked=col("braked")[:, 0] != 0.0,
            force_received=col("forces_received"), force_used=col("forces_modified"),
            alpha=col("alpha"), dissipated=col("dissipated"), delay=delay, lateness=late,
            follower_position=follower)
        for log_time, topic, message in V.messages(frame, list(names)):
            if topic in wanted:
                self.channels[topic].log(self._encode(message).encode("utf-8"),
                                         log_time=log_time)
        self.sent += frame.n
        return frame.n

    def close(self) -> None:
        """Send what is pending and stop the server."""
        try:
            self.flush(everything=True)
        finally:
            if self.server is not None:
                self.server.stop()
