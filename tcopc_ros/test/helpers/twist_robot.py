"""A robot that speaks only geometry_msgs: TwistStamped commands in, WrenchStamped out.

    python twist_robot.py --ros-args -r __ns:=/tcopc -p twist_topic:=... -p wrench_topic:=...

It integrates every twist's ``linear.x`` over one hub period and answers with the force of
a spring-damper wall, ``F = b v + k x`` on ``force.x``: a stand-in for a robot driver, used
to test ``std_bridge``.
"""

import sys

import rclpy
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


class TwistRobot(Node):
    def __init__(self):
        super().__init__("twist_robot")
        self.dt = 1.0 / float(self.declare_parameter("rate", 1000.0).value)
        self.k = float(self.declare_parameter("stiffness", 400.0).value)
        self.b = float(self.declare_parameter("damping", 5.0).value)
        twist = self.declare_parameter("twist_topic", "robot/cmd_twist").value
        wrench = self.declare_parameter("wrench_topic", "robot/wrench").value
        self.x = 0.0
        self.pub = self.create_publisher(WrenchStamped, wrench, 10)
        self.create_subscription(TwistStamped, twist, self.on_twist, 10)

    def on_twist(self, msg: TwistStamped) -> None:
        v = msg.twist.linear.x
        self.x += self.dt * v
        out = WrenchStamped()
        out.header = msg.header
        out.wrench.force.x = self.b * v + self.k * self.x
        self.pub.publish(out)


def main() -> int:
    rclpy.init()
    node = TwistRobot()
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
