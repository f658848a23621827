"""ROS 2 node ``std_bridge``: connects a link to a robot that speaks the standard messages.

``link/<n>/cmd_in`` (``std_msgs/msg/Float64MultiArray``, one velocity per DOF) →
``geometry_msgs/msg/TwistStamped`` on ``twist_topic`` (each DOF on one axis of ``axes``,
``header.frame_id`` = ``frame_id``, ``header.stamp`` = now), and the robot's
``geometry_msgs/msg/WrenchStamped`` on ``wrench_topic`` → ``link/<n>/force_out`` (the same
axes: ``linear.x`` ↔ ``force.x``, ``angular.z`` ↔ ``torque.z``). Start it under the link's
name (``-r __node:=node3``) so the relay trusts its ``force_out`` (docs/contract.md).

Every command is forwarded once; every wrench the robot publishes is one force sample (a
robot that answers each twist with one wrench keeps the one-command-one-force rhythm of
the network). Commands from a publisher other than the relay, and bad commands or wrenches
(wrong length, non-finite, too large), are counted and dropped (throttled warnings).
"""

from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped, WrenchStamped
from std_msgs.msg import Float64MultiArray

from ..errors import ConfigError
from ..wire import topics as T
from ..wire.cdr import encode_f64
from ..wire.samples import read_sample
from .diagnostics import Throttle, diag_array, diag_status, write_summary
from .graph_guard import SourceGuard
from .lifecycle import run_node
from .parameters import Params
from .qos import qos
from .rcl_io import RawReader, Waiter

__all__ = ["main", "AXES", "twist_from_velocity", "force_from_wrench"]

#: Twist axes and the wrench axes they pair with.
AXES = {"linear.x": "force.x", "linear.y": "force.y", "linear.z": "force.z",
        "angular.x": "torque.x", "angular.y": "torque.y", "angular.z": "torque.z"}


def _part(msg, dotted: str):
    group, axis = dotted.split(".")
    return getattr(msg, group), axis


def twist_from_velocity(values: list[float], axes: list[str], frame_id: str,
                        stamp) -> TwistStamped:
    """A TwistStamped with ``values[k]`` on ``axes[k]`` (m/s or rad/s)."""
    msg = TwistStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    for value, dotted in zip(values, axes):
        vec, axis = _part(msg.twist, dotted)
        setattr(vec, axis, float(value))
    return msg


def force_from_wrench(msg: WrenchStamped, axes: list[str]) -> list[float]:
    """The forces (N) or torques (N·m) of a WrenchStamped on the axes paired with ``axes``."""
    out = []
    for dotted in axes:
        vec, axis = _part(msg.wrench, AXES[dotted])
        out.append(float(getattr(vec, axis)))
    return out


def _body(node, stop) -> int:
    log = node.get_logger()
    P = Params(node)
    link = P.get("link_name", "", "Link name; empty: the node name") or node.get_name()
    dof = P.get("dof", 1, "Degrees of freedom (one axis each)", lower=1, upper=6)
    axes = P.get("axes", [], "Twist axis per DOF (linear.x, ..., angular.z); default: "
                 "linear.x, linear.y, ... for the DOF", kind="string_array")
    axes = axes or list(AXES)[:dof]
    if len(axes) != dof or any(a not in AXES for a in axes) or len(set(axes)) != dof:
        raise ConfigError("parameter axes", f"{dof} different axes of " + ", ".join(AXES), axes)
    twist_topic = P.get("twist_topic", f"{link}/cmd_twist", "TwistStamped commands to the robot")
    wrench_topic = P.get("wrench_topic", f"{link}/wrench", "WrenchStamped from the robot")
    frame_id = P.get("frame_id", "base_link", "header.frame_id of the twists")
    depth = P.get("robot_qos_depth", 10, "History depth of the robot topics (reliable)",
                  lower=1, upper=10000)
    limit = P.get("value_limit", 1e6, "Commands (m/s) or forces (N) above this are rejected",
                  lower=0.0, upper=1e12)
    relay_name = P.get("relay_name", "delay_relay", "Node name of the relay (the trusted "
                       "publisher of cmd_in)")
    diag_period = P.get("diagnostics_period", 1.0, "Diagnostics period, s", lower=0.01)
    summary_file = P.get("summary_file", "", "Write a JSON summary here at exit")

    sub_cmd = node.create_subscription(Float64MultiArray, T.cmd_in(link), lambda _m: None,
                                       qos("stream_reader"), raw=True)
    pub_force = node.create_publisher(Float64MultiArray, T.force_out(link), qos("stream"))
    pub_twist = node.create_publisher(TwistStamped, twist_topic, depth)
    sub_wrench = node.create_subscription(WrenchStamped, wrench_topic, lambda _m: None, depth)
    pub_diag = node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos("diagnostics"))
    reader = RawReader(sub_cmd)
    waiter = Waiter(node, [sub_cmd, sub_wrench])
    intrusions: list[str] = []

    def on_intrusion(event) -> None:
        intrusions.append(event.describe())
        log.error(f"intrusion: {event.describe()}")

    guard = SourceGuard(node, [(T.cmd_in(link), 0, [("", relay_name)])], on_intrusion)
    guard.pin()
    throttle = Throttle(1.0)
    counts = {"commands": 0, "twists": 0, "wrenches": 0, "forces": 0, "rejected": 0,
              "foreign": 0}
    hw = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
    diag_next = time.monotonic() + diag_period
    clock = node.get_clock()
    cmd_topic = T.cmd_in(link)
    log.info(f"std_bridge on link {link}: {T.cmd_in(link)} -> {twist_topic} (TwistStamped), "
             f"{wrench_topic} (WrenchStamped) -> {T.force_out(link)}; axes {axes}")

    def reject(why: str) -> None:
        counts["rejected"] += 1
        k = throttle("rej")
        if k is not None:
            log.warning(f"rejected: {why}" + (f" (+{k} more)" if k else ""))

    while not stop:
        waiter.wait(0.05)
        while (got := reader.take()) is not None:
            raw, _src, gid = got
            if not guard.accept(cmd_topic, gid):
                counts["foreign"] += 1
                continue
            counts["commands"] += 1
            values, why = read_sample(raw, dof, limit)
            if values is None:
                reject(f"command: {why}")
                continue
            pub_twist.publish(twist_from_velocity(values, axes, frame_id, clock.now().to_msg()))
            counts["twists"] += 1
        while (res := sub_wrench.handle.take_message(sub_wrench.msg_type, False)) is not None:
            counts["wrenches"] += 1
            force = force_from_wrench(res[0], axes)
            if not all(math.isfinite(f) and abs(f) <= limit for f in force):
                reject("wrench: non-finite or above value_limit")
                continue
            pub_force.publish(encode_f64(force))
            counts["forces"] += 1
        now = time.monotonic()
        guard.poll(now)
        if now >= diag_next:
            diag_next = now + diag_period
            pub_diag.publish(diag_array(node, [diag_status(
                f"tcopc: std_bridge {link}", hw, 2 if intrusions else 1 if counts["rejected"]
                else 0, "INTRUSION: " + intrusions[-1] if intrusions else "running",
                {**counts, "intrusions": len(intrusions)})]))
    from rclpy.duration import Duration

    waiter.close()
    reader.close()
    pub_force.wait_for_all_acked(Duration(seconds=1.0))
    write_summary(summary_file, {"node": link, "status": "stopped", **counts,
                                 "received": counts["commands"], "published": counts["forces"],
                                 "intrusions": guard.report()})
    log.info("stopped: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_node("std_bridge", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
