"""Shared test set-up: loopback-only DDS and a run-specific domain id for ROS processes."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
