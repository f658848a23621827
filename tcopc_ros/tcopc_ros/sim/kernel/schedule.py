"""Release schedules of the delay lines, compiled: which sample each receiver holds, per step.

The rule is :class:`~tcopc_ros.core.delay.DelayLine`'s (the reference engine
steps that class sample by sample; a parity test holds the two together):
sample ``j`` is sent at ``j·ΔT`` and released at ``j·ΔT + delay(j·ΔT)``; the
receiver polls at every step time ``n·ΔT`` and holds the newest sample (by send
time) released so far. A sample released after a newer one was released is
*stale*: dropped and counted.

Held index in one sweep: with ``r`` the release times, the newest sample
released by ``T`` is the largest ``j`` with ``r_j ≤ T``, which is also the
largest ``j`` with ``min_{k≥j} r_k ≤ T``. That suffix minimum is non-decreasing
in ``j`` and the poll times increase, so one pointer walks both: O(N) per line.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...core.delay import DelayProfile
from . import cache  # noqa: F401  (sets numba's cache folder before any jit)

__all__ = ["POLL_TOLERANCE", "release_schedule", "schedule_from_release", "held_and_stale"]

#: A sample released up to this long after a poll (s) is seen by it (``DelayLine``'s eps).
POLL_TOLERANCE = 1e-9


@njit(cache=True, nogil=True, error_model="numpy")
def held_and_stale(release: np.ndarray, dt: float, receiver_first: bool,
                   eps: float) -> tuple[np.ndarray, int]:
    """Held sample index per step and the stale count, for samples sent at every step.

    Parameters
    ----------
    release : ndarray, shape (N,)
        Release time of the sample sent at ``j·dt``, s.
    dt : float
        Step, s.
    receiver_first : bool
        The receiver polls before the sender sends in the same step (the nodes read the
        hub's output this way): a sample is never seen in the step it was sent.
    eps : float
        Poll tolerance, s.

    Returns
    -------
    held : ndarray of int64, shape (N,)
        Index of the sample held at each step; −1 while nothing has arrived.
    stale : int
        Samples released after a newer one (both due by the last poll).
    """
    n = release.shape[0]
    # one backward sweep: the suffix minimum of the release times (a receiver that polls
    # first sees a sample at the earliest half a step after it was sent) and the stale
    # count (a due sample released after a newer due one)
    suffix_min = np.empty(n)
    low = np.inf
    later = np.inf          # earliest release among the due samples sent after j
    last = (n - 1) * dt + eps
    stale = 0
    for j in range(n - 1, -1, -1):
        r = release[j]
        if receiver_first:
            earliest = j * dt + 0.5 * dt
            if earliest > r:
                r = earliest
        if r < low:
            low = r
        suffix_min[j] = low
        if r <= last:
            if later < r:
                stale += 1
            elif r < later:
                later = r
    held = np.empty(n, dtype=np.int64)
    p = 0
    for k in range(n):
        poll = k * dt + eps
        while p < n and suffix_min[p] <= poll:
            p += 1
        held[k] = p - 1
    return held, stale


def schedule_from_release(release: np.ndarray, dt: float,
                          receiver_first: bool) -> tuple[np.ndarray, int]:
    """:func:`held_and_stale` of release times ``j·dt + delay_j`` (s), with the poll tolerance."""
    held, stale = held_and_stale(np.ascontiguousarray(release, dtype=np.float64), float(dt),
                                 bool(receiver_first), POLL_TOLERANCE)
    return held, int(stale)


def release_schedule(profile: DelayProfile, steps: int, dt: float,
                     receiver_first: bool) -> tuple[np.ndarray, int]:
    """:func:`held_and_stale` of a delay profile for ``steps`` samples sent every ``dt`` s."""
    send = np.arange(steps) * dt
    return schedule_from_release(send + profile.delays(send), dt, receiver_first)
