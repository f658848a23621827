"""The environment of every ROS process a test starts: loopback only, a fresh domain id.

One helper for every test file (``from rosenv import ros_env``; pytest puts this folder
on ``sys.path``). Domain ids stay in 1..101, the range ROS 2 recommends on Linux (higher
ids map to UDP ports in the ephemeral range); consecutive calls get different ids, so a
run never meets the processes of the previous one.
"""

from __future__ import annotations

import itertools
import os

_calls = itertools.count(1)


def _id_range() -> tuple[int, int]:
    """``TCOPC_DOMAIN_IDS=LO-HI`` (within 1..101; keeps concurrent suites apart), else 1..101."""
    lo_text, _, hi_text = os.environ.get("TCOPC_DOMAIN_IDS", "").partition("-")
    try:
        lo, hi = int(lo_text), int(hi_text)
    except ValueError:
        return 1, 101
    return (lo, hi) if 1 <= lo <= hi <= 101 else (1, 101)


def next_domain_id() -> int:
    """A domain id in 1..101 (or ``TCOPC_DOMAIN_IDS``) that differs from the previous call's."""
    lo, hi = _id_range()
    span = hi - lo + 1
    return lo + (os.getpid() * 7 + next(_calls) * 13) % span


def ros_env(**extra: str) -> dict[str, str]:
    """``os.environ`` with loopback-only discovery, no ``ROS_LOCALHOST_ONLY``, a new domain id.

    ``extra`` adds or replaces variables.
    """
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.update(extra)
    return env
