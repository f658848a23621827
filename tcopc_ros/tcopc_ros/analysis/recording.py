"""Reconstruct a recorded run on the hub's time base.

The hub's time base is its step index ``n`` (time ``n·ΔT``): every ``hub/state``
field is one row per step. The other streams are placed on it through the
wall clock: ``hub/state``'s ``wall_time`` (s since the run start ``t0`` on the
hub's monotonic clock) and the recorder's timestamps converted to s since
the same start (``stamp·1e-9 − t0_epoch`` from ``run/info``). Each link
message gets the index of the hub step that was current when it was recorded
(:attr:`LinkStream.hub_step`) and :meth:`Recording.on_hub_steps` resamples a
stream onto the steps (zero-order hold: the newest message recorded by the
time the step ran).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.controller import ControllerConfig
from ..core.delay import DelayProfile
from ..errors import ConfigError
from ..wire import topics as T
from ..wire.bag.reader import BagError, RawBag, TopicData
from ..wire.cdr_bulk import DecodeError, decode_json_string, stack_f64, stack_rows
from .scenario_info import (
    delay_profiles,
    hub_parameters,
    hub_parameters_file,
    hub_parameters_info,
    scenario_source,
    speed_limit,
)

__all__ = ["LINK_KINDS", "LinkStream", "Recording", "reconstruct", "run_label", "full_scenario"]

#: Link topics per node, in data-flow order.
LINK_KINDS = ("cmd_out", "cmd_in", "force_out", "force_in")
_RELAY_INFO = getattr(T, "RELAY_INFO", "relay/info")
_TOPIC_OF = {"cmd_out": T.cmd_out, "cmd_in": T.cmd_in, "force_out": T.force_out,
             "force_in": T.force_in}


@dataclass
class LinkStream:
    """One recorded link topic.

    Attributes
    ----------
    link, kind : str
        Node (link) name and one of :data:`LINK_KINDS`.
    t : ndarray, shape (K,)
        Recorder timestamp, s since the run start.
    values : ndarray, shape (K, dof)
        Velocity (m/s, ``cmd_*``) or force (N, ``force_*``).
    hub_step : ndarray of int, shape (K,)
        Row of the hub step current at ``t`` (-1: before the first recorded step).
    malformed : int
        Messages left out (undecodable or of the wrong length).
    origin : str
        ``"topic"`` (recorded) or ``"relay/log"`` (rebuilt from the relay's rows).
    """

    link: str
    kind: str
    t: np.ndarray
    values: np.ndarray
    hub_step: np.ndarray
    malformed: int = 0
    #: where the stream comes from: the recorded topic (``"topic"``) or ``relay/log``'s
    #: values (times are then the relay's own, not the recorder's)
    origin: str = "topic"

    @property
    def count(self) -> int:
        return int(self.t.size)


@dataclass
class Recording:
    """A recorded run, decoded and placed on the hub's time base.

    Attributes
    ----------
    label : str
        Short name of the run (the run folder's name).
    source : Path
        The path that was given.
    raw : RawBag
        Storage kind, namespace, recovery details and warnings (payloads are dropped).
    info : dict
        ``run/info`` as published by the hub.
    names : list of str
        Remote node (link) names; ``m`` nodes, ``dof`` degrees of freedom.
    dt : float
        Hub period, s. ``xi`` (N·s/m), ``controller``, ``solver``: as the hub ran.
    q, weights : ndarray
        Q (M×M) and the distribution weights ``Q⁻¹1/(1ᵀQ⁻¹1)``.
    scenario_source : dict or None
        The run's scenario mapping (run/info's, else the run folder's
        scenario.yaml); ``scenario_note`` says where it came from or why it is missing.
    hub_model : tuple or None
        ``(mass, damping, stiffness)`` of the hub: the run folder's
        ``params/hub.yaml`` (what the hub ran with), else the scenario's model.
    profiles : dict
        link name → (forward, backward) delay profile from the scenario.
    speed_limit : float
        Divergence limit on the hub speed, m/s.
    state : dict
        ``hub/state`` field → (N, size) array, one row per recorded step, by step.
    steps : ndarray of int64, shape (N,)
    duplicates, malformed_state : int
        ``hub/state`` messages dropped as a repeated step / as malformed.
    relay : ndarray, shape (R, 7)
        ``relay/log`` rows (:data:`tcopc_ros.wire.topics.RELAY_LOG_FIELDS`), sorted
        by link, direction and seq. ``relay_malformed``: messages left out.
    links : dict
        link name → kind → :class:`LinkStream` (only recorded topics).
    counts : dict
        Relative topic name → messages in the bag.
    relay_info : dict or None
        The relay's ``relay/info`` (delay profiles, injected faults), when recorded
        (the last one).
    relay_infos : list of (float, dict)
        Every ``relay/info`` message (one per relay start) with its recorder
        timestamp, s since the run start, in recording order.
    relay_batch : ndarray of int64, shape (R,)
        Index of the ``relay/log`` message (in recording order) each row of
        :attr:`relay` came in; rows of a restarted relay come in later messages.
    run_dir : Path or None
        The run folder (``RUN`` for ``RUN/bag``; the bag's folder otherwise).
    diagnostics : list of dict
        Every status the tcopc nodes of this run put on ``/diagnostics`` (``time`` s since
        the run start, ``name``, ``hardware_id``, ``level``, ``message``, ``values``): the
        hub's final status, intrusions, divergence.
    followers : dict
        link name → ``(t, velocity, position)`` from the node's ``follower_state`` (when
        its command was sent, s since the run start; (K, dof) m/s and m after the node
        handled it); links whose follower does not publish it are absent.
    """

    label: str
    source: Path
    raw: RawBag
    info: dict
    names: list[str]
    m: int
    dof: int
    dt: float
    xi: float
    controller: str
    solver: str
    q: np.ndarray
    weights: np.ndarray
    scenario_source: dict | None
    scenario_note: str
    scenario_dir: Path | None
    hub_model: tuple[float, float, float] | None
    profiles: dict[str, tuple[DelayProfile, DelayProfile]]
    speed_limit: float
    state: dict[str, np.ndarray]
    steps: np.ndarray
    duplicates: int
    malformed_state: int
    relay: np.ndarray
    relay_malformed: int
    links: dict[str, dict[str, LinkStream]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    relay_info: dict | None = None
    relay_infos: list[tuple[float, dict]] = field(default_factory=list)
    relay_batch: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    run_dir: Path | None = None
    diagnostics: list[dict] = field(default_factory=list)
    followers: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: values per link message (``run/info`` ``messages.width``: dof, or dof + 1 with the
    #: energy element of tdpn / wave)
    width: int = 0
    #: link name → ``(t, command, force, energy_received, energy_sent)`` from the node's
    #: ``port_state`` (t: the command's release, s since the run start; (K, dof) arrays of
    #: the follower's commanded velocity and the node's force; (K,) energy elements, J)
    ports: dict[str, tuple] = field(default_factory=dict)
    #: per link wave impedance, N*s/m (``run/info`` ``messages.wave_impedance``; wave only)
    wave_impedance: np.ndarray | None = None
    #: tdpn's reserve E_0 at each end of a channel, J (``run/info`` ``messages.tdpn_reserve``)
    tdpn_reserve: float = 0.0

    @property
    def ported(self) -> bool:
        """The run's messages carry an energy element (tdpn, wave)."""
        return self.width > self.dof

    @property
    def n(self) -> int:
        """Recorded hub steps."""
        return int(self.steps.size)

    @property
    def time(self) -> np.ndarray:
        """Hub time ``n·ΔT`` of each recorded step, s."""
        return self.steps * self.dt

    @property
    def wall(self) -> np.ndarray:
        """Wall time at which each step ran, s since the run start."""
        return self.state["wall_time"][:, 0]

    def info_number(self, key: str) -> float | None:
        """The number ``run/info`` recorded under ``key`` (None: absent or not a number)."""
        value = self.info.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        return float(value)

    def info_limit(self, key: str) -> float | None:
        """A limit or bound the hub ran with, from ``run/info`` (None: 0, i.e. none, or not
        recorded)."""
        value = self.info_number(key)
        return value if value is not None and value > 0 else None

    @property
    def steps_planned(self) -> int:
        planned = int(self.info.get("steps") or 0)
        return planned if planned > 0 else self.n

    def stream(self, link: str, kind: str) -> LinkStream | None:
        return self.links.get(link, {}).get(kind)

    def follower_on_hub_steps(self) -> tuple[np.ndarray, np.ndarray]:
        """(velocity, position) of every follower on the hub steps, (N, M, dof).

        Zero-order hold by time (the follower is at rest, 0, before its first command);
        NaN for a link without ``follower_state``.
        """
        vel = np.full((self.n, self.m, self.dof), np.nan)
        pos = np.full((self.n, self.m, self.dof), np.nan)
        for i, name in enumerate(self.names):
            if name not in self.followers:
                continue
            t, v, x = self.followers[name]
            idx = np.searchsorted(t, self.wall + self.same_time, side="right") - 1
            have = idx >= 0
            vel[:, i] = pos[:, i] = 0.0
            vel[have, i], pos[have, i] = v[idx[have]], x[idx[have]]
        return vel, pos

    @property
    def same_time(self) -> float:
        """Times closer than this (1 % of a step) count as simultaneous when a stream is held
        onto the hub's steps (recorder stamps are whole ns, epoch times float64), s."""
        return 0.01 * self.dt

    def on_hub_steps(self, stream: LinkStream) -> np.ndarray:
        """Zero-order hold of a link stream onto the hub steps, (N, dof) (NaN before the first).

        A message stamped at a step's own time (within :attr:`same_time`) is that step's.
        """
        idx = np.searchsorted(stream.t, self.wall + self.same_time, side="right") - 1
        out = np.full((self.n, self.dof), np.nan)
        have = idx >= 0
        out[have] = stream.values[idx[have]]
        return out


def run_label(source: str | Path) -> str:
    """Name of a run from its path: the run folder (``RUN/bag`` → ``RUN``)."""
    p = Path(source).resolve()
    if p.is_file():
        p = p.parent
    if p.name == "bag" and p.parent.name:
        p = p.parent
    return p.name or "run"


def _require(info: dict, key: str, shown: str):
    if key not in info:
        raise BagError(f"{shown}: run/info lacks the field '{key}'")
    return info[key]


def full_scenario(rec: Recording):
    """The run's :class:`~tcopc_ros.scenario.Scenario` with the hub's own settings applied.

    Builds the models (imports python-control). Raises ConfigError when the
    scenario is unknown, invalid or does not match the recording's nodes.
    """
    from ..scenario import parse_scenario, replace_scenario

    if rec.scenario_source is None:
        raise ConfigError("scenario", "a scenario in run/info or scenario.yaml next to the bag",
                          f"<{rec.scenario_note}>")
    sc = parse_scenario(rec.scenario_source, base_dir=rec.scenario_dir)
    if sc.node_names != rec.names or sc.dof != rec.dof:
        raise ConfigError("scenario.nodes", f"the recorded nodes {rec.names} (dof {rec.dof})",
                          f"<{sc.node_names} (dof {sc.dof})>")
    bounds = sc.controller.alpha_max
    policy = rec.info.get("bound_policy") or getattr(sc.controller, "bound_policy", "carry")
    cfg = ControllerConfig.build(rec.controller, rec.solver, rec.q, rec.m, rec.xi,
                                 None if np.all(np.isinf(bounds)) else bounds,
                                 bound_policy=policy,
                                 hub_index=str(rec.info.get("hub_index") or "none"),
                                 wave_impedance=rec.wave_impedance,
                                 tdpn_reserve=rec.tdpn_reserve,
                                 force_max=sc.controller.force_max,
                                 energy_reserve=sc.controller.energy_reserve,
                                 reserve_power=sc.controller.reserve_power,
                                 model_error_bound=_info_number(
                                     rec, "model_error_bound", sc.controller.model_error_bound),
                                 tank_capacity=_info_number(
                                     rec, "tank_capacity", sc.controller.tank_capacity))
    return replace_scenario(sc, dt=rec.dt, duration=rec.n * rec.dt, xi=rec.xi, controller=cfg,
                            device_force_max=_info_number(rec, "device_force_max",
                                                          sc.device_force_max))


def _info_number(rec: Recording, key: str, default: float) -> float:
    """A hub parameter of ``run/info`` (what the hub ran with, e.g. after ``--set``; 0 means
    none: ``inf`` for the limits, 0 for the bound), else ``default`` (older bags)."""
    value = rec.info_number(key)
    if value is None:
        return default
    if key == "model_error_bound":
        return value
    return value if value > 0 else math.inf


def reconstruct(raw: RawBag, source: str | Path, label: str | None = None) -> Recording:
    """Decode a bag's topics into a :class:`Recording`.

    Raises
    ------
    BagError
        ``run/info`` or ``hub/state`` missing, undecodable or inconsistent.
    """
    shown = str(source)
    topics = raw.topics
    present = ", ".join(sorted(topics)) or "none"
    for needed in (T.RUN_INFO, T.HUB_STATE):
        if needed not in topics or topics[needed].count == 0:
            what = "missing topic" if needed not in topics else "no messages on topic"
            raise BagError(f"{shown}: {what} {needed} (topics in the bag: {present})")
    try:
        info = decode_json_string(topics[T.RUN_INFO].payload(-1))
    except DecodeError as exc:
        raise BagError(f"{shown}: run/info is not a valid run description ({exc})") from None
    names = _require(info, "node_names", shown)
    if not isinstance(names, list) or not names or not all(isinstance(x, str) for x in names):
        raise BagError(f"{shown}: run/info node_names is not a list of names: {names!r}")
    m = len(names)
    try:
        dof = int(_require(info, "dof", shown))
        dt = float(info["dt"]) if "dt" in info else 1.0 / float(_require(info, "rate", shown))
        xi = float(_require(info, "xi", shown))
        controller = str(_require(info, "controller", shown))
        solver = str(_require(info, "solver", shown))
        t0_epoch = float(_require(info, "t0_epoch", shown))
    except (TypeError, ValueError) as exc:
        raise BagError(f"{shown}: run/info has a bad value ({exc})") from None
    if dof < 1 or not (math.isfinite(dt) and dt > 0):
        raise BagError(f"{shown}: run/info has dof {dof} and dt {dt}")
    q_raw = info.get("q") or [1.0] * m
    try:
        q_arr = np.asarray(q_raw, dtype=float)
        cfg = ControllerConfig.build(controller, solver,
                                     q_arr.reshape(m, m) if q_arr.size == m * m else q_arr, m, xi)
    except (ConfigError, ValueError) as exc:
        raise BagError(f"{shown}: run/info controller settings are invalid ({exc})") from None

    fields = _state_fields(info, m, dof)
    state, steps, duplicates, malformed = _decode_state(topics[T.HUB_STATE], m, dof, shown,
                                                        fields)
    relay, relay_bad, relay_batch = _decode_relay(topics.get(T.RELAY_LOG),
                                                  _relay_width(info, dof))

    run_dir = raw.path if raw.path.is_dir() else raw.path.parent
    if run_dir.name == "bag":
        run_dir = run_dir.parent
    source_map, note, base_dir = scenario_source(info, run_dir)

    rec = Recording(
        label=label or run_label(source), source=Path(source),
        raw=RawBag(raw.path, raw.storage, raw.namespace, {}, raw.message_count, raw.recovered,
                   list(raw.warnings)),
        info=info, names=list(names), m=m, dof=dof, dt=dt, xi=xi, controller=controller,
        solver=solver, q=cfg.q, weights=cfg.weights, scenario_source=source_map,
        scenario_note=note, scenario_dir=base_dir,
        hub_model=(hub_parameters_info(info) or hub_parameters_file(run_dir)
                   or hub_parameters(source_map)),
        profiles=delay_profiles(source_map, list(names), base_dir),
        speed_limit=speed_limit(source_map, info),
        state=state, steps=steps, duplicates=duplicates, malformed_state=malformed,
        relay=relay, relay_malformed=relay_bad,
        counts={name: td.count for name, td in topics.items()},
        relay_batch=relay_batch, run_dir=run_dir, width=_message_width(info, dof))
    if controller == "wave":
        rec.wave_impedance = _wave_impedance(info, m)
    if controller == "tdpn":
        try:
            rec.tdpn_reserve = float((info.get("messages") or {}).get("tdpn_reserve", 0.0))
        except (TypeError, ValueError, AttributeError):
            rec.tdpn_reserve = 0.0
    t0_ns = np.int64(round(t0_epoch * 1e9))
    relay_td = topics.get(_RELAY_INFO)
    if relay_td is not None and relay_td.count:
        bad = 0
        for k in range(relay_td.count):
            try:
                rec.relay_infos.append((float((relay_td.stamps[k] - t0_ns) * 1e-9),
                                        decode_json_string(relay_td.payload(k))))
            except DecodeError:
                bad += 1
        if bad:
            rec.raw.warnings.append(f"{bad} relay/info message(s) not valid JSON (ignored)")
        if rec.relay_infos:
            rec.relay_info = rec.relay_infos[-1][1]
    wall = rec.wall
    for name in names:
        for kind in LINK_KINDS:
            td = topics.get(_TOPIC_OF[kind](name))
            if td is None and kind == "cmd_out":
                # command fan-out: the hub sent one hub/cmd_out for every link
                td = topics.get(T.HUB_CMD)
            if td is None:
                continue
            values, ok = stack_f64(td.payloads, rec.width)
            values = values[:, :dof]     # without the energy element (tdpn, wave)
            t = (td.stamps[ok] - t0_ns) * 1e-9
            hub_step = np.searchsorted(wall, t, side="right") - 1
            rec.links.setdefault(name, {})[kind] = LinkStream(
                name, kind, t, values, hub_step, int(ok.size - ok.sum()))
    _links_from_relay_log(rec)
    for name in names:
        td = topics.get(T.follower_state(name))
        if td is not None and td.count:
            rows, _msg, _bad = stack_rows(td.payloads, len(T.follower_state_fields(dof)))
            rows = rows[np.argsort(rows[:, 0], kind="stable")]
            rec.followers[name] = (rows[:, 0] - t0_epoch, rows[:, 1:1 + dof], rows[:, 1 + dof:])
        td = topics.get(T.port_state(name))
        if td is not None and td.count:
            rows, _msg, _bad = stack_rows(td.payloads, len(T.port_state_fields(dof)))
            rows = rows[np.argsort(rows[:, 0], kind="stable")]
            rec.ports[name] = (rows[:, 0] - t0_epoch, rows[:, 1:1 + dof],
                               rows[:, 1 + dof:1 + 2 * dof], rows[:, 1 + 2 * dof],
                               rows[:, 2 + 2 * dof])
    rec.diagnostics = _tcopc_statuses(topics.get(T.DIAGNOSTICS), t0_ns, raw.namespace)
    return rec


def _tcopc_statuses(td: TopicData | None, t0_ns, namespace: str) -> list[dict]:
    """Every tcopc node's status on /diagnostics of this run's namespace, in order."""
    if td is None or td.count == 0:
        return []
    from ..wire.bag.writer import typestore

    store = typestore()
    prefix = namespace.rstrip("/") + "/"
    out = []
    for k in range(td.count):
        try:
            msg = store.deserialize_cdr(td.payload(k), T.DIAGNOSTIC_ARRAY)
        except Exception:  # noqa: BLE001 - a malformed diagnostics message is skipped
            continue
        for st in msg.status:
            if not st.name.startswith("tcopc:"):
                continue
            if namespace and not st.hardware_id.startswith(prefix):
                continue  # another network's node on the same domain
            out.append({"time": float((td.stamps[k] - t0_ns) * 1e-9), "name": st.name,
                        "hardware_id": st.hardware_id, "level": int(st.level[0])
                        if isinstance(st.level, (bytes, bytearray)) else int(st.level),
                        "message": st.message,
                        "values": {kv.key: kv.value for kv in st.values}})
    return out


def _message_width(info: dict, dof: int) -> int:
    """Values per link message (run/info's ``messages.width``; dof in older recordings)."""
    try:
        width = int((info.get("messages") or {}).get("width") or dof)
    except (TypeError, ValueError, AttributeError):
        return dof
    return width if width in (dof, dof + 1) else dof


def _wave_impedance(info: dict, m: int) -> np.ndarray:
    """Per-link wave impedance of a wave run (run/info; the default 10 N*s/m)."""
    try:
        values = [float(b) for b in (info.get("messages") or {}).get("wave_impedance") or []]
    except (TypeError, ValueError, AttributeError):
        values = []
    values = values or [10.0]
    return np.asarray(values * m if len(values) == 1 else values[:m], dtype=float)


def _relay_width(info: dict, dof: int) -> int:
    """Columns of this run's relay/log rows (run/info's list; 7 in older recordings)."""
    fields = info.get("relay_log_fields")
    if isinstance(fields, list) and len(fields) >= len(T.RELAY_LOG_FIELDS):
        return len(fields)
    return len(T.RELAY_LOG_FIELDS)


def _links_from_relay_log(rec: Recording) -> None:
    """Rebuild the link topics the recorder did not record from ``relay/log``'s values.

    Forward rows are ``cmd_out`` at their send time and, when forwarded, ``cmd_in`` at
    their release time; backward rows are ``force_out`` and ``force_in`` alike. The times
    are the relay's (source timestamps and release times, s since the run start) rather
    than the recorder's reception times; :attr:`LinkStream.origin` says so.
    """
    base = len(T.RELAY_LOG_FIELDS)
    if rec.relay.shape[1] < base + rec.dof or rec.relay.shape[0] == 0:
        return
    relay = rec.relay
    forwarded = relay[:, 6] == T.RELAY_STATUS["forwarded"]
    for i, name in enumerate(rec.names):
        have = rec.links.get(name, {})
        for direction, out_kind, in_kind in ((T.RELAY_FORWARD, "cmd_out", "cmd_in"),
                                             (T.RELAY_BACKWARD, "force_out", "force_in")):
            sel = (relay[:, 0] == i) & (relay[:, 1] == direction)
            for kind, rows, tcol in ((out_kind, sel, 3), (in_kind, sel & forwarded, 5)):
                if kind in have:
                    continue
                part = relay[rows]
                part = part[np.argsort(part[:, tcol], kind="stable")]
                values = part[:, base:base + rec.dof]
                good = np.all(np.isfinite(values), axis=1)
                t = part[good, tcol]
                rec.links.setdefault(name, {})[kind] = LinkStream(
                    name, kind, t, values[good], np.searchsorted(rec.wall, t, side="right") - 1,
                    int((~good).sum()), origin=T.RELAY_LOG)


def _state_fields(info: dict, m: int, dof: int) -> list | None:
    """The hub/state layout the run used (run/info's ``state_fields``), if it is readable."""
    fields = info.get("state_fields")
    try:
        pairs = [(str(name), int(size)) for name, size in fields]
    except (TypeError, ValueError):
        return None
    known = dict(T.state_fields(m, dof))
    # the fields the analysis needs must be there with this run's sizes
    needed = ("step", "time", "wall_time", "output", "forces_received", "alpha", "energy")
    if not all(dict(pairs).get(k) == known[k] for k in needed):
        return None
    return pairs


def _decode_state(td: TopicData, m: int, dof: int, shown: str, fields: list | None = None):
    size = sum(s for _, s in fields) if fields else T.state_size(m, dof)
    values, _message, malformed = stack_rows(td.payloads, size)
    if values.shape[0] == 0:
        raise BagError(f"{shown}: no hub/state message matches the layout of run/info "
                       f"({size} values for {m} nodes, dof {dof})")
    step_col = values[:, 0]
    if not np.all(np.isfinite(step_col)):
        keep = np.isfinite(step_col)
        malformed += int((~keep).sum())
        values = values[keep]
        step_col = values[:, 0]
    order = np.argsort(step_col, kind="stable")
    values = values[order]
    steps = values[:, 0].astype(np.int64)
    first = np.ones(steps.size, dtype=bool)
    first[1:] = steps[1:] != steps[:-1]
    duplicates = int((~first).sum())
    values, steps = values[first], steps[first]
    return T.decode_state(values, m, dof, fields), steps, duplicates, malformed


def _decode_relay(td: TopicData | None,
                  ncols: int = len(T.RELAY_LOG_FIELDS)) -> tuple[np.ndarray, int, np.ndarray]:
    """relay/log rows sorted by link, direction, seq; malformed messages; message index."""
    if td is None or td.count == 0:
        return np.zeros((0, ncols)), 0, np.zeros(0, dtype=np.int64)
    relay, batches, bad = stack_rows(td.payloads, ncols)
    if relay.size:
        order = np.lexsort((batches, relay[:, 2], relay[:, 1], relay[:, 0]))
        relay, batches = relay[order], batches[order]
    return relay, bad, batches
