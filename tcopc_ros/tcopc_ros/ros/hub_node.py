"""ROS 2 node ``hub_node``: the hub model, observer and distributed controller at a fixed rate.

Each tick ``n`` (deadline ``t0 + n/rate`` on the monotonic clock):

1. take every force that arrived on ``link/<name>/force_in`` (raw CDR); samples from a
   publisher other than the link's relay are counted and dropped; the newest valid sample
   per link is this step's sample, otherwise NaN (the core holds the previous value); bad
   samples are counted and logged (throttled);
2. :meth:`HubDriver.step_rows` with the operator force of step ``n``;
3. publish ``y`` on every ``link/<name>/cmd_out`` (with ``command_fanout``: once on
   ``hub/cmd_out``, the relay fans it out); the step's state goes into the next
   ``hub/state`` message (one message per ~10 ms of steps).

The accounting uses the step index only, never the wall clock. The run is four named
pieces of :class:`HubRun`: set-up, :meth:`~HubRun.wait_for_network`, :meth:`~HubRun.tick_loop`
and :meth:`~HubRun.finish`. See docs/ros.md and docs/contract.md.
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

from ..core.controller import BOUND_POLICIES, CONTROLLERS, HUB_INDEX_MODES, SOLVERS
from ..wire import topics as T
from ..wire.cdr import encode_rows
from ..wire.hub_driver import HubDriver
from ..wire.run_info import hub_run_info
from ..wire.samples import read_sample
from .diagnostics import (
    LoopLogger,
    Throttle,
    cpu_s,
    diag_array,
    diag_status,
    percentile,
    write_summary,
)
from .graph_guard import Intrusion, SourceGuard
from .lifecycle import run_node
from .parameters import Params
from .qos import qos
from .rcl_io import RawReader
from .scheduling import enter_realtime, set_timer_slack, sleep_until

__all__ = ["main", "declare_hub_params", "HubRun"]

#: Exit status of a hub that gave up waiting for the network.
EXIT_NOT_CONNECTED = 3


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
    p["damping_force_max"] = P.get("damping_force_max", [], "Largest damping force the "
                                   "controller adds per link, N (0 = unlimited)",
                                   kind="double_array")
    p["energy_reserve"] = P.get("energy_reserve", 0.0, "tcopc: energy the observer keeps in "
                                "reserve by damping ahead of a deficit, J (0 = none)", lower=0.0)
    p["reserve_power"] = P.get("reserve_power", 1.0, "tcopc: largest rebuild rate of the "
                               "energy reserve, W", lower=0.0)
    p["model_error_bound"] = P.get("model_error_bound", 0.0, "tcopc exact: relative error "
                                   "of the hub model the damping is solved robust to (the "
                                   "robust solve, docs/method.md 7.2; 0 = none)",
                                   lower=0.0)
    p["device_force_max"] = P.get("device_force_max", 0.0, "The largest force the simulated "
                                  "device renders of what the nodes and the controller ask, N "
                                  "(docs/method.md 7.5; 0 = unlimited)", lower=0.0)
    p["tank_capacity"] = P.get("tank_capacity", 0.0, "tcopc/tdpa: the energy tank's capacity, "
                               "J (docs/method.md 7.4; 0 = no tank)", lower=0.0)
    p["compiled_step"] = P.get("compiled_step", False, "Run the hub step compiled (numba, "
                               "loaded from the disk cache at start-up) instead of as plain "
                               "Python: the same source and results; see docs/ros.md")
    p["bound_policy"] = P.get("bound_policy", "carry", "How damping bounds apply",
                              choices=BOUND_POLICIES)
    p["hub_index"] = P.get("hub_index", "none", "tdpa: 'share' gives the link observers the hub "
                           "index split by the weights w", choices=HUB_INDEX_MODES)
    p["wave_impedance"] = P.get("wave_impedance", [], "wave: wave impedance per link, N*s/m "
                                "(empty: 10 each)", kind="double_array")
    p["tdpn_reserve"] = P.get("tdpn_reserve", 0.01, "tdpn: energy each end of a channel may "
                              "spend before any has arrived, J", lower=0.0)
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
    p["relay_name"] = P.get("relay_name", "delay_relay", "Node name of the relay: the only "
                            "trusted publisher of force_in (empty: no relay, the followers "
                            "publish force_in themselves)")
    p["follower_names"] = P.get("follower_names", [], "Node names of the followers, per link "
                                "(default: the link names)", kind="string_array")
    p["command_fanout"] = P.get("command_fanout", False, "Publish y once on hub/cmd_out for "
                                "the relay to fan out to every link (only for controllers "
                                "whose command is the same on every link: "
                                + ", ".join(T.FANOUT_CONTROLLERS) + "; needs a relay that "
                                "fans out, command_fanout there too); false: one cmd_out per "
                                "link")
    p["strict_graph"] = P.get("strict_graph", False, "On an intrusion (an unexpected publisher "
                              "on a link topic) hold the hub (y = 0) and stop the run")
    p["wait_for_graph"] = P.get("wait_for_graph", True,
                                "Start only when relay, nodes (and recorder) are connected")
    p["wait_for_recorder"] = P.get("wait_for_recorder", False,
                                   "Also wait for a subscriber of hub/state and relay/log")
    p["recorders"] = P.get("recorders", 1, "With wait_for_recorder: the number of tcopc_ros "
                           "recorders to wait for, each announcing run/ready once it receives "
                           "(0: any subscriber of hub/state, e.g. ros2 bag record)",
                           lower=0, upper=64)
    p["wait_for_link_recorder"] = P.get("wait_for_link_recorder", False,
                                        "Also require a second subscriber (the recorder) on "
                                        "every cmd/force topic")
    p["wait_for_ready"] = P.get("wait_for_ready", True,
                                "Use run/ready: wait for it from the relay and the remote nodes "
                                "that send it (a process that does not is waited for "
                                "ready_grace s once its endpoints are in the graph)")
    p["ready_grace"] = P.get("ready_grace", 1.0, "Wait this long for a process's run/ready "
                             "once its endpoints are in the graph, s", lower=0.0, upper=60.0)
    p["ready_required"] = P.get("ready_required", [], "Processes that announce run/ready "
                                "(relay and/or link names): the hub waits for their "
                                "announcement without ready_grace, up to graph_timeout (the "
                                "runners list every process of theirs: over UDP under load a "
                                "reader can match its writer seconds after its endpoints "
                                "appear)", kind="string_array")
    if p["command_fanout"] and not T.command_fanout_possible(p["controller"]):
        from ..errors import ConfigError

        raise ConfigError("parameter command_fanout", "false with controller "
                          f"{p['controller']} (its command differs per link; fan-out only "
                          f"for {', '.join(T.FANOUT_CONTROLLERS)})", True)
    if p["command_fanout"] and not p["relay_name"]:
        from ..errors import ConfigError

        raise ConfigError("parameter command_fanout", "false without a relay (relay_name "
                          "empty: nobody fans the command out)", True)
    unknown = sorted(set(p["ready_required"]) - {"relay", *p["node_names"]})
    if unknown:
        from ..errors import ConfigError

        raise ConfigError("parameter ready_required", "'relay' and link names of node_names",
                          unknown)
    p["graph_timeout"] = P.get("graph_timeout", 60.0, "Give up waiting for the graph after, s",
                               lower=0.0)
    p["start_delay"] = P.get("start_delay", 0.3, "Delay between graph complete and step 0, s",
                             lower=0.0, upper=60.0)
    p["spin_margin"] = P.get("spin_margin", 0.0,
                             "Busy-wait this long before each deadline, s", lower=0.0, upper=0.01)
    p["state_batch"] = P.get("state_batch", 0, "Steps per hub/state message (0: about 10 ms "
                             "worth)", lower=0, upper=100000)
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


class HubRun:
    """One run of the hub node: endpoints, graph wait, tick loop, final report."""

    def __init__(self, node, stop) -> None:
        self.node, self.stop, self.log = node, stop, LoopLogger(node.get_logger())
        p = self.p = declare_hub_params(node)
        self.driver = HubDriver(p)
        self.names, self.m, self.dof = self.driver.names, self.driver.m, self.driver.dof
        self.period = self.driver.dt
        self.steps = int(round(p["duration"] * p["rate"])) if p["duration"] > 0 else sys.maxsize
        self.followers = p["follower_names"] or list(self.names)
        if len(self.followers) != self.m:
            from ..errors import ConfigError

            raise ConfigError("parameter follower_names", f"{self.m} node names (one per link)",
                              self.followers)
        self.hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
        self.throttle = Throttle(1.0)
        self._make_endpoints()
        self.guard = SourceGuard(node, self._watched_topics(), self._on_intrusion)
        self.stop_for_intrusion: Intrusion | None = None

    # ----------------------------------------------------------------- set-up
    def _make_endpoints(self) -> None:
        node, names = self.node, self.names
        # the same y for every link: one publication for the relay to fan out, or one per link
        self.cmd_topics = [T.HUB_CMD] if self.p["command_fanout"] else \
            [T.cmd_out(n) for n in names]
        self.pub_cmd = [node.create_publisher(Float64MultiArray, t, qos("stream"))
                        for t in self.cmd_topics]
        self.sub_force = [node.create_subscription(Float64MultiArray, T.force_in(n),
                                                   lambda _m: None, qos("stream_reader"),
                                                   raw=True) for n in names]
        self.readers = [RawReader(s) for s in self.sub_force]
        self.op_reader = None
        if self.p["input_source"] == "topic":
            self.op_reader = RawReader(node.create_subscription(
                Float64MultiArray, T.OPERATOR_FORCE, lambda _m: None, qos("stream_reader"),
                raw=True))
        self.pub_state = node.create_publisher(Float64MultiArray, T.HUB_STATE, qos("analysis"))
        self.pub_info = node.create_publisher(String, T.RUN_INFO, qos("latched"))
        self.pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
        self.sub_ready = node.create_subscription(String, T.READY, lambda _m: None,
                                                  qos("ready_reader"))

    def _watched_topics(self):
        """force_in: the relay (or, without one, the follower); cmd_out (or hub/cmd_out):
        this hub only."""
        me = self.node.get_name()
        relay = self.p["relay_name"]
        fanout = self.p["command_fanout"]
        for i, name in enumerate(self.names):
            yield T.force_in(name), i, [("", relay or self.followers[i])]
            if not fanout:
                yield T.cmd_out(name), i, [("", me)]
        if fanout:
            yield T.HUB_CMD, -1, [("", me)]

    def _on_intrusion(self, event: Intrusion) -> None:
        self.log.error(f"INTRUSION: {event.describe()}"
                       + (" — strict_graph: holding the hub and stopping the run"
                          if self.p["strict_graph"] else ""))
        if 0 <= event.link < self.m:
            self.driver.intruders[event.link] += 1.0
        if self.p["strict_graph"] and self.stop_for_intrusion is None:
            self.stop_for_intrusion = event

    # ------------------------------------------------------------- graph wait
    def wait_for_network(self) -> int | None:
        """Block until relay, nodes (and recorder) are connected; an exit status if not."""
        p, log = self.p, self.log
        if not p["wait_for_graph"]:
            return None
        deadline = time.monotonic() + p["graph_timeout"]
        log.info(f"waiting for the network: {self.m} link(s) {', '.join(self.names)}")
        ready: set[str] = set()
        present_since: float | None = None
        while not self.stop:
            self._take_ready(ready)
            missing = self._missing()
            now = time.monotonic()
            if missing:
                present_since = None
            elif p["wait_for_ready"]:
                present_since = now if present_since is None else present_since
                waiting = [w for w in ["relay", *self.names] if w not in ready]
                if p["relay_name"] == "" and "relay" in waiting:
                    waiting.remove("relay")
                # a process known to announce run/ready is waited for without grace
                missing = [f"{T.READY} from {w}" for w in waiting
                           if w in p["ready_required"]
                           or now - present_since < p["ready_grace"]]
                if p["wait_for_recorder"]:
                    # no grace for our recorders: a bag must hold the run from step 0
                    heard = sum(1 for w in ready if w.startswith("recorder:"))
                    missing += [f"{T.READY} from a recorder"] * max(0, p["recorders"] - heard)
            if not missing:
                break
            if now > deadline:
                log.error(f"network not connected after {p['graph_timeout']:g} s; missing: "
                          + ", ".join(missing))
                self._publish_diag("not_connected", 0, [], 0, 2)
                return EXIT_NOT_CONNECTED
            time.sleep(0.02)
        if self.stop:
            return 0
        unready = [w for w in ["relay", *self.names] if w not in ready
                   and not (w == "relay" and p["relay_name"] == "")] \
            if p["wait_for_ready"] else []
        log.info("network connected" + (f" (no {T.READY} from {', '.join(unready)} after "
                                         f"{p['ready_grace']:g} s: started without it)"
                                         if unready else ""))
        self.unready = unready
        return None

    def _take_ready(self, ready: set[str]) -> None:
        while True:
            res = self.sub_ready.handle.take_message(self.sub_ready.msg_type, False)
            if res is None:
                return
            try:
                who = json.loads(res[0].data)
                role = who.get("role")
                ready.add("relay" if role == "relay" else
                          f"recorder:{who.get('node')}" if role == "recorder" else
                          str(who.get("link")))
            except (ValueError, AttributeError):
                pass

    def _missing(self) -> list[str]:
        """The endpoints the graph does not show yet (empty: every link is connected).

        The hub's own matched counts are checked first: they cost nothing, while each graph
        query costs ~50 µs here (a dozen per link) — made only once the cheap ones pass.
        """
        p, node = self.p, self.node
        need = 2 if (p["wait_for_recorder"] and p["wait_for_link_recorder"]) else 1
        miss = []
        for pub, topic in zip(self.pub_cmd, self.cmd_topics):
            if pub.get_subscription_count() < need:
                miss.append(f"{topic} (relay)")
        for i, n in enumerate(self.names):
            if self.sub_force[i].handle.get_publisher_count() < 1:
                miss.append(f"{T.force_in(n)} (relay)")
        want = max(1, p["recorders"])
        if p["wait_for_recorder"] and self.pub_state.get_subscription_count() < want:
            miss.append(f"{T.HUB_STATE} ({want} recorder(s))")
        if miss:
            return miss
        for n in self.names:
            if node.count_subscribers(T.cmd_in(n)) < need or \
                    node.count_publishers(T.cmd_in(n)) < 1:
                miss.append(f"{T.cmd_in(n)} (relay->{n})")
            if node.count_subscribers(T.force_out(n)) < need or \
                    node.count_publishers(T.force_out(n)) < 1:
                miss.append(f"{T.force_out(n)} ({n}->relay)")
            if node.count_subscribers(T.force_in(n)) < need:
                miss.append(f"{T.force_in(n)} (recorder)")
        if p["wait_for_recorder"]:
            if node.count_subscribers(T.RELAY_LOG) < 1 or node.count_publishers(T.RELAY_LOG) < 1:
                miss.append(f"{T.RELAY_LOG} (relay->recorder)")
            if node.count_subscribers(T.RUN_INFO) < 1:
                miss.append(f"{T.RUN_INFO} (recorder)")
        return miss

    # -------------------------------------------------------------- run/info
    def announce(self) -> None:
        """Publish ``run/info`` (the run's self-description; step 0 runs at ``t0``)."""
        p = self.p
        self.t0 = time.monotonic() + p["start_delay"]
        t0_epoch = time.time() + p["start_delay"]
        self.batch = p["state_batch"] or T.state_batch_rows(p["rate"])
        info = hub_run_info(
            {**p, "follower_names": self.followers, "state_batch": self.batch},
            steps=self.steps if self.steps != sys.maxsize else 0, t0_monotonic=self.t0,
            t0_epoch=t0_epoch, host=socket.gethostname(), namespace=self.node.get_namespace(),
            sources_checked=all(r.identifies_publishers for r in self.readers),
            announced_epoch=time.time())
        self.guard.pin()
        self.pub_info.publish(String(data=json.dumps(info)))
        self.cpu_at_ready = cpu_s()

    # -------------------------------------------------------------- tick loop
    def tick_loop(self) -> str:
        """Step until the run's end, a stop signal, divergence or (strict) an intrusion."""
        p, log, driver, m, dof = self.p, self.log, self.driver, self.m, self.dof
        names, readers, guard, throttle = self.names, self.readers, self.guard, self.throttle
        force_topics = [T.force_in(n) for n in names]
        period, steps = self.period, self.steps
        # a NaN row: no new sample, the core holds the last (the width of the run's messages)
        no_sample = [math.nan] * driver.width
        read_force = driver.read_message
        rows = [no_sample] * m
        fresh = [0.0] * m
        self.received = [0] * m
        received = self.received
        op_force = [0.0] * dof
        n_max = steps if steps != sys.maxsize else 0
        self.wake = np.zeros(min(steps, 10_000_000)) if n_max else np.zeros(0)
        self.work = np.zeros_like(self.wake)
        wake, work = self.wake, self.work
        lateness_window: list[float] = []
        state_rows: list[list[float]] = []
        margin = p["spin_margin"]
        force_limit = p["force_limit"]
        diag_next = self.t0 + p["diagnostics_period"]
        progress_next = self.t0 + 5.0
        n = 0
        status = "running"
        self.overruns = self.slips = 0
        self.slipped = 0.0
        max_lag = p["max_lag"]
        t0 = t_start = self.t0
        self.t_start = t_start
        clock = time.monotonic
        publish_cmd = [pub.publish for pub in self.pub_cmd]
        publish_state = self.pub_state.publish
        batch = self.batch
        enter_realtime(self.node)
        log.info(f"running {p['controller']} at {p['rate']:g} Hz for "
                 + (f"{steps} steps" if n_max else "until stopped"))
        while n < steps:
            if self.stop:
                status = "stopped"
                break
            if self.stop_for_intrusion is not None:
                status = "intrusion"
                break
            deadline = t0 + n * period
            now = sleep_until(deadline, margin)
            if now - deadline > period:
                self.overruns += 1
                if now - deadline > max_lag:
                    # far behind (the process was starved): re-anchor the schedule instead of
                    # running a burst of back-to-back steps; the step index (the hub's own
                    # time) is unaffected, the slip is counted and visible in wall_time.
                    self.slips += 1
                    self.slipped += now - deadline
                    t0 += now - deadline
                    deadline = now
            # 1. inputs
            for i in range(m):
                reader = readers[i]
                got = None
                while True:
                    taken = reader.take()
                    if taken is None:
                        break
                    raw, _src, gid = taken
                    who = guard.refusal(force_topics[i], gid, reader.last_received_ns)
                    if who is not None:
                        driver.foreign[i] += 1
                        k = throttle(f"foreign{i}{who[:4]}")
                        if k is not None:
                            log.warning(f"link {names[i]}: force from {who} ignored"
                                        + (f" (+{k} more)" if k else ""))
                        continue
                    received[i] += 1
                    vals, why = read_force(raw, force_limit)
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
            if self.op_reader is not None:
                while True:
                    taken = self.op_reader.take()
                    if taken is None:
                        break
                    vals, _why = read_sample(taken[0], dof, force_limit)
                    if vals is not None:
                        op_force = vals
            # 2. step
            state = driver.step_rows(n, rows, fresh, now - t_start,
                                     op_force if self.op_reader is not None else None)
            # 3. outputs
            for publish, payload in zip(publish_cmd, driver.payloads()):
                publish(payload)
            state_rows.append(state)
            if len(state_rows) >= batch:
                publish_state(encode_rows(state_rows))
                state_rows = []
            if n < wake.size:
                wake[n] = now - t_start
                work[n] = clock() - now
            lateness_window.append(now - deadline)
            n += 1
            if driver.diverged:
                status = "diverged"
                log.error(f"DIVERGED at step {driver.diverged_step} (t = "
                          f"{driver.diverged_step * period:.3f} s): |y| = "
                          f"{max(abs(v) for v in driver.last.output):.3g} m/s, energy = "
                          f"{driver.last.energy:.3g} J; stopping the hub")
                break
            if now >= diag_next:
                diag_next += p["diagnostics_period"]
                self._publish_diag("running", n, lateness_window, self.overruns)
                lateness_window = []
            if now >= progress_next:
                progress_next += 5.0
                log.info(f"step {n}/{n_max or '-'} energy {driver.last.energy:.4g} J "
                         f"|y| {max(abs(v) for v in driver.last.output):.3g} m/s")
            if t0 + n * period - clock() > 0.0003:
                guard.poll(clock())        # graph checks in the tick's idle time
        else:
            status = "completed"
        if state_rows:
            publish_state(encode_rows(state_rows))
        if status == "intrusion":
            # the safe state: the followers are told y = 0
            for publish, hold in zip(publish_cmd, driver.hold_payloads()):
                publish(hold)
        self.n, self.lateness_window = n, lateness_window
        return status

    # ----------------------------------------------------------------- finish
    def finish(self, status: str) -> int:
        """Count forces still in flight, publish the final status, write the summary."""
        p, driver, m, n = self.p, self.driver, self.m, self.n
        clock = time.monotonic
        t_end = clock() - self.t_start
        drain_end = clock() + p["drain_time"]
        after = [0] * m
        while clock() < drain_end and not self.stop:
            for i in range(m):
                while self.readers[i].take() is not None:
                    after[i] += 1
            time.sleep(0.005)
        from rclpy.duration import Duration

        for pub in [self.pub_state, *self.pub_cmd]:
            pub.wait_for_all_acked(Duration(seconds=2.0))
        level = {"completed": 0, "stopped": 1, "diverged": 2, "intrusion": 2}[status]
        self._publish_diag(status, n, self.lateness_window, self.overruns, level)
        ticks = self.wake[:min(n, self.wake.size)]
        work = self.work
        periods = np.diff(ticks) if ticks.size > 1 else np.zeros(0)
        summary = {
            "node": "hub", "status": status, "steps": n,
            "steps_planned": self.steps if self.steps != sys.maxsize else 0,
            "diverged": driver.diverged, "diverged_step": driver.diverged_step,
            "rate": p["rate"], "wall_duration": t_end,
            "ticks_per_s": (ticks.size - 1) / (ticks[-1] - ticks[0]) if ticks.size > 1 else 0.0,
            "period_p50": percentile(periods, 50), "period_p99": percentile(periods, 99),
            "period_max": float(periods.max()) if periods.size else float("nan"),
            # when the longest period ended (monotonic s, the clock every process here shares)
            "period_max_at_monotonic": self.t_start + float(ticks[int(np.argmax(periods)) + 1])
            if periods.size else None,
            "lateness_p99": percentile(ticks - np.arange(ticks.size) * self.period, 99),
            "overruns": self.overruns, "slips": self.slips, "slipped_s": self.slipped,
            "work_p50": percentile(work[:ticks.size], 50),
            "work_p99": percentile(work[:ticks.size], 99),
            "work_max": float(work[:ticks.size].max()) if ticks.size else float("nan"),
            "sleep_overshoot_p99": percentile(np.diff(ticks) - work[:ticks.size - 1], 99)
            if ticks.size > 1 else float("nan"), "node_names": self.names,
            "sent_per_link": n, "received_per_link": self.received, "received_after_end": after,
            "fresh_per_link": list(driver.fresh_count),
            "rejected_per_link": list(driver.rejected),
            "foreign_per_link": [int(x) for x in driver.foreign],
            "intrusions": self.guard.report(),
            "intrusion_stop": self.stop_for_intrusion.describe()
            if self.stop_for_intrusion else None,
            "sample_sources_checked": all(r.identifies_publishers for r in self.readers),
            "cpu_at_ready_s": self.cpu_at_ready,
            "energy_final": float(driver.last.energy) if driver.last is not None else 0.0,
            "energy_min": float(driver.min_energy) if driver.last is not None else 0.0,
            "controller": p["controller"],
        }
        write_summary(p["summary_file"], summary)
        msg = (f"{status}: {n} steps, {summary['ticks_per_s']:.1f} ticks/s, period p99 "
               f"{summary['period_p99'] * 1e3:.3f} ms, min energy {summary['energy_min']:.4g} J")
        (self.log.error if status in ("diverged", "intrusion") else self.log.info)(msg)
        for r in self.readers:
            r.close()
        time.sleep(0.2)  # let /diagnostics reach late subscribers
        return 0

    # ------------------------------------------------------------ diagnostics
    def _publish_diag(self, status, n, lateness, overruns, level=None) -> None:
        driver = self.driver
        intrusions = self.guard.intrusions
        if level is None:
            level = 2 if intrusions else 1 if (sum(driver.rejected) > 0 or overruns > 0) else 0
        st = driver.last
        values = {
            "status": status, "step": n,
            "energy": float(st.energy) if st is not None else 0.0,
            "min_energy": float(driver.min_energy) if st is not None else 0.0,
            "alpha": list(st.alpha) if st is not None else [],
            "dissipated": list(st.dissipated) if st is not None else [],
            "fresh_per_link": list(driver.fresh_count),
            "rejected_per_link": list(driver.rejected),
            "foreign_per_link": list(driver.foreign),
            "intrusions_per_link": self.guard.intruders_per_link(self.m),
            "overruns": overruns,
            "lateness_p99_ms": percentile(lateness, 99) * 1e3 if lateness else float("nan"),
        }
        if driver.diverged:
            values["diverged_step"] = driver.diverged_step
        msg = {"running": "running", "completed": "run completed", "stopped": "stopped by signal",
               "diverged": f"DIVERGED at step {driver.diverged_step}",
               "not_connected": "network not connected",
               "intrusion": "STOPPED: intrusion (strict_graph)"}[status]
        if intrusions and status in ("running", "completed", "stopped"):
            msg += f"; INTRUSION: {intrusions[-1].describe()}"
        self.pub_diag.publish(diag_array(self.node, [diag_status(
            f"tcopc: hub ({driver.core.config.kind})", self.hw, level, msg, values)]))


def _body(node, stop) -> int:
    set_timer_slack()
    run = HubRun(node, stop)
    code = run.wait_for_network()
    if code is not None:
        return code
    run.announce()
    status = run.tick_loop()
    return run.finish(status)


def main(argv: list[str] | None = None) -> int:
    return run_node("hub", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
