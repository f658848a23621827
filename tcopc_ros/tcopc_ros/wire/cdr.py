"""Fast CDR encoding/decoding of ``std_msgs/msg/Float64MultiArray`` (no rclpy import).

The nodes exchange Float64MultiArray messages as raw CDR bytes (``raw=True``
subscriptions, ``publish(bytes)``) to avoid per-message Python object
overhead. Messages with an empty layout (what this package publishes) are
encoded and decoded here; a message with layout dimensions is decoded by
skipping the dimension records. Anything malformed raises :class:`DecodeError`
(never anything else), so the nodes can count and drop it.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["DecodeError", "encode_f64", "decode_f64", "decode_values", "encode_rows"]

_HEADER_LE = b"\x00\x01\x00\x00"
_HEADER_BE = b"\x00\x00\x00\x00"
_U32 = struct.Struct("<I")
_U32_BE = struct.Struct(">I")
_PREFIX = struct.Struct("<4sIII")
_PAD4 = b"\x00\x00\x00\x00"
#: Largest array accepted (elements) — a guard against absurd lengths.
MAX_ELEMENTS = 1 << 20


class DecodeError(ValueError):
    """A message that is not a valid Float64MultiArray."""


def _packer(n: int) -> struct.Struct:
    """The struct of an empty-layout Float64MultiArray of ``n`` values (cached)."""
    packer = _PACKERS.get(n)
    if packer is None:
        packer = _PACKERS[n] = struct.Struct(f"<4sIII4x{n}d")
    return packer


_PACKERS: dict[int, struct.Struct] = {}


def encode_f64(values) -> bytes:
    """CDR bytes of a Float64MultiArray with an empty layout and ``values`` as data.

    A plain list of floats is packed in one ``struct`` call (the nodes' per-message path).
    """
    if isinstance(values, list):
        return _packer(len(values)).pack(_HEADER_LE, 0, 0, len(values), *values)
    arr = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    return _PREFIX.pack(_HEADER_LE, 0, 0, arr.size) + _PAD4 + arr.tobytes()


def decode_values(data: bytes) -> list[float]:
    """:func:`decode_f64` as a plain list; one ``struct`` call for an empty-layout message.

    Raises
    ------
    DecodeError
        As :func:`decode_f64`.
    """
    if len(data) >= 20 and data[:8] == _HEADER_LE + _PAD4:
        n = int.from_bytes(data[12:16], "little")
        if len(data) == 20 + 8 * n and n <= MAX_ELEMENTS:
            return list(_packer(n).unpack_from(data)[4:])
    return decode_f64(data).tolist()


def encode_rows(rows: np.ndarray, row_label: str = "rows", col_label: str = "fields") -> bytes:
    """CDR bytes of a 2-D Float64MultiArray with a two-dimension layout (row-major)."""
    arr = np.ascontiguousarray(rows, dtype="<f8")
    n, k = arr.shape
    parts = [_HEADER_LE, _U32.pack(2)]
    offset = 4  # bytes after the encapsulation header
    for label, size, stride in ((row_label, n, n * k), (col_label, k, k)):
        raw = label.encode("utf-8") + b"\x00"
        pad = (-offset) % 4
        parts.append(b"\x00" * pad)
        offset += pad
        parts.append(_U32.pack(len(raw)) + raw)
        offset += 4 + len(raw)
        pad = (-offset) % 4
        parts.append(b"\x00" * pad)
        offset += pad
        parts.append(struct.pack("<II", size, stride))
        offset += 8
    parts.append(_U32.pack(0))  # data_offset
    offset += 4
    parts.append(_U32.pack(arr.size))
    offset += 4
    pad = (-offset) % 8
    parts.append(b"\x00" * pad)
    parts.append(arr.tobytes())
    return b"".join(parts)


def decode_f64(data: bytes | memoryview) -> np.ndarray:
    """The ``data`` field of a CDR-encoded Float64MultiArray as a float64 array.

    Raises
    ------
    DecodeError
        Truncated, oversized or otherwise malformed bytes.
    """
    buf = memoryview(data).cast("B") if not isinstance(data, bytes) else data
    total = len(buf)
    if total < 16:
        raise DecodeError("truncated message")
    header = bytes(buf[0:4])
    if header == _HEADER_LE:
        u32, dtype = _U32, "<f8"
    elif header == _HEADER_BE:
        u32, dtype = _U32_BE, ">f8"
    else:
        raise DecodeError("unknown CDR encapsulation")
    pos = 4

    def read_u32() -> int:
        nonlocal pos
        pos += (-(pos - 4)) % 4
        if pos + 4 > total:
            raise DecodeError("truncated message")
        (value,) = u32.unpack_from(buf, pos)
        pos += 4
        return value

    n_dims = read_u32()
    if n_dims > 64:
        raise DecodeError("too many layout dimensions")
    for _ in range(n_dims):
        length = read_u32()
        if length > 4096 or pos + length > total:
            raise DecodeError("bad layout label")
        pos += length
        read_u32()
        read_u32()
    read_u32()  # data_offset
    n = read_u32()
    if n > MAX_ELEMENTS:
        raise DecodeError("array too long")
    pos += (-(pos - 4)) % 8
    end = pos + 8 * n
    if end > total:
        raise DecodeError("truncated data")
    return np.frombuffer(buf, dtype=dtype, count=n, offset=pos).astype(float)
