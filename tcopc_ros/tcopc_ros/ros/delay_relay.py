"""ROS 2 node ``delay_relay``: the network between the hub and the remote nodes.

For every link ``<name>`` it forwards ``cmd_out → cmd_in`` (forward profile)
and ``force_out → force_in`` (backward profile) as raw CDR bytes. A sample
received at ``t_send`` (s since the run start announced on ``run/info``) is
published at ``t_send + profile.delay(t_send)`` by one scheduling loop on the
monotonic clock. The loop sleeps until the next release, or, when none is near, in ``poll``
on the subscriptions' eventfds (:class:`~tcopc_ros.ros.rcl_io.Waiter`), so it wakes for a
new sample or a release and for nothing else.

Only samples from the expected publishers are relayed: ``cmd_out`` from the hub,
``force_out`` from the link's follower (by node name, pinned at the run start, see
:class:`~tcopc_ros.ros.graph_guard.SourceGuard`); others are counted as ``foreign``,
and every unexpected publisher on a link topic is reported as an intrusion.

Ordering policy (the same as the offline simulator's ``DelayLine``): samples
leave in release-time order; a sample whose release comes after a *newer*
sample of the same link and direction has already been released is stale: it is
dropped and counted, never delivered. With the paper's profiles (delay slope
below 1) no sample is ever stale, so order is kept exactly.

Injected faults (core/faults.py), per link and direction, from the parameters
``fault.<link>.<forward|backward>.<key>`` (keys: ``loss``, ``ge``, ``jitter``,
``jitter_std``, ``spikes``, ``silence``; see :data:`tcopc_ros.core.faults.PARAM_KEYS`)
and ``fault.seed``: a sample lost by the loss model or a silence window is not
queued and appears in ``relay/log`` at once with status 2 (lost) or 3 (silenced)
and ``t_release`` NaN; jitter and spikes add to its ``target_delay``. With
newest-wins, a jittered or spiked sample overtaken by a newer one is dropped
as stale (status 0). The profiles and faults are published once on the latched
``relay/info`` (JSON) so a recording names the faults it was made with.

Every sample appears in ``relay/log`` (batched rows, see
:func:`tcopc_ros.wire.topics.relay_log_fields`), with its values, so a recording without
the link topics still holds every sample.
"""

from __future__ import annotations

import heapq
import json
import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, String

from ..core.delay import delay_profile_from_config
from ..core.faults import (
    DIRECTIONS,
    LOST,
    PARAM_KEYS,
    SILENCED,
    FaultConfig,
    StreamFaults,
    stream_faults_from_params,
    stream_rng,
)
from ..errors import ConfigError
from ..wire import topics as T
from ..wire.cdr import DecodeError, decode_values, encode_rows
from ..wire.run_info import relay_run_info
from .diagnostics import (
    LoopLogger,
    Throttle,
    cpu_s,
    diag_array,
    diag_status,
    percentile,
    write_summary,
)
from .graph_guard import SourceGuard
from .lifecycle import run_node
from .parameters import Params
from .qos import qos
from .rcl_io import RawReader, Waiter
from .scheduling import enter_realtime, set_timer_slack, sleep_until

__all__ = ["main", "declare_relay_params", "RelayRun"]

_DELAY_KEYS = (("type", "constant", "Profile: constant, sinusoid or trace"),
               ("round_trip", 0.0, "constant: round-trip delay, s"),
               ("a", 0.0, "sinusoid: mean round trip a, s"),
               ("amplitude", 0.25, "sinusoid: relative amplitude"),
               ("omega", 20.0, "sinusoid: angular frequency, rad/s"),
               ("split", 0.5, "Forward share of the round trip (0..1)"),
               ("file", "", "trace: CSV of time,round-trip delay"))


#: relay/log rows kept while relay/log has no subscriber yet (~3 s of 3 links at 1 kHz)
_LOG_BACKLOG = 20_000


def declare_fault_params(P: Params, names: list[str]) -> tuple[int, dict[str, FaultConfig]]:
    """Declare ``fault.seed`` and ``fault.<link>.<direction>.<key>``; validated configs.

    Returns
    -------
    seed : int
        Seed of the fault generators (one independent stream per link and direction).
    faults : dict
        ``{"<link>/<direction>": FaultConfig}`` for every link and direction.
    """
    seed = P.get("fault.seed", 0, "Seed of the injected faults' random generators",
                 lower=0, upper=2**31 - 1)
    out: dict[str, FaultConfig] = {}
    for name in names:
        for direction in DIRECTIONS:
            values = {}
            for key, default, desc in PARAM_KEYS:
                kind = "double_array" if isinstance(default, list) else float
                values[key] = P.get(f"fault.{name}.{direction}.{key}", default,
                                    f"{name} {direction}: {desc}", kind=kind,
                                    lower=0.0 if kind is float else None,
                                    upper=(1.0 if key == "loss" else 1e7)
                                    if kind is float else None)
            out[f"{name}/{direction}"] = stream_faults_from_params(
                values, f"parameter fault.{name}.{direction}")
    return seed, out


def declare_relay_params(node) -> tuple[dict, dict]:
    P = Params(node)
    p = {
        "node_names": P.get("node_names", [], "Link names, in order", kind="string_array"),
        "summary_file": P.get("summary_file", "", "Write a JSON summary here at exit"),
        "log_period": P.get("log_period", 0.05, "Publish relay/log batches this often, s",
                            lower=0.001, upper=10.0),
        "publish_log": P.get("publish_log", True, "Publish relay/log"),
        "spin_margin": P.get("spin_margin", 0.0, "Busy-wait this long before a release, s",
                             lower=0.0, upper=0.01),
        "time_base": P.get("time_base", "source", "Send time of a sample: 'source' (its "
                           "publication timestamp: needs the hosts' clocks synchronized) or "
                           "'reception' (when it reached the relay: needs no synchronized "
                           "clock, adds the transport latency to the injected delay)",
                           choices=("source", "reception")),
        "release_window": P.get("release_window", 0.0002, "Releases are grouped on a grid of this "
                                "period (a sample leaves at most this late, never early), s; "
                                "0: every release on its own wake-up", lower=0.0, upper=0.01),
        "poll_period": P.get("poll_period", 0.01, "Before the run starts, check for run/info "
                             "this often, s (a sample wakes the relay at once)",
                             lower=0.00005, upper=0.1),
        "diagnostics_period": P.get("diagnostics_period", 1.0, "Diagnostics period, s",
                                    lower=0.01),
        "dof": P.get("dof", 1, "Degrees of freedom: values per sample (relay/log columns)",
                     lower=1, upper=64),
        "hub_name": P.get("hub_name", "hub", "Node name of the hub: the only trusted publisher "
                          "of cmd_out"),
        "follower_names": P.get("follower_names", [], "Node names of the followers, per link: "
                                "the trusted publishers of force_out (default: the link names)",
                                kind="string_array"),
        "command_fanout": P.get("command_fanout", False, "Take the hub's commands once from "
                                "hub/cmd_out and relay each on every link (the hub's "
                                "command_fanout); false: one link/<n>/cmd_out per link"),
        "expected_subscribers": P.get("expected_subscribers", 1,
                                      "Announce readiness on run/ready once every cmd_in/force_in "
                                      "publisher has this many matched subscribers (node or hub, "
                                      "recorder)", lower=1, upper=100),
    }
    if not p["node_names"]:
        raise ConfigError("parameter node_names", "at least one link name", [])
    if len(set(p["node_names"])) != len(p["node_names"]):
        raise ConfigError("parameter node_names", "unique link names", p["node_names"])
    p["follower_names"] = p["follower_names"] or list(p["node_names"])
    if len(p["follower_names"]) != len(p["node_names"]):
        raise ConfigError("parameter follower_names", f"{len(p['node_names'])} node names "
                          "(one per link)", p["follower_names"])
    profiles = {}
    for name in p["node_names"]:
        cfg = {}
        for key, default, desc in _DELAY_KEYS:
            value = P.get(f"delay.{name}.{key}", default, f"{name}: {desc}")
            if key == "file" and not value:
                continue
            cfg[key] = value
        # only the keys of the chosen type matter; the core validates them
        field = f"parameter delay.{name}"
        profiles[name] = (delay_profile_from_config(cfg, "forward", field),
                          delay_profile_from_config(cfg, "backward", field), cfg)
    p["fault_seed"], p["faults"] = declare_fault_params(P, p["node_names"])
    return p, profiles


class RelayRun:
    """The relay's endpoints, schedule and counters; :meth:`loop` runs it until stopped.

    Streams are numbered ``k = 2*i + direction`` (link ``i``; 0 forward, 1 backward).
    """

    def __init__(self, node, stop) -> None:
        self.node, self.stop, self.log = node, stop, LoopLogger(node.get_logger())
        p, profiles = declare_relay_params(node)
        self.p, self.profiles = p, profiles
        names = self.names = p["node_names"]
        m = self.m = len(names)
        self.dof = p["dof"]
        #: send times from the relay's own reception clock (no synchronized clocks needed)
        self.reception = p["time_base"] == "reception"
        self.hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
        pub_q, sub_q = qos("stream"), qos("stream_reader")
        self.fanout = p["command_fanout"]
        # one publisher and profile per stream k; one subscription per input topic, with the
        # streams its samples go to (with fan-out hub/cmd_out feeds every forward stream)
        self.pubs, self.profs = [], []
        inputs: list[tuple[str, list[int]]] = []
        for i, name in enumerate(names):
            fwd, bwd, _cfg = profiles[name]
            self.pubs += [node.create_publisher(Float64MultiArray, T.cmd_in(name), pub_q),
                          node.create_publisher(Float64MultiArray, T.force_in(name), pub_q)]
            self.profs += [fwd, bwd]
            if not self.fanout:
                inputs.append((T.cmd_out(name), [2 * i]))
            inputs.append((T.force_out(name), [2 * i + 1]))
        if self.fanout:
            inputs.append((T.HUB_CMD, [2 * i for i in range(m)]))
        self.in_topics = [topic for topic, _ in inputs]
        self.targets = [targets for _, targets in inputs]
        self.subs = [node.create_subscription(Float64MultiArray, topic, lambda _m: None, sub_q,
                                              raw=True) for topic in self.in_topics]
        self.readers = [RawReader(sub) for sub in self.subs]
        self.waiter = Waiter(node, self.subs)
        self.sub_info = self._subscribe_info()
        self.pub_log = node.create_publisher(Float64MultiArray, T.RELAY_LOG, qos("analysis"))
        self.pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
        self.pub_ready = node.create_publisher(String, T.READY, qos("ready"))
        self.pub_relay_info = node.create_publisher(String, T.RELAY_INFO, qos("latched"))
        self.guard = SourceGuard(node, self._watched_topics(), self._on_intrusion)
        # one fault stream per (link, direction), in stream order k = 2*i + direction
        self.faults: list[StreamFaults | None] = []
        for i, name in enumerate(names):
            for d, direction in enumerate(DIRECTIONS):
                cfg = p["faults"][f"{name}/{direction}"]
                self.faults.append(StreamFaults(cfg, stream_rng(p["fault_seed"], i, d))
                                   if cfg.active else None)
        self.fault_desc = {key: cfg.to_dict() for key, cfg in p["faults"].items() if cfg.active}
        n_streams = self.n_streams = 2 * m
        self.seq = [0] * n_streams
        self.forwarded = [0] * n_streams
        self.stale = [0] * n_streams
        self.lost = [0] * n_streams       # injected loss (status 2)
        self.silenced = [0] * n_streams   # injected silence window (status 3)
        self.foreign = [0] * n_streams    # samples from an unexpected publisher (not relayed)
        self.last_sent = [-math.inf] * n_streams
        self.heap: list = []
        self.pending_no_t0: list = []   # (source_ns, k, payload) before run/info arrived
        self.rows: list = []
        self.lateness: list[float] = []
        self.lateness_all: list[float] = []
        self.lateness_max, self.lateness_max_at = -math.inf, None
        self.t0: float | None = None
        self.t0_epoch: float | None = None
        self.counter = 0
        self.cpu_at_ready: float | None = None
        self.throttle = Throttle(1.0)
        self.nan_values = (math.nan,) * self.dof
        # Blind sleeps (not woken by arrivals) only as long as the shortest delay allows:
        # a sample that arrives meanwhile must still leave on time.
        shortest = min(float(np.min(prof.delays(np.linspace(0.0, 60.0, 601))))
                       for prof in self.profs)
        self.take_period = min(0.005, max(p["release_window"], 1e-4, 0.5 * shortest))

    # ----------------------------------------------------------------- set-up
    def _subscribe_info(self):
        return self.node.create_subscription(String, T.RUN_INFO, lambda _m: None,
                                             qos("latched"), raw=False)

    def _watched_topics(self):
        me, hub, followers = self.node.get_name(), self.p["hub_name"], self.p["follower_names"]
        for i, name in enumerate(self.names):
            if not self.fanout:
                yield T.cmd_out(name), i, [("", hub)]
            yield T.force_out(name), i, [("", followers[i])]
            yield T.cmd_in(name), i, [("", me)]
            yield T.force_in(name), i, [("", me)]
        if self.fanout:
            yield T.HUB_CMD, -1, [("", hub)]

    def _on_intrusion(self, event) -> None:
        self.log.error(f"INTRUSION: {event.describe()}")

    def announce(self) -> None:
        """Latch ``relay/info``: the delay profiles and injected faults (again after a restart)."""
        p = self.p
        self.pub_relay_info.publish(String(data=json.dumps(relay_run_info(
            self.names, self.dof, {n: self.profiles[n][2] for n in self.names},
            self.fault_desc, p["fault_seed"], time.time(), node=self.node.get_name()))))
        self.log.info(f"relaying {self.m} link(s): " + ", ".join(
            f"{n}: {json.dumps(self.profiles[n][2], sort_keys=True)}" for n in self.names))
        if self.fault_desc:
            self.log.warning(f"INJECTING FAULTS (seed {p['fault_seed']}): "
                             + json.dumps(self.fault_desc, sort_keys=True))

    # --------------------------------------------------------------- samples
    def _values(self, payload: bytes) -> tuple:
        """The sample's values for relay/log (NaN when it is not dof numbers)."""
        try:
            values = decode_values(payload)
        except DecodeError:
            return self.nan_values
        return tuple(values) if len(values) == self.dof else self.nan_values

    def enqueue(self, source_ns: int, k: int, payload: bytes, values: tuple | None = None) -> None:
        """Schedule one received sample on stream ``k`` (or log its injected loss);
        ``values``: the payload's, when already decoded."""
        t_send = source_ns * 1e-9 - self.t0_epoch
        target = self.profs[k].delay(t_send)
        if values is None:
            values = self._values(payload)
        fk = self.faults[k]
        seq = self.seq[k]
        self.seq[k] = seq + 1
        if fk is not None:
            verdict = fk.apply(t_send, target)
            target += verdict.extra
            if verdict.status == LOST or verdict.status == SILENCED:
                if verdict.status == LOST:
                    self.lost[k] += 1
                    status = T.RELAY_STATUS_FAULT["lost"]
                else:
                    self.silenced[k] += 1
                    status = T.RELAY_STATUS_FAULT["silenced"]
                self.rows.append((k // 2, k % 2, seq, t_send, target, math.nan, status, *values))
                return
        release = self.t0 + t_send + target
        heapq.heappush(self.heap, (release, self.counter, k, seq, t_send, target, payload,
                                   values))
        self.counter += 1

    def release_due(self, now: float, clock) -> float:
        """Publish every sample whose release time has come; the time after."""
        heap, last_sent, rows, t0 = self.heap, self.last_sent, self.rows, self.t0
        while heap and heap[0][0] <= now:
            release, _c, k, s, t_send, target, payload, values = heapq.heappop(heap)
            if t_send > last_sent[k]:
                self.pubs[k].publish(payload)
                last_sent[k] = t_send
                self.forwarded[k] += 1
                self.lateness.append(now - release)
                status = 1.0
            else:
                self.stale[k] += 1
                status = 0.0
            rows.append((k // 2, k % 2, s, t_send, target, now - t0, status, *values))
            now = clock()
        return now

    def take(self, inputs) -> None:
        """Take everything queued on the given inputs (indices of :attr:`subs`), each sample
        onto every stream of its input (samples of unexpected publishers are counted and
        dropped)."""
        guard, readers, topics, targets = self.guard, self.readers, self.in_topics, self.targets
        for j in inputs:
            reader, streams = readers[j], targets[j]
            while True:
                got = reader.take()
                if got is None:
                    break
                payload, source_ns, gid = got
                if self.reception:
                    source_ns = reader.last_received_ns
                who = guard.refusal(topics[j], gid, reader.last_received_ns)
                if who is not None:
                    for k in streams:
                        self.foreign[k] += 1
                    n = self.throttle(f"foreign{j}{who[:4]}")
                    if n is not None:
                        self.log.warning(f"{topics[j]}: sample from {who} not relayed"
                                         + (f" (+{n} more)" if n else ""))
                    continue
                source_ns = source_ns or time.time_ns()
                if self.t0 is None:
                    self.pending_no_t0 += [(source_ns, k, payload) for k in streams]
                elif len(streams) == 1:
                    self.enqueue(source_ns, streams[0], payload)
                else:
                    values = self._values(payload)   # decoded once for every link
                    for k in streams:
                        self.enqueue(source_ns, k, payload, values)

    # ------------------------------------------------------------ housekeeping
    def check_info(self, clock, epoch_minus_mono: float) -> None:
        """Take ``run/info`` (the run start) when it arrives; re-subscribe if it is late."""
        msg = self.sub_info.handle.take_message(self.sub_info.msg_type, False)
        if msg is not None:
            try:
                info = json.loads(msg[0].data)
                self.t0_epoch = float(info["t0_epoch"])
                if self.p["time_base"] == "reception":
                    # the run start on this host's clock: when run/info arrived plus the
                    # hub's own lead time (no assumption about the hub's clock)
                    arrived = (msg[1].get("received_timestamp") or time.time_ns()) * 1e-9
                    lead = self.t0_epoch - float(info.get("announced_epoch", self.t0_epoch))
                    self.t0_epoch = arrived + lead
                self.t0 = self.t0_epoch - epoch_minus_mono
                self.log.info(f"run start received (t0 in {self.t0 - clock():+.3f} s)")
            except (ValueError, KeyError, TypeError):
                self.log.error("bad run/info message ignored")
            if self.t0 is not None:
                self.guard.pin()
                for source_ns, k, payload in self.pending_no_t0:
                    self.enqueue(source_ns, k, payload)
                self.pending_no_t0.clear()
        elif self.pending_no_t0 and clock() - self.info_since > 2.0:
            # The hub is running (its samples arrive) but its latched run/info has not
            # reached this reader. Seen once after this relay was restarted while the
            # hub ran: re-subscribing makes the hub's writer deliver it again.
            self.info_since = clock()
            self.log.warning(f"samples arrive but no {T.RUN_INFO} after 2 s "
                             f"({len(self.pending_no_t0)} samples waiting, run/info publishers "
                             f"{self.sub_info.handle.get_publisher_count()}): re-subscribing")
            self.node.destroy_subscription(self.sub_info)
            self.sub_info = self._subscribe_info()

    def publish_log(self, force: bool = False) -> None:
        """Publish the ``relay/log`` rows gathered so far (kept while nobody listens)."""
        if not self.p["publish_log"]:
            self.rows = []
        elif self.rows and (force or self.pub_log.get_subscription_count() > 0
                            or len(self.rows) > _LOG_BACKLOG):
            # a restarted relay has rows before the recorder has matched relay/log
            # (volatile): keep them until it has, rather than publish them to nobody
            self.pub_log.publish(encode_rows(np.asarray(self.rows, dtype=float)))
            self.rows = []

    def _merge_lateness(self) -> None:
        """Move the lateness of the last diagnostics period into the run's list."""
        if self.lateness:
            worst = max(self.lateness)
            if worst > self.lateness_max:
                # by when the worst release had happened (within a diagnostics period)
                self.lateness_max, self.lateness_max_at = worst, time.monotonic()
        self.lateness_all.extend(self.lateness)

    def publish_diag(self) -> None:
        self._merge_lateness()
        p99 = percentile(self.lateness, 99) * 1e3 if self.lateness else float("nan")
        self.lateness = []
        intrusions = self.guard.intrusions
        level = 2 if intrusions else 0 if (not math.isfinite(p99) or p99 <= 1.0) else 1
        message = ("waiting for run/info" if self.t0 is None else "running") + (
            f"; INTRUSION: {intrusions[-1].describe()}" if intrusions else "")
        self.pub_diag.publish(diag_array(self.node, [diag_status(
            "tcopc: delay_relay", self.hw, level, message,
            {"forwarded": self.forwarded, "stale_dropped": self.stale,
             "in_flight": len(self.heap), "fault_lost": self.lost,
             "fault_silenced": self.silenced, "foreign": self.foreign,
             "intrusions_per_link": self.guard.intruders_per_link(self.m),
             "lateness_p99_ms": p99})]))

    # ------------------------------------------------------------------ loop
    def loop(self) -> None:
        p, stop, clock = self.p, self.stop, time.monotonic
        # t_send comes from the DDS source timestamp (epoch ns) of each sample, so the
        # relay's own latency does not shift it; releases run on the monotonic clock.
        epoch_minus_mono = time.time() - clock()
        expected = p["expected_subscribers"]
        ready, ready_next = False, 0.0
        log_next = clock() + p["log_period"]
        diag_next = clock() + p["diagnostics_period"]
        self.info_since = clock()
        margin, poll, window = p["spin_margin"], p["poll_period"], p["release_window"]
        take_period = self.take_period
        waiter, heap = self.waiter, self.heap
        all_inputs = range(len(self.subs))
        enter_realtime(self.node)
        while not stop:
            now = self.release_due(clock(), clock)
            if self.t0 is None:
                self.check_info(clock, epoch_minus_mono)
            self.take(waiter.ready_now())
            now = self.release_due(clock(), clock)
            if not ready and now >= ready_next:
                ready_next = now + 0.02
                # both sides matched: every writer sees its reader(s) and every reader its
                # writer (over UDP a reader may match its writer well after the writer
                # matched it: a node's first second of forces was lost that way)
                if all(pb.get_subscription_count() >= expected for pb in self.pubs) and \
                        all(sb.handle.get_publisher_count() >= 1 for sb in self.subs) and \
                        (expected < 2 or self.pub_log.get_subscription_count() >= 1):
                    ready = True
                    self.pub_ready.publish(String(data=json.dumps(
                        {"role": "relay", "node": self.node.get_name()})))
                    self.cpu_at_ready = cpu_s()
                    self.log.info("ready: every link topic matched on both sides")
            if now >= log_next:
                log_next = now + p["log_period"]
                self.publish_log()
            if now >= diag_next:
                diag_next = now + p["diagnostics_period"]
                self.publish_diag()
            if self.t0 is not None:
                self.guard.poll(now)
            # -------------------------------------- sleep to the next event
            # Releases are grouped on a grid of release_window s (one wake-up releases all
            # that fell due in the slot); new samples are taken at every wake-up, and at
            # least every take_period s, before any of them can fall due.
            if self.t0 is None:
                for k in waiter.wait(poll):     # samples before run/info wait in a list
                    self.take((k,))
                continue
            if not heap:
                for k in waiter.wait(0.05):     # nothing scheduled: sleep until a sample
                    self.take((k,))
                continue
            wake = heap[0][0]
            if window > 0.0:
                wake = math.ceil((wake - self.t0) / window) * window + self.t0
            sleep_until(min(wake, clock() + take_period), margin)
        if self.t0 is None:
            self.take(all_inputs)

    def finish(self) -> int:
        """Flush the log, wait for acknowledgements, write the summary."""
        self._merge_lateness()
        if self.rows and self.p["publish_log"]:
            self.publish_log(force=True)
        from rclpy.duration import Duration

        for pub in [self.pub_log, self.pub_relay_info, *self.pubs]:
            pub.wait_for_all_acked(Duration(seconds=1.0))
        self.waiter.close()
        for r in self.readers:
            r.close()
        names, n_streams = self.names, self.n_streams
        in_flight = [0] * n_streams
        for item in self.heap:
            in_flight[item[2]] += 1
        lat = np.asarray(self.lateness_all)
        summary = {
            "node": "delay_relay", "status": "stopped", "node_names": names,
            "streams": [f"{names[k // 2]}/{'forward' if k % 2 == 0 else 'backward'}"
                        for k in range(n_streams)],
            "received": self.seq, "forwarded": self.forwarded, "stale_dropped": self.stale,
            "fault_lost": self.lost, "fault_silenced": self.silenced,
            "fault_dropped": [a + b for a, b in zip(self.lost, self.silenced)],
            "foreign": self.foreign, "intrusions": self.guard.report(),
            "faults": self.fault_desc, "fault_seed": self.p["fault_seed"],
            "in_flight_at_stop": in_flight, "pending_without_t0": len(self.pending_no_t0),
            "lateness_p50": percentile(lat, 50), "lateness_p99": percentile(lat, 99),
            "lateness_max": float(lat.max()) if lat.size else float("nan"),
            "lateness_max_by_monotonic": self.lateness_max_at,
            "released": int(lat.size), "cpu_at_ready_s": self.cpu_at_ready,
        }
        write_summary(self.p["summary_file"], summary)
        self.log.info(f"stopped: forwarded {sum(self.forwarded)}, stale {sum(self.stale)}, "
                      f"fault-lost {sum(self.lost)}, silenced {sum(self.silenced)}, foreign "
                      f"{sum(self.foreign)}, in flight {sum(in_flight)}, lateness p99 "
                      f"{summary['lateness_p99'] * 1e3:.3f} ms")
        return 0


def _body(node, stop) -> int:
    set_timer_slack()
    relay = RelayRun(node, stop)
    relay.announce()
    relay.loop()
    return relay.finish()


def main(argv: list[str] | None = None) -> int:
    return run_node("delay_relay", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
