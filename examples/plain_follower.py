#!/usr/bin/env python3
"""The smallest correct follower for a tcopc_ros network, in plain rclpy (no tcopc_ros import).

A template for a robot driver: replace ``Follower.step`` with your robot. The contract it
follows is docs/contract.md:

- the node is named after its link (``-r __node:=node3``) in the run's namespace
  (``-r __ns:=/tcopc``): the relay trusts ``force_out`` samples from that node only;
- it subscribes ``link/<link>/cmd_in`` (``std_msgs/msg/Float64MultiArray``, one velocity
  per DOF, m/s) and answers every command with one ``link/<link>/force_out`` message (one
  force per DOF, N), right away — the command is held for one hub period;
- default QoS (reliable, depth 10) works for both topics; nothing else is required
  (``run/ready`` and ``/diagnostics`` are optional).

Run it next to a network started with ``scripts/run_network.py --external node3``::

    python examples/plain_follower.py --ros-args -r __ns:=/tcopc -r __node:=node3 \\
        -p rate:=1000.0 -p stiffness:=400.0 -p damping:=5.0

Here the "robot" is a follower whose velocity tracks the command through a first-order
loop (bandwidth ``bandwidth`` rad/s), touching a passive spring-damper wall:
``F = damping * v + stiffness * x``.
"""

import math
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray


class Follower(Node):
    def __init__(self):
        super().__init__("follower")
        self.link = self.declare_parameter("link", "").value or self.get_name()
        self.dt = 1.0 / float(self.declare_parameter("rate", 1000.0).value)
        self.bandwidth = float(self.declare_parameter("bandwidth", 100.0).value)
        self.stiffness = float(self.declare_parameter("stiffness", 400.0).value)
        self.damping = float(self.declare_parameter("damping", 5.0).value)
        self.velocity = []
        self.position = []
        self.pub = self.create_publisher(Float64MultiArray, f"link/{self.link}/force_out", 10)
        self.create_subscription(Float64MultiArray, f"link/{self.link}/cmd_in", self.on_command,
                                 10)
        self.get_logger().info(f"follower on link {self.link}: wall k={self.stiffness} N/m, "
                               f"b={self.damping} N*s/m")

    def on_command(self, msg: Float64MultiArray) -> None:
        command = list(msg.data)
        if not self.velocity:
            self.velocity = [0.0] * len(command)
            self.position = [0.0] * len(command)
        if len(command) != len(self.velocity):
            self.get_logger().warning("command of another length ignored", throttle_duration_sec=1)
            return
        self.pub.publish(Float64MultiArray(data=self.step(command)))

    def step(self, command: list[float]) -> list[float]:
        """One hub period with the command held: the robot's force on its environment, N."""
        forces = []
        for k, v_cmd in enumerate(command):
            # first-order velocity loop, exact for a held command
            a = math.exp(-self.bandwidth * self.dt)
            self.velocity[k] = a * self.velocity[k] + (1.0 - a) * v_cmd
            self.position[k] += self.dt * self.velocity[k]
            forces.append(self.damping * self.velocity[k] + self.stiffness * self.position[k])
        return forces


def main() -> int:
    rclpy.init()
    node = Follower()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
