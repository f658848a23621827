"""ROS 2 node ``hub_node``: the hub model, observer and distributed controller at a fixed rate.

Each tick ``n`` (deadline ``t0 + n/rate`` on the monotonic clock):

1. take every force that arrived on ``link/<name>/force_in`` (raw CDR); the newest
   valid one per link is this step's sample, otherwise NaN (the core holds the
   previous value); bad samples are counted and logged (throttled);
2. :meth:`HubCore.step` with the operator force of step ``n``;
3. publish ``y`` on every ``link/<name>/cmd_out`` and the step's state on ``hub/state``.

The accounting uses the step index only, never the wall clock. See docs/ros.md.
"""

from __future__ import annotations

import json
import math
import socket
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, String

from ..core.controller import BOUND_POLICIES, CONTROLLERS, SOLVERS
from ..wire import topics as T
from ..wire.cdr import encode_f64
from ..wire.hub_driver import HubDriver
from ..wire.samples import read_sample
from ._rosutil import (
    Params,
    Throttle,
    diag_array,
    diag_status,
    enter_realtime,
    percentile,
    qos,
    run_node,
    set_timer_slack,
    sleep_until,
    take_raw,
    write_summary,
)

__all__ = ["main"]


def declare_hub_params(node) -> dict:
    P = Params(node)
    p = {}
    p["node_names"] = P.get("node_names", [], "Remote node (link) names, in order",
                            kind="string_array")
    p["dof"] = P.get("dof", 1, "Degrees of freedom of velocity/force", lower=1, upper=64)
    p["rate"] = P.get("rate", 1000.0, "Hub step rate, Hz (dt = 1/rate)", lower=1e-3, upper=1e5)
    p["duration"] = P.get("duration", 0.0, "Run length, s (0: until stopped)", lower=0.0)
    p["hub_mass"] = P.get("hub_mass", 0.5, "Hub mass m, kg", lower=1e-12,
                          upper=1e12)
    p["hub_damping"] = P.get("hub_damping", 15.0, "Hub damping b, N*s/m", lower=0.0)
    p["hub_stiffness"] = P.get("hub_stiffness", 1.0, "Hub stiffness k, N/m", lower=0.0)
    p["xi"] = P.get("xi", 15.0, "Hub passivity index used by the observer, N*s/m", lower=0.0)
    p["controller"] = P.get("controller", "tcopc", "Stabilizer", choices=CONTROLLERS)
    p["solver"] = P.get("solver", "exact", "Damping solver", choices=SOLVERS)
    p["q"] = P.get("q", [], "Weighting matrix Q, row-major MxM (or M diagonal entries)",
                   kind="double_array")
    p["alpha_max"] = P.get("alpha_max", [], "Damping bound per link, N*s/m (0 = unbounded)",
                           kind="double_array")
    p["bound_policy"] = P.get("bound_policy", "carry", "How damping bounds apply",
                              choices=BOUND_POLICIES)
    p["input_source"] = P.get("input_source", "scenario",
                              "Operator force: scenario input or the hub/operator_force topic",
                              choices=("scenario", "topic"))
    p["input_type"] = P.get("input_type", "impulse", "Operator input kind",
                            choices=("impulse", "sine", "trace"))
    p["input_magnitude"] = P.get("input_magnitude", 1.0, "Impulse magnitude, N*s")
    p["input_time"] = P.get("input_time", 0.0, "Impulse time, s", lower=0.0)
    p["input_gain"] = P.get("input_gain", 20.0, "Sine-sum gain, N")
    p["input_omegas"] = P.get("input_omegas", [math.pi, 0.5 * math.pi],
                              "Sine-sum angular frequencies, rad/s", kind="double_array")
    p["input_file"] = P.get("input_file", "", "CSV trace of time,force (input_type trace)")
    p["speed_limit"] = P.get("speed_limit", 1000.0, "Divergence: hub speed limit, m/s",
                             lower=0.0)
    p["force_limit"] = P.get("force_limit", 1e9, "Received forces above this (N) are rejected",
                             lower=0.0)
    p["wait_for_graph"] = P.get("wait_for_graph", True,
                                "Start only when relay, nodes (and recorder) are connected")
    p["wait_for_recorder"] = P.get("wait_for_recorder", False,
                                   "Also wait for a subscriber of hub/state and relay/log")
    p["wait_for_link_recorder"] = P.get("wait_for_link_recorder", False,
                                        "Also wait for a second subscriber (the recorder) on "
                                        "every cmd/force topic")
    p["wait_for_ready"] = P.get("wait_for_ready", True,
                                "Also wait for run/ready from the relay and every remote node "
                                "(their publishers matched)")
    p["graph_timeout"] = P.get("graph_timeout", 60.0, "Give up waiting for the graph after, s",
                               lower=0.0)
    p["start_delay"] = P.get("start_delay", 0.3, "Delay between graph complete and step 0, s",
                             lower=0.0, upper=60.0)
    p["spin_margin"] = P.get("spin_margin", 0.0,
                             "Busy-wait this long before each deadline, s", lower=0.0, upper=0.01)
    p["diagnostics_period"] = P.get("diagnostics_period", 1.0, "Diagnostics period, s",
                                    lower=0.01)
    p["max_lag"] = P.get("max_lag", 0.02, "When a tick is this late (s), re-anchor the schedule "
                         "instead of catching up with a burst of steps", lower=0.0, upper=10.0)
    p["drain_time"] = P.get("drain_time", 0.5, "After the last step keep taking (and counting) "
                            "forces still in flight for this long, s", lower=0.0, upper=60.0)
    p["fault_energy_offset"] = P.get("fault_energy_offset", 0.0, "TEST ONLY: add this (J) to the "
                                     "reported energy from fault_after on (a lying hub, for "
                                     "testing the analysis tool); the control is unaffected")
    p["fault_after"] = P.get("fault_after", 0.0, "TEST ONLY: time of the reporting fault, s",
                             lower=0.0)
    p["summary_file"] = P.get("summary_file", "", "Write a JSON summary here at exit")
    p["scenario_name"] = P.get("scenario_name", "custom", "Scenario name (for run/info)")
    p["scenario_json"] = P.get("scenario_json", "{}", "Scenario source as JSON (for run/info)")
    return p


def _body(node, stop) -> int:
    log = node.get_logger()
    p = declare_hub_params(node)
    driver = HubDriver(p)
    names, m, dof = driver.names, driver.m, driver.dof
    period = driver.dt
    steps = int(round(p["duration"] * p["rate"])) if p["duration"] > 0 else sys.maxsize
    set_timer_slack()

    pub_cmd = [node.create_publisher(Float64MultiArray, T.cmd_out(n), qos("stream"))
               for n in names]
    sub_force = [node.create_subscription(Float64MultiArray, T.force_in(n), lambda _m: None,
                                          qos("stream"), raw=True) for n in names]
    sub_op = None
    if p["input_source"] == "topic":
        sub_op = node.create_subscription(Float64MultiArray, T.OPERATOR_FORCE, lambda _m: None,
                                          qos("stream"), raw=True)
    pub_state = node.create_publisher(Float64MultiArray, T.HUB_STATE, qos("analysis"))
    pub_info = node.create_publisher(String, T.RUN_INFO, qos("latched"))
    pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
    sub_ready = node.create_subscription(String, T.READY, lambda _m: None, qos("ready_reader"))
    ready: set[str] = set()
    hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"

    # ------------------------------------------------------------ graph wait
    if p["wait_for_graph"]:
        deadline = time.monotonic() + p["graph_timeout"]
        log.info(f"waiting for the network: {m} link(s) {', '.join(names)}")
        missing = ["?"]
        while not stop:
            while True:
                res = sub_ready.handle.take_message(sub_ready.msg_type, False)
                if res is None:
                    break
                try:
                    who = json.loads(res[0].data)
                    ready.add("relay" if who.get("role") == "relay" else str(who.get("link")))
                except (ValueError, AttributeError):
                    pass
            missing = _missing(node, p, names, pub_cmd, sub_force, pub_state)
            if p["wait_for_ready"]:
                missing += [f"{T.READY} from {w}" for w in ["relay", *names] if w not in ready]
            if not missing:
                break
            if time.monotonic() > deadline:
                log.error(f"network not connected after {p['graph_timeout']:g} s; missing: "
                          + ", ".join(missing))
                _final_diag(node, pub_diag, hw, 2, "network not connected", {})
                return 3
            time.sleep(0.02)
        if stop:
            return 0
        log.info("network connected")

    t0 = time.monotonic() + p["start_delay"]
    t0_epoch = time.time() + p["start_delay"]
    info = {
        "kind": "tcopc_ros.run", "scenario_name": p["scenario_name"],
        "scenario": json.loads(p["scenario_json"]), "node_names": names, "dof": dof,
        "rate": p["rate"], "dt": period, "steps": steps if steps != sys.maxsize else 0,
        "controller": p["controller"], "solver": p["solver"], "q": p["q"], "xi": p["xi"],
        "hub_mass": p["hub_mass"], "hub_damping": p["hub_damping"],
        "hub_stiffness": p["hub_stiffness"], "alpha_max": p["alpha_max"],
        "bound_policy": p["bound_policy"],
        "force_limit": p["force_limit"], "speed_limit": p["speed_limit"],
        "t0_monotonic": t0, "t0_epoch": t0_epoch, "host": socket.gethostname(),
        "state_fields": T.state_fields(m, dof), "relay_log_fields": list(T.RELAY_LOG_FIELDS),
        "namespace": node.get_namespace(),
    }
    pub_info.publish(String(data=json.dumps(info)))

    throttle = Throttle(1.0)
    no_sample = [math.nan] * dof       # a NaN row: no new sample, the core holds the last
    rows = [no_sample] * m
    received = [0] * m
    fresh = [0.0] * m
    op_force = [0.0] * dof
    n_max = steps if steps != sys.maxsize else 0
    wake = np.zeros(min(steps, 10_000_000)) if n_max else np.zeros(0)
    work = np.zeros_like(wake)
    lateness_window: list[float] = []
    margin = p["spin_margin"]
    force_limit = p["force_limit"]
    diag_next = t0 + p["diagnostics_period"]
    progress_next = t0 + 5.0
    n = 0
    status = "running"
    overruns = 0
    slips = 0
    slipped = 0.0
    max_lag = p["max_lag"]
    t_start = t0
    clock = time.monotonic
    enter_realtime(node)
    log.info(f"running {p['controller']} at {p['rate']:g} Hz for "
             + (f"{steps} steps" if n_max else "until stopped"))
    while n < steps:
        if stop:
            status = "stopped"
            break
        deadline = t0 + n * period
        now = sleep_until(deadline, margin)
        if now - deadline > period:
            overruns += 1
            if now - deadline > max_lag:
                # far behind (the process was starved): re-anchor the schedule instead of
                # running a burst of back-to-back steps; the step index (the hub's own
                # time) is unaffected, the slip is counted and visible in wall_time.
                slips += 1
                slipped += now - deadline
                t0 += now - deadline
                deadline = now
        # 1. inputs
        for i in range(m):
            sub = sub_force[i]
            got = None
            while True:
                raw = take_raw(sub)
                if raw is None:
                    break
                vals, why = read_sample(raw, dof, force_limit)
                received[i] += 1
                if why is None:
                    got = vals
                else:
                    driver.rejected[i] += 1
                    k = throttle(f"rej{i}")
                    if k is not None:
                        log.warning(f"link {names[i]}: rejected force: {why}"
                                    + (f" (+{k} more)" if k else ""))
            if got is None:
                rows[i] = no_sample
                fresh[i] = 0.0
            else:
                rows[i] = got
                fresh[i] = 1.0
        if sub_op is not None:
            while True:
                raw = take_raw(sub_op)
                if raw is None:
                    break
                vals, _why = read_sample(raw, dof, force_limit)
                if vals is not None:
                    op_force = vals
        # 2. step
        state = driver.step_rows(n, rows, fresh, now - t_start,
                                 op_force if sub_op is not None else None)
        # 3. outputs
        payload = encode_f64(driver.last.output)
        for pub in pub_cmd:
            pub.publish(payload)
        pub_state.publish(encode_f64(state))
        if n < wake.size:
            wake[n] = now - t_start
            work[n] = clock() - now
        lateness_window.append(now - deadline)
        n += 1
        if driver.diverged:
            status = "diverged"
            log.error(f"DIVERGED at step {driver.diverged_step} (t = "
                      f"{driver.diverged_step * period:.3f} s): |y| = "
                      f"{float(np.abs(driver.last.output).max()):.3g} m/s, energy = "
                      f"{driver.last.energy:.3g} J; stopping the hub")
            break
        if now >= diag_next:
            diag_next += p["diagnostics_period"]
            _publish_diag(node, pub_diag, hw, driver, n, "running", lateness_window, overruns)
            lateness_window = []
        if now >= progress_next:
            progress_next += 5.0
            log.info(f"step {n}/{n_max or '-'} energy {driver.last.energy:.4g} J "
                     f"|y| {float(np.abs(driver.last.output).max()):.3g} m/s")
    else:
        status = "completed"

    t_end = clock() - t_start
    drain_end = clock() + p["drain_time"]
    after = [0] * m
    while clock() < drain_end and not stop:
        for i in range(m):
            while take_raw(sub_force[i]) is not None:
                after[i] += 1
        time.sleep(0.005)
    for pub in [pub_state, *pub_cmd]:
        pub.wait_for_all_acked(_duration(2.0))
    level = {"completed": 0, "stopped": 1, "diverged": 2}[status]
    _publish_diag(node, pub_diag, hw, driver, n, status, lateness_window, overruns, level)
    ticks = wake[:min(n, wake.size)]
    periods = np.diff(ticks) if ticks.size > 1 else np.zeros(0)
    summary = {
        "node": "hub", "status": status, "steps": n, "steps_planned": n_max,
        "diverged": driver.diverged, "diverged_step": driver.diverged_step,
        "rate": p["rate"], "wall_duration": t_end,
        "ticks_per_s": (ticks.size - 1) / (ticks[-1] - ticks[0]) if ticks.size > 1 else 0.0,
        "period_p50": percentile(periods, 50), "period_p99": percentile(periods, 99),
        "period_max": float(periods.max()) if periods.size else float("nan"),
        "lateness_p99": percentile(ticks - np.arange(ticks.size) * period, 99),
        "overruns": overruns, "slips": slips, "slipped_s": slipped,
        "work_p50": percentile(work[:ticks.size], 50),
        "work_p99": percentile(work[:ticks.size], 99),
        "work_max": float(work[:ticks.size].max()) if ticks.size else float("nan"),
        "sleep_overshoot_p99": percentile(np.diff(ticks) - work[:ticks.size - 1], 99)
        if ticks.size > 1 else float("nan"), "node_names": names,
        "sent_per_link": n, "received_per_link": received, "received_after_end": after,
        "fresh_per_link": list(driver.fresh_count),
        "rejected_per_link": list(driver.rejected),
        "energy_final": float(driver.last.energy) if driver.last is not None else 0.0,
        "energy_min": float(driver.min_energy) if driver.last is not None else 0.0,
        "controller": p["controller"],
    }
    write_summary(p["summary_file"], summary)
    msg = (f"{status}: {n} steps, {summary['ticks_per_s']:.1f} ticks/s, period p99 "
           f"{summary['period_p99'] * 1e3:.3f} ms, min energy {summary['energy_min']:.4g} J")
    (log.error if status == "diverged" else log.info)(msg)
    time.sleep(0.2)  # let /diagnostics reach late subscribers
    return 0


def _duration(s: float):
    from rclpy.duration import Duration

    return Duration(seconds=s)


def _missing(node, p, names, pub_cmd, sub_force, pub_state) -> list[str]:
    miss = []
    need = 2 if (p["wait_for_recorder"] and p["wait_for_link_recorder"]) else 1
    for i, n in enumerate(names):
        if pub_cmd[i].get_subscription_count() < need:
            miss.append(f"{T.cmd_out(n)} (relay)")
        if node.count_subscribers(T.cmd_in(n)) < need or node.count_publishers(T.cmd_in(n)) < 1:
            miss.append(f"{T.cmd_in(n)} (relay->{n})")
        if node.count_subscribers(T.force_out(n)) < need or \
                node.count_publishers(T.force_out(n)) < 1:
            miss.append(f"{T.force_out(n)} ({n}->relay)")
        if sub_force[i].handle.get_publisher_count() < 1 or \
                node.count_subscribers(T.force_in(n)) < need:
            miss.append(f"{T.force_in(n)} (relay)")
    if p["wait_for_recorder"]:
        if pub_state.get_subscription_count() < 1:
            miss.append(f"{T.HUB_STATE} (recorder)")
        if node.count_subscribers(T.RELAY_LOG) < 1 or node.count_publishers(T.RELAY_LOG) < 1:
            miss.append(f"{T.RELAY_LOG} (relay->recorder)")
        if node.count_subscribers(T.RUN_INFO) < 1:
            miss.append(f"{T.RUN_INFO} (recorder)")
    return miss


def _publish_diag(node, pub, hw, driver, n, status, lateness, overruns, level=None) -> None:
    if level is None:
        level = 0
        if sum(driver.rejected) > 0 or overruns > 0:
            level = 1
    st = driver.last
    values = {
        "status": status, "step": n,
        "energy": float(st.energy) if st is not None else 0.0,
        "min_energy": float(driver.min_energy) if st is not None else 0.0,
        "alpha": list(st.alpha) if st is not None else [],
        "dissipated": list(st.dissipated) if st is not None else [],
        "fresh_per_link": list(driver.fresh_count),
        "rejected_per_link": list(driver.rejected),
        "overruns": overruns,
        "lateness_p99_ms": percentile(lateness, 99) * 1e3 if lateness else float("nan"),
    }
    if driver.diverged:
        values["diverged_step"] = driver.diverged_step
    msg = {"running": "running", "completed": "run completed", "stopped": "stopped by signal",
           "diverged": f"DIVERGED at step {driver.diverged_step}"}[status]
    pub.publish(diag_array(node, [diag_status(f"tcopc: hub ({driver.core.config.kind})", hw,
                                              level, msg, values)]))


def _final_diag(node, pub, hw, level, message, values) -> None:
    pub.publish(diag_array(node, [diag_status("tcopc: hub", hw, level, message, values)]))


def main(argv: list[str] | None = None) -> int:
    return run_node("hub", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
