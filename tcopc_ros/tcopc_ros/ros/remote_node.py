"""ROS 2 node ``remote_node``: one remote node (follower + environment impedance).

Event driven: every valid velocity command on ``link/<name>/cmd_in`` is one hub period of
zero-order-held input; the node steps its model (:class:`~tcopc_ros.core.remote.RemoteNode`)
once and publishes the force on ``link/<name>/force_out`` (and, every 50 ms, the follower's
velocity and position after each command on ``link/<name>/follower_state``, for the
analysis's synchronization error). Invalid commands (wrong length,
NaN/Inf, undecodable) and commands from a publisher other than the relay are counted,
logged (throttled) and treated as lost: no step, no force. The link name defaults to the
node name (``-r __node:=node2``).

The node sleeps in ``poll`` on an eventfd that the DDS thread signals when a command arrives
(:class:`~tcopc_ros.ros.rcl_io.Waiter`). Its model's discrete matrices normally come with
the parameters (``model_json``, written by the runners), so start-up does not import
python-control; a node started with the impedance text only discretizes it itself.
"""

from __future__ import annotations

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, String

from ..core.remote import DEFAULT_FOLLOWER_BANDWIDTH, RemoteNode, RemoteNodeModel
from ..errors import ConfigError
from ..wire import topics as T
from ..wire.cdr import encode_rows
from ..wire.node_port import NodeEnd
from .diagnostics import LoopLogger, Throttle, cpu_s, diag_array, diag_status, write_summary
from .graph_guard import SourceGuard
from .lifecycle import run_node
from .parameters import Params
from .qos import qos
from .rcl_io import RawReader, Waiter
from .scheduling import enter_realtime

__all__ = ["main", "model_from_params"]


def model_from_params(link: str, impedance: str, wf: float, rate: float, dof: int,
                      model_json: str) -> tuple[RemoteNode, str]:
    """The node's discrete model, and where it came from (``parameters`` or ``computed``).

    ``model_json`` (from :func:`tcopc_ros.wire.node_params.scenario_to_params`) holds the
    matrices together with the impedance, bandwidth and period they were computed for;
    they are used only when all three match this node's parameters.
    """
    try:
        model = RemoteNodeModel(link, impedance, wf)
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc.field.split('.')[-1]}", exc.expected,
                          exc.actual) from None
    if model_json:
        try:
            cached = json.loads(model_json)
            same = (cached.get("impedance") == impedance
                    and float(cached.get("follower_bandwidth")) == float(wf)
                    and float(cached.get("dt")) == 1.0 / rate)
        except (ValueError, TypeError, AttributeError):
            raise ConfigError("parameter model_json", "the JSON the runners write (impedance, "
                              "follower_bandwidth, dt, a, b, c, d)", "<not that JSON>") from None
        if same:
            try:
                return RemoteNode(model, 1.0 / rate, dof, matrices=cached), "parameters"
            except ConfigError as exc:
                raise ConfigError("parameter model_json", exc.expected, exc.actual) from None
    return RemoteNode(model, 1.0 / rate, dof), "computed"


def _body(node, stop) -> int:
    log = LoopLogger(node.get_logger())   # no caller lookup per line in the loop
    P = Params(node)
    link = P.get("link_name", "", "Link (remote node) name; empty: the node name") \
        or node.get_name()
    dof = P.get("dof", 1, "Degrees of freedom", lower=1, upper=64)
    rate = P.get("rate", 1000.0, "Hub rate, Hz: one command = one period 1/rate", lower=1e-3,
                 upper=1e5)
    impedance = P.get("impedance", "", "Environment impedance Z(s), force/velocity, e.g. "
                      "'10*s + 5 + 400/s'")
    wf = P.get("follower_bandwidth", DEFAULT_FOLLOWER_BANDWIDTH,
               "Follower velocity-loop bandwidth, rad/s", lower=0.0)
    model_json = P.get("model_json", "", "The discrete model as the runners computed it (JSON); "
                       "empty: discretize the impedance here (imports python-control)")
    limit = P.get("command_limit", 1e6, "Commands above this (m/s) are rejected", lower=0.0,
                  upper=1e12)
    relay_name = P.get("relay_name", "delay_relay", "Node name of the relay that publishes "
                       "cmd_in (its samples only are used; empty: the hub's, no relay)")
    hub_name = P.get("hub_name", "hub", "Node name of the hub (publishes cmd_in when there is "
                     "no relay)")
    diag_period = P.get("diagnostics_period", 1.0, "Diagnostics period, s", lower=0.01)
    summary_file = P.get("summary_file", "", "Write a JSON summary here at exit")
    kind = P.get("controller", "tcopc", "The run's controller kind: tdpn and wave run the node "
                 "end of the link's channel here (docs/contract.md)")
    wave_b = P.get("wave_impedance", 10.0, "This link's wave impedance, N*s/m (controller wave)",
                   lower=1e-12)
    reserve = P.get("tdpn_reserve", 0.01, "tdpn: energy this end of the channel may spend "
                    "before any has arrived, J (the hub's value)", lower=0.0)
    expected = P.get("expected_subscribers", 1, "Announce readiness on run/ready once the force "
                     "publisher has this many matched subscribers (relay, recorder)", lower=1,
                     upper=100)
    if not impedance:
        raise ConfigError("parameter impedance", "impedance text such as '10*s + 5 + 400/s'",
                          impedance)
    core, source = model_from_params(link, impedance, wf, rate, dof, model_json)
    end = NodeEnd(core, kind, wave_b, reserve)

    sub = node.create_subscription(Float64MultiArray, T.cmd_in(link), lambda _m: None,
                                   qos("stream_reader"), raw=True)
    pub = node.create_publisher(Float64MultiArray, T.force_out(link), qos("stream"))
    pub_state = node.create_publisher(Float64MultiArray, T.follower_state(link), qos("analysis"))
    pub_port = node.create_publisher(Float64MultiArray, T.port_state(link), qos("analysis"))
    pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
    pub_ready = node.create_publisher(String, T.READY, qos("ready"))
    reader = RawReader(sub)
    waiter = Waiter(node, [sub])
    intrusions: list[str] = []

    def on_intrusion(event) -> None:
        intrusions.append(event.describe())
        log.error(f"intrusion: {event.describe()}")

    guard = SourceGuard(node, [(T.cmd_in(link), 0, [("", relay_name or hub_name)]),
                               (T.force_out(link), 0, [("", node.get_name())])], on_intrusion)
    ready = False
    cpu_at_ready = None
    hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
    throttle = Throttle(1.0)
    received = rejected = foreign = published = 0
    diag_next = time.monotonic() + diag_period
    log.info(f"remote node '{link}': Z(s) = {impedance}, follower {wf:g} rad/s, {rate:g} Hz "
             f"(model {source}), {kind} messages of {end.width} value(s)")
    cmd_topic = T.cmd_in(link)
    publish = pub.publish
    state_rows: list[list[float]] = []   # follower_state: [t_command, v..., x...] per command
    port_rows: list[list[float]] = []    # port_state: [t_command, command..., force..., E...]
    state_next = time.monotonic() + T.FOLLOWER_STATE_PERIOD
    enter_realtime(node)
    while not stop:
        waiter.wait(0.05)
        # ready once both sides of both of its links have matched: its force publisher sees
        # the relay's reader, and its command reader sees the relay's writer (over UDP a
        # reader can match its writer well after the writer matched it; samples sent in
        # between are dropped)
        if not ready and pub.get_subscription_count() >= expected and \
                sub.handle.get_publisher_count() >= 1:
            ready = True
            guard.pin()
            pub_ready.publish(String(data=json.dumps({"role": "remote", "link": link,
                                                      "node": node.get_name()})))
            cpu_at_ready = cpu_s()
            log.info(f"ready: {T.cmd_in(link)} and {T.force_out(link)} matched on both sides")
        while True:
            got = reader.take()
            if got is None:
                break
            raw, source_ns, gid = got
            who = guard.refusal(cmd_topic, gid, reader.last_received_ns)
            if who is not None:
                foreign += 1
                k = throttle(f"foreign{who[:4]}")
                if k is not None:
                    log.warning(f"command from {who} ignored" + (f" (+{k} more)" if k else ""))
                continue
            received += 1
            payload, why = end.handle(raw, limit)
            if payload is None:
                rejected += 1
                k = throttle("rej")
                if k is not None:
                    log.warning(f"rejected command: {why}" + (f" (+{k} more)" if k else ""))
                continue
            publish(payload)
            published += 1
            state_rows.append([source_ns * 1e-9, *core.follower_velocity.tolist(),
                               *core.follower_position.tolist()])
            port_rows.append([source_ns * 1e-9, *end.last_row])
        now = time.monotonic()
        if now >= state_next:
            state_next = now + T.FOLLOWER_STATE_PERIOD
            if state_rows:
                pub_state.publish(encode_rows(state_rows))
                state_rows = []
            if port_rows:
                pub_port.publish(encode_rows(port_rows))
                port_rows = []
        guard.poll(now)
        if now >= diag_next:
            diag_next = now + diag_period
            pub_diag.publish(diag_array(node, [diag_status(
                f"tcopc: remote {link}", hw, 2 if intrusions else 1 if rejected else 0,
                "INTRUSION: " + intrusions[-1] if intrusions else "running",
                {"received": received, "rejected": rejected, "foreign": foreign,
                 "published": published, "intrusions": len(intrusions),
                 "follower_velocity": core.follower_velocity.tolist(),
                 **(end.status() if end.ported else {})})]))
    from rclpy.duration import Duration

    if state_rows:
        pub_state.publish(encode_rows(state_rows))
    if port_rows:
        pub_port.publish(encode_rows(port_rows))
    waiter.close()
    reader.close()
    for publisher in (pub, pub_state, pub_port):
        publisher.wait_for_all_acked(Duration(seconds=1.0))
    write_summary(summary_file, {"node": link, "status": "stopped", "received": received,
                                 "rejected": rejected, "foreign": foreign,
                                 "published": published, "model": source,
                                 "cpu_at_ready_s": cpu_at_ready, "port": end.status(),
                                 "intrusions": guard.report()})
    log.info(f"stopped: received {received}, rejected {rejected}, foreign {foreign}, "
             f"published {published}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("remote_node", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
