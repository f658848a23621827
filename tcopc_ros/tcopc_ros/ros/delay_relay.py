"""ROS 2 node ``delay_relay``: the network between the hub and the remote nodes.

For every link ``<name>`` it forwards ``cmd_out → cmd_in`` (forward profile)
and ``force_out → force_in`` (backward profile) as raw CDR bytes. A sample
received at ``t_send`` (s since the run start announced on ``run/info``) is
published at ``t_send + profile.delay(t_send)`` by one scheduling loop on the
monotonic clock (wait set with timeout, then a short busy wait).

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

Every sample appears in ``relay/log`` (batched rows, see topics.RELAY_LOG_FIELDS).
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
from ..wire.cdr import encode_rows
from ._rosutil import (
    Params,
    diag_array,
    diag_status,
    enter_realtime,
    percentile,
    qos,
    run_node,
    set_timer_slack,
    sleep_until,
    write_summary,
)

__all__ = ["main"]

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
        "poll_period": P.get("poll_period", 0.0005, "Check for new samples at least this often, s",
                             lower=0.00005, upper=0.1),
        "diagnostics_period": P.get("diagnostics_period", 1.0, "Diagnostics period, s",
                                    lower=0.01),
        "expected_subscribers": P.get("expected_subscribers", 1,
                                      "Announce readiness on run/ready once every cmd_in/force_in "
                                      "publisher has this many matched subscribers (node or hub, "
                                      "recorder)", lower=1, upper=100),
    }
    if not p["node_names"]:
        raise ConfigError("parameter node_names", "at least one link name", [])
    if len(set(p["node_names"])) != len(p["node_names"]):
        raise ConfigError("parameter node_names", "unique link names", p["node_names"])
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


def _body(node, stop) -> int:
    log = node.get_logger()
    p, profiles = declare_relay_params(node)
    names = p["node_names"]
    m = len(names)
    set_timer_slack()
    q = qos("stream")
    # stream index k = 2*i + direction
    subs, pubs, profs = [], [], []
    for name in names:
        fwd, bwd, _cfg = profiles[name]
        subs.append(node.create_subscription(Float64MultiArray, T.cmd_out(name), lambda _m: None,
                                             q, raw=True))
        pubs.append(node.create_publisher(Float64MultiArray, T.cmd_in(name), q))
        profs.append(fwd)
        subs.append(node.create_subscription(Float64MultiArray, T.force_out(name),
                                             lambda _m: None, q, raw=True))
        pubs.append(node.create_publisher(Float64MultiArray, T.force_in(name), q))
        profs.append(bwd)
    sub_info = node.create_subscription(String, T.RUN_INFO, lambda _m: None, qos("latched"),
                                        raw=False)
    pub_log = node.create_publisher(Float64MultiArray, T.RELAY_LOG, qos("analysis"))
    pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
    pub_ready = node.create_publisher(String, T.READY, qos("ready"))
    pub_relay_info = node.create_publisher(String, T.RELAY_INFO, qos("latched"))
    # one fault stream per (link, direction), in stream order k = 2*i + direction
    faults: list[StreamFaults | None] = []
    for i, name in enumerate(names):
        for d, direction in enumerate(DIRECTIONS):
            cfg = p["faults"][f"{name}/{direction}"]
            faults.append(StreamFaults(cfg, stream_rng(p["fault_seed"], i, d))
                          if cfg.active else None)
    fault_desc = {key: cfg.to_dict() for key, cfg in p["faults"].items() if cfg.active}
    pub_relay_info.publish(String(data=json.dumps({
        "kind": "tcopc_ros.relay", "node": node.get_name(), "node_names": names,
        "delay": {n: profiles[n][2] for n in names}, "faults": fault_desc,
        "fault_seed": p["fault_seed"], "status_codes": T.RELAY_STATUS_ALL,
        "started_epoch": time.time()})))
    expected = p["expected_subscribers"]
    ready = False
    ready_next = 0.0
    hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
    n_streams = 2 * m
    seq = [0] * n_streams
    forwarded = [0] * n_streams
    stale = [0] * n_streams
    lost = [0] * n_streams       # injected loss (status 2)
    silenced = [0] * n_streams   # injected silence window (status 3)
    last_sent = [-math.inf] * n_streams
    heap: list = []
    pending_no_t0: list = []   # (source_ns, k, payload) before run/info arrived
    rows: list = []
    lateness: list[float] = []
    lateness_all: list[float] = []
    t0: float | None = None
    counter = 0
    margin = p["spin_margin"]
    clock = time.monotonic
    log_next = clock() + p["log_period"]
    diag_next = clock() + p["diagnostics_period"]
    log.info(f"relaying {m} link(s): " + ", ".join(
        f"{n}: {json.dumps(profiles[n][2], sort_keys=True)}" for n in names))
    if fault_desc:
        log.warning(f"INJECTING FAULTS (seed {p['fault_seed']}): "
                    + json.dumps(fault_desc, sort_keys=True))
    nan = math.nan

    # t_send comes from the DDS source timestamp (epoch ns) of each sample, so the
    # relay's polling latency does not shift it; releases run on the monotonic clock.
    epoch_minus_mono = time.time() - clock()
    t0_epoch: float | None = None

    def enqueue(source_ns: int, k: int, payload: bytes) -> None:
        nonlocal counter
        t_send = source_ns * 1e-9 - t0_epoch
        target = profs[k].delay(t_send)
        fk = faults[k]
        if fk is not None:
            verdict = fk.apply(t_send, target)
            target += verdict.extra
            if verdict.status == LOST or verdict.status == SILENCED:
                if verdict.status == LOST:
                    lost[k] += 1
                    status = T.RELAY_STATUS_FAULT["lost"]
                else:
                    silenced[k] += 1
                    status = T.RELAY_STATUS_FAULT["silenced"]
                rows.append((k // 2, k % 2, seq[k], t_send, target, nan, status))
                seq[k] += 1
                return
        release = t0_epoch + t_send + target - epoch_minus_mono
        heapq.heappush(heap, (release, counter, k, seq[k], t_send, target, payload))
        seq[k] += 1
        counter += 1

    poll = p["poll_period"]
    info_since = clock()
    info_retry = 2.0
    enter_realtime(node)
    while not stop:
        # ---------------------------------------------------- releases due
        now = clock()
        while heap and heap[0][0] <= now:
            release, _c, k, s, t_send, target, payload = heapq.heappop(heap)
            if t_send > last_sent[k]:
                pubs[k].publish(payload)
                last_sent[k] = t_send
                forwarded[k] += 1
                lateness.append(now - release)
                status = 1.0
            else:
                stale[k] += 1
                status = 0.0
            rows.append((k // 2, k % 2, s, t_send, target, now - t0, status))
            now = clock()
        # -------------------------------------------------------- take new
        if t0 is None:
            msg = sub_info.handle.take_message(sub_info.msg_type, False)
            if msg is not None:
                try:
                    info = json.loads(msg[0].data)
                    t0_epoch = float(info["t0_epoch"])
                    t0 = t0_epoch - epoch_minus_mono
                    log.info(f"run start received (t0 in {t0 - clock():+.3f} s)")
                except (ValueError, KeyError, TypeError):
                    log.error("bad run/info message ignored")
                if t0 is not None:
                    for source_ns, k, payload in pending_no_t0:
                        enqueue(source_ns, k, payload)
                    pending_no_t0.clear()
            elif pending_no_t0 and clock() - info_since > info_retry:
                # The hub is running (its samples arrive) but its latched run/info has not
                # reached this reader. Seen once after this relay was restarted while the
                # hub ran: re-subscribing makes the hub's writer deliver it again.
                info_since = clock()
                log.warning(f"samples arrive but no {T.RUN_INFO} after {info_retry:g} s "
                            f"({len(pending_no_t0)} samples waiting, run/info publishers "
                            f"{sub_info.handle.get_publisher_count()}): re-subscribing")
                node.destroy_subscription(sub_info)
                sub_info = node.create_subscription(String, T.RUN_INFO, lambda _m: None,
                                                    qos("latched"), raw=False)
        for k in range(n_streams):
            handle, mtype = subs[k].handle, subs[k].msg_type
            while True:
                res = handle.take_message(mtype, True)
                if res is None:
                    break
                source_ns = res[1].get("source_timestamp") or time.time_ns()
                if t0 is None:
                    pending_no_t0.append((source_ns, k, res[0]))
                else:
                    enqueue(source_ns, k, res[0])
        now = clock()
        if not ready and now >= ready_next:
            ready_next = now + 0.02
            if all(pb.get_subscription_count() >= expected for pb in pubs) and \
                    (expected < 2 or pub_log.get_subscription_count() >= 1):
                ready = True
                pub_ready.publish(String(data=json.dumps({"role": "relay",
                                                          "node": node.get_name()})))
        if now >= log_next:
            log_next = now + p["log_period"]
            if not p["publish_log"]:
                rows = []
            elif rows and (pub_log.get_subscription_count() > 0 or len(rows) > _LOG_BACKLOG):
                # a restarted relay has rows before the recorder has matched relay/log
                # (volatile): keep them until it has, rather than publish them to nobody
                pub_log.publish(encode_rows(np.asarray(rows, dtype=float)))
                rows = []
        if now >= diag_next:
            diag_next = now + p["diagnostics_period"]
            lateness_all.extend(lateness)
            p99 = percentile(lateness, 99) * 1e3 if lateness else float("nan")
            lateness = []
            pub_diag.publish(diag_array(node, [diag_status(
                "tcopc: delay_relay", hw, 0 if (not math.isfinite(p99) or p99 <= 1.0) else 1,
                "running" if t0 is not None else "waiting for run/info",
                {"forwarded": forwarded, "stale_dropped": stale, "in_flight": len(heap),
                 "fault_lost": lost, "fault_silenced": silenced,
                 "lateness_p99_ms": p99})]))
        # ------------------------------------------ sleep to the next event
        wake = now + poll
        if heap and heap[0][0] < wake:
            wake = heap[0][0]
        sleep_until(wake, margin)
    # ------------------------------------------------------------ shutdown
    lateness_all.extend(lateness)
    if rows and p["publish_log"]:
        pub_log.publish(encode_rows(np.asarray(rows, dtype=float)))
    from rclpy.duration import Duration

    for pub in [pub_log, pub_relay_info, *pubs]:
        pub.wait_for_all_acked(Duration(seconds=1.0))
    in_flight = [0] * n_streams
    for item in heap:
        in_flight[item[2]] += 1
    lat = np.asarray(lateness_all)
    summary = {
        "node": "delay_relay", "status": "stopped", "node_names": names,
        "streams": [f"{names[k // 2]}/{'forward' if k % 2 == 0 else 'backward'}"
                    for k in range(n_streams)],
        "received": seq, "forwarded": forwarded, "stale_dropped": stale,
        "fault_lost": lost, "fault_silenced": silenced,
        "fault_dropped": [a + b for a, b in zip(lost, silenced)],
        "faults": fault_desc, "fault_seed": p["fault_seed"],
        "in_flight_at_stop": in_flight, "pending_without_t0": len(pending_no_t0),
        "lateness_p50": percentile(lat, 50), "lateness_p99": percentile(lat, 99),
        "lateness_max": float(lat.max()) if lat.size else float("nan"),
        "released": int(lat.size),
    }
    write_summary(p["summary_file"], summary)
    log.info(f"stopped: forwarded {sum(forwarded)}, stale {sum(stale)}, fault-lost "
             f"{sum(lost)}, silenced {sum(silenced)}, in flight "
             f"{sum(in_flight)}, lateness p99 {summary['lateness_p99'] * 1e3:.3f} ms")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("delay_relay", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
