"""Recorded CDR payloads in bulk (Float64MultiArray stacks) and the std_msgs/String codec.

A Float64MultiArray with an empty layout (what every node of this package
publishes) is 20 bytes of prefix and ``8·n`` bytes of data; messages of one
topic share the same length, so they are joined and viewed as one
``(K, n)`` array after a vectorized check of the prefix. Anything else is
decoded one by one with :func:`tcopc_ros.wire.cdr.decode_f64`.

``std_msgs/msg/String`` (``run/info``, ``relay/info``: JSON text) is encoded and
decoded here too, so a bag written offline carries the bytes rclpy would publish.
"""

from __future__ import annotations

import json

import numpy as np

from .cdr import DecodeError, decode_f64

__all__ = ["stack_f64", "stack_rows", "decode_each_f64", "encode_string", "decode_string",
           "decode_json_string", "DecodeError"]

_PREFIX = 20
_LE_HEADER = np.frombuffer(b"\x00\x01\x00\x00", dtype=np.uint8)


def stack_f64(payloads: list | np.ndarray,
              width: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stack Float64MultiArray payloads that all hold ``width`` values.

    Parameters
    ----------
    payloads : list of bytes-like, or (K, L) uint8 matrix
    width : int, optional
        Expected number of values per message; by default the most common one.

    Returns
    -------
    values : ndarray, shape (K_ok, width)
    ok : ndarray of bool, shape (K,)
        Which payloads were valid and of the expected width (the others are
        malformed or of another size and are left out of ``values``).
    """
    k = len(payloads)
    if k == 0:
        return np.zeros((0, width or 0)), np.zeros(0, dtype=bool)
    if isinstance(payloads, np.ndarray):
        lengths = np.full(k, payloads.shape[1], dtype=np.int64)
    else:
        lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=k)
    if width is None:
        vals, counts = np.unique(lengths, return_counts=True)
        width = max(0, (int(vals[np.argmax(counts)]) - _PREFIX) // 8)
    size = _PREFIX + 8 * width
    full = np.empty((k, width))
    ok = lengths == size
    idx = np.nonzero(ok)[0]
    if idx.size:
        if isinstance(payloads, np.ndarray):
            raw = payloads if idx.size == k else payloads[idx]
        else:
            chosen = payloads if idx.size == k else [payloads[i] for i in idx]
            raw = np.frombuffer(b"".join(chosen), dtype=np.uint8).reshape(idx.size, size)
        meta = raw[:, 4:16].copy().view("<u4")     # n_dims, data_offset, n
        head_ok = np.all(raw[:, :4] == _LE_HEADER, axis=1) & (meta[:, 0] == 0) & \
            (meta[:, 2] == width)
        full[idx] = np.ascontiguousarray(raw[:, _PREFIX:]).view("<f8")
        ok[idx[~head_ok]] = False
    # The rest: messages with a layout, big-endian or malformed, decoded one by one.
    for i in np.nonzero(~ok)[0]:
        try:
            arr = decode_f64(bytes(payloads[i]))
        except DecodeError:
            continue
        if arr.size == width:
            full[i] = arr
            ok[i] = True
    return full[ok], ok


def stack_rows(payloads: list | np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Rows of ``width`` values from messages that each carry one or more rows.

    A message is either one row without a layout (:func:`stack_f64`'s fast path) or
    ``rows × width`` values with a two-dimension layout (``hub/state`` batches,
    ``relay/log``).

    Returns
    -------
    rows : ndarray, shape (R, width)
    message : ndarray of int64, shape (R,)
        Index of the message each row came from.
    malformed : int
        Messages left out (undecodable, or a size that is not a multiple of ``width``).
    """
    k = len(payloads)
    single, ok = stack_f64(payloads, width)
    if ok.all():
        return single, np.arange(k, dtype=np.int64), 0
    parts = [single]
    index = [np.nonzero(ok)[0]]
    bad = 0
    for i in np.nonzero(~ok)[0]:
        try:
            arr = decode_f64(bytes(payloads[i]))
        except DecodeError:
            bad += 1
            continue
        if arr.size == 0 or arr.size % width:
            bad += 1
            continue
        parts.append(arr.reshape(-1, width))
        index.append(np.full(arr.size // width, i, dtype=np.int64))
    rows = np.vstack(parts) if parts else np.zeros((0, width))
    message = np.concatenate(index)
    order = np.argsort(message, kind="stable")
    return rows[order], message[order], bad


def decode_each_f64(payloads: list) -> tuple[list[np.ndarray], int]:
    """Decode payloads one by one; return the arrays and the count of malformed ones."""
    out, bad = [], 0
    for p in payloads:
        try:
            out.append(decode_f64(bytes(p)))
        except DecodeError:
            bad += 1
    return out, bad


def encode_string(text: str) -> bytes:
    """CDR bytes of a ``std_msgs/msg/String`` (little endian, NUL-terminated, as rclpy sends)."""
    raw = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw


def decode_string(payload) -> str:
    """The ``data`` of a CDR ``std_msgs/msg/String``.

    Raises
    ------
    DecodeError
        Malformed bytes.
    """
    data = bytes(payload)
    if len(data) < 8 or data[:4] not in (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00"):
        raise DecodeError("not a CDR string message")
    order = "little" if data[1] == 1 else "big"
    n = int.from_bytes(data[4:8], order)
    if n < 1 or 8 + n > len(data):
        raise DecodeError("truncated string message")
    return data[8:8 + n - 1].decode("utf-8", errors="strict")


def decode_json_string(payload) -> dict:
    """Decode a String message holding a JSON object (``run/info``)."""
    try:
        value = json.loads(decode_string(payload))
    except (UnicodeDecodeError, ValueError) as exc:
        raise DecodeError(f"not a JSON object ({type(exc).__name__})") from None
    if not isinstance(value, dict):
        raise DecodeError("not a JSON object")
    return value
