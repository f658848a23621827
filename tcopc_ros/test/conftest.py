"""Shared test set-up: loopback-only DDS and a run-specific domain id for ROS processes."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
if "ROS_DOMAIN_ID" not in os.environ:
    from rosenv import next_domain_id

    os.environ["ROS_DOMAIN_ID"] = str(next_domain_id())
