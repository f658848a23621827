"""rclpy QoS profiles for the kinds of topics a run has (:data:`tcopc_ros.wire.topics.QOS`)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..wire.topics import QOS, QosSpec

__all__ = ["qos"]


def qos(kind: str | QosSpec) -> QoSProfile:
    """rclpy QoS profile for one of :data:`topics.QOS`."""
    spec = QOS[kind] if isinstance(kind, str) else kind
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE))
