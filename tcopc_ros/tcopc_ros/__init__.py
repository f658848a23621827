"""tcopc_ros: Tunable Centralized Optimal Passivity Control for multiport networked systems.

The pure core (:mod:`tcopc_ros.core`) holds the observer/controller, the hub and
remote-node models and the delay lines; it never imports rclpy. The offline
simulator (:mod:`tcopc_ros.sim`) and the ROS 2 nodes (:mod:`tcopc_ros.ros`) both
drive that same core.
"""

__version__ = "0.1.0"
