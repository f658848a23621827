"""ROS 2 node ``remote_node``: one remote node (follower + environment impedance).

Event driven: every valid velocity command on ``link/<name>/cmd_in`` is one
hub period of zero-order-held input; the node steps its model
(:class:`~tcopc_ros.core.remote.RemoteNode`) once and publishes the force on
``link/<name>/force_out``. Invalid commands (wrong length, NaN/Inf,
undecodable) are counted, logged (throttled) and treated as lost: no step, no
force. The link name defaults to the node name (``-r __node:=node2``).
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
from ..wire.samples import remote_command
from ._rosutil import (
    Params,
    Throttle,
    Waiter,
    diag_array,
    diag_status,
    enter_realtime,
    qos,
    run_node,
    take_raw,
    write_summary,
)

__all__ = ["main"]


def _body(node, stop) -> int:
    log = node.get_logger()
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
    limit = P.get("command_limit", 1e6, "Commands above this (m/s) are rejected", lower=0.0,
                 upper=1e12)
    diag_period = P.get("diagnostics_period", 1.0, "Diagnostics period, s", lower=0.01)
    summary_file = P.get("summary_file", "", "Write a JSON summary here at exit")
    expected = P.get("expected_subscribers", 1, "Announce readiness on run/ready once the force "
                     "publisher has this many matched subscribers (relay, recorder)", lower=1,
                     upper=100)
    if not impedance:
        raise ConfigError("parameter impedance", "impedance text such as '10*s + 5 + 400/s'",
                          impedance)
    try:
        model = RemoteNodeModel(link, impedance, wf)
    except ConfigError as exc:
        raise ConfigError(f"parameter {exc.field.split('.')[-1]}", exc.expected,
                          exc.actual) from None
    core = RemoteNode(model, 1.0 / rate, dof)

    sub = node.create_subscription(Float64MultiArray, T.cmd_in(link), lambda _m: None,
                                   qos("stream"), raw=True)
    pub = node.create_publisher(Float64MultiArray, T.force_out(link), qos("stream"))
    pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
    pub_ready = node.create_publisher(String, T.READY, qos("ready"))
    ready = False
    hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
    waiter = Waiter(node, [sub])
    throttle = Throttle(1.0)
    received = rejected = published = 0
    diag_next = time.monotonic() + diag_period
    log.info(f"remote node '{link}': Z(s) = {impedance}, follower {wf:g} rad/s, {rate:g} Hz")
    enter_realtime(node)
    while not stop:
        waiter.wait(0.05)
        if not ready and pub.get_subscription_count() >= expected:
            ready = True
            pub_ready.publish(String(data=json.dumps({"role": "remote", "link": link,
                                                      "node": node.get_name()})))
        while True:
            raw = take_raw(sub)
            if raw is None:
                break
            received += 1
            payload, why = remote_command(core, raw, dof, limit)
            if payload is None:
                rejected += 1
                k = throttle("rej")
                if k is not None:
                    log.warning(f"rejected command: {why}" + (f" (+{k} more)" if k else ""))
                continue
            pub.publish(payload)
            published += 1
        now = time.monotonic()
        if now >= diag_next:
            diag_next = now + diag_period
            pub_diag.publish(diag_array(node, [diag_status(
                f"tcopc: remote {link}", hw, 1 if rejected else 0, "running",
                {"received": received, "rejected": rejected, "published": published,
                 "follower_velocity": core.follower_velocity.tolist()})]))
    from rclpy.duration import Duration

    pub.wait_for_all_acked(Duration(seconds=1.0))
    write_summary(summary_file, {"node": link, "status": "stopped", "received": received,
                                 "rejected": rejected, "published": published})
    log.info(f"stopped: received {received}, rejected {rejected}, published {published}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("remote_node", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
