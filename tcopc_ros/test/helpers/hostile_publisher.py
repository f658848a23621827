"""A hostile process on a run's domain: it publishes forces on link topics it does not own.

    python hostile_publisher.py NAMESPACE SECONDS OUT.json TOPIC [TOPIC ...]

On every topic (e.g. ``link/node1/force_in``) it publishes, for SECONDS, a mix of NaN,
Inf, wrong lengths, 1e300 and plausible random forces of ±5e5 N, at about 200 Hz per topic,
and writes every plausible value it sent to OUT.json (the test checks the hub used none).
"""

import json
import random
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray


def main() -> int:
    namespace, seconds, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    topics = sys.argv[4:]
    rclpy.init()
    node = rclpy.create_node("intruder", namespace=namespace)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(Float64MultiArray, t, qos) for t in topics]
    rng = random.Random(7)
    sent: list[float] = []
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        for pub in pubs:
            kind = k % 6
            if kind == 0:
                data = [float("nan")]
            elif kind == 1:
                data = [float("inf")]
            elif kind == 2:
                data = [1.0, 2.0]
            elif kind == 3:
                data = [1e300]
            else:
                value = rng.uniform(-5e5, 5e5)
                sent.append(value)
                data = [value]
            pub.publish(Float64MultiArray(data=data))
        k += 1
        time.sleep(0.005)
    with open(out, "w", encoding="utf-8") as handle:
        json.dump({"plausible": sent, "messages": k * len(pubs)}, handle)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
