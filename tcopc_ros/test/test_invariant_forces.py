"""``forces_used_were_received``: when a force the hub used but the bag lacks is a failure.

A hub that used a sample nobody sent fails the check; a bag that cannot tell (its recorder
did not match a restarted relay's writers, so its ``relay/log`` ends before the samples the
hub used) makes it inconclusive, not failed.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tcopc_ros.analysis.invariants import check_forces

N, DT = 100, 0.01


def _recording(relay_until: float, lost_rows: int = 0) -> SimpleNamespace:
    """One link, one DOF; the hub takes a fresh force each step; ``force_in`` lacks the
    samples from step 60 on; ``relay/log`` rows until ``relay_until`` (s), plus
    ``lost_rows`` forward rows lost by an injected fault (``t_release`` NaN)."""
    used = np.arange(1.0, N + 1.0).reshape(N, 1)
    state = {"forces_received": used, "fresh": np.ones((N, 1)),
             "wall_time": (np.arange(N) * DT).reshape(N, 1)}
    stream = SimpleNamespace(values=used[:60], count=60)
    t = np.linspace(0.0, relay_until, 60)       # the relay forwarded the 60 recorded samples
    # relay/log rows: link, direction (1 = backward), seq, t_send, delay, t_release, status
    relay = np.column_stack([np.zeros_like(t), np.ones_like(t), np.arange(t.size), t,
                             np.zeros_like(t), t, np.ones_like(t), np.zeros_like(t)])
    lost = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, np.nan, 2.0, 0.0], (lost_rows, 1))
    relay = np.vstack([relay, lost])
    return SimpleNamespace(links={"node1": {"force_in": stream}}, state=state, n=N, m=1,
                           dof=1, dt=DT, names=["node1"], steps=np.arange(N), relay=relay,
                           relay_infos=[{}], stream=lambda name, kind: stream)


def test_a_used_force_nobody_sent_fails_while_the_relay_log_covers_it():
    check = check_forces(_recording(relay_until=N * DT))
    assert check.status == "fail" and check.violations == 40 and check.first_step == 60


def test_a_bag_whose_relay_log_ends_first_is_inconclusive():
    check = check_forces(_recording(relay_until=0.3))
    assert check.status == "inconclusive", check
    assert check.violations == 40 and "not conclusive" in check.detail


def test_rows_lost_by_an_injected_fault_do_not_hide_where_the_relay_log_ends():
    check = check_forces(_recording(relay_until=0.3, lost_rows=5))   # NaN t_release
    assert check.status == "inconclusive", check
