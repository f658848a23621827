"""Pair recorded messages with the values they carry (exact, order-preserving)."""

from __future__ import annotations

from bisect import bisect_left

import numpy as np

__all__ = ["match_in_order"]


def match_in_order(messages: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """For each message, the row of ``reference`` it equals, scanning forward (-1: none).

    Messages are matched in order (each one after the previous match) and
    exactly (bit-equal: both sides are the same float64 values).
    """
    k, n = messages.shape[0], reference.shape[0]
    if k == n and np.array_equal(messages, reference):
        return np.arange(k)
    out = np.full(k, -1, dtype=np.int64)
    if k == 0 or n == 0:
        return out
    ref = np.ascontiguousarray(reference, dtype=float)
    msg = np.ascontiguousarray(messages, dtype=float)
    key_type = np.dtype((np.void, ref.dtype.itemsize * ref.shape[1]))
    ref_keys = ref.view(key_type).ravel()
    msg_keys = msg.view(key_type).ravel()
    order = np.argsort(ref_keys, kind="stable")
    sorted_keys = ref_keys[order]
    lo = np.searchsorted(sorted_keys, msg_keys, side="left")
    hi = np.searchsorted(sorted_keys, msg_keys, side="right")
    unique = (hi - lo) == 1
    direct = np.where(unique, order[np.minimum(lo, n - 1)], -1)
    if np.all(unique) and np.all(np.diff(direct) > 0):
        return direct          # every value occurs once and in order: nothing to search
    # Greedy forward scan on plain Python ints (values that repeat need a search).
    order_l, lo_l, hi_l, direct_l = order.tolist(), lo.tolist(), hi.tolist(), direct.tolist()
    j = 0
    result = out.tolist()
    for i in range(k):
        a, b = lo_l[i], hi_l[i]
        if a == b:
            continue
        if b - a == 1:
            c = direct_l[i]
            if c >= j:
                result[i] = c
                j = c + 1
            continue
        p = bisect_left(order_l, j, a, b)
        if p < b:
            result[i] = order_l[p]
            j = order_l[p] + 1
    return np.asarray(result, dtype=np.int64)
