"""Shared test set-up: loopback-only DDS and a run-specific domain id for ROS processes."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
# Every ROS process of the suite — the runners' and the tests' own small rclpy scripts —
# uses the default one-host transport (UDP on 127.0.0.1, no shared memory): nothing is
# left in /dev/shm after the suite. The runners would pick this profile themselves.
if "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ and \
        "FASTDDS_DEFAULT_PROFILES_FILE" not in os.environ:
    from pathlib import Path as _Path

    _profile = _Path(__file__).resolve().parents[1] / "config" / "fastdds_localhost_udp.xml"
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(_profile)
    os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(_profile)
if "ROS_DOMAIN_ID" not in os.environ:
    from rosenv import next_domain_id

    os.environ["ROS_DOMAIN_ID"] = str(next_domain_id())

# The model memo (tcopc_ros.core.model_cache) of this test session lives in a folder of its
# own, so the tests neither depend on nor fill the user's ~/.cache; the compiled kernel's
# cache (tcopc_ros.sim.kernel.cache) is shared: compiling it is what a user pays once.
if "TCOPC_MODEL_CACHE" not in os.environ:
    import tempfile

    os.environ["TCOPC_MODEL_CACHE"] = tempfile.mkdtemp(prefix="tcopc-test-models-")
