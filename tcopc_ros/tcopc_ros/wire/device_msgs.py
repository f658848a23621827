"""CDR codecs of the messages leader-device drivers speak (no rclpy import).

The device port (docs/device.md) reads and writes, as raw CDR bytes like the rest of the
network's traffic:

- ``geometry_msgs/msg/TwistStamped`` (CRTK ``measured_cv``), ``PoseStamped``
  (``measured_cp``), ``WrenchStamped`` (``measured_cf``, ``servo_cf``);
- ``sensor_msgs/msg/JointState`` (ros2_control ``joint_states``).

A decoded message is a :class:`Stamped`: the header's stamp (s), its frame and the values
(three linear components, or a JointState's arrays). Anything malformed raises
:class:`~tcopc_ros.wire.cdr.DecodeError` (never anything else), so the hub can count and
drop it. Little-endian CDR is written; both byte orders are read.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

from .cdr import DecodeError

__all__ = ["Stamped", "JointSample", "decode_twist", "decode_pose", "decode_wrench",
           "decode_joint_state", "encode_twist", "encode_pose", "encode_wrench",
           "encode_joint_state", "MAX_FRAME", "MAX_JOINTS"]

_LE, _BE = b"\x00\x01\x00\x00", b"\x00\x00\x00\x00"
#: Longest frame id accepted (bytes) and most joints in a JointState.
MAX_FRAME = 256
MAX_JOINTS = 64


class Stamped(NamedTuple):
    """A stamped 3-vector: ``stamp`` (s since the epoch of the sender's clock), ``frame``
    and ``values`` (x, y, z)."""

    stamp: float
    frame: str
    values: tuple[float, float, float]


class JointSample(NamedTuple):
    """A ``JointState``: ``stamp`` (s), ``frame``, joint ``names`` and the three arrays
    (each empty or one value per joint)."""

    stamp: float
    frame: str
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _Reader:
    """A cursor over CDR bytes (alignment relative to the end of the encapsulation)."""

    def __init__(self, data) -> None:
        if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) < 4:
            raise DecodeError("truncated message")
        data = bytes(data)
        head = data[:4]
        if head == _LE:
            self.order = "<"
        elif head == _BE:
            self.order = ">"
        else:
            raise DecodeError("unknown CDR encapsulation")
        self.data, self.pos = data, 4

    def _take(self, fmt: str, size: int, align: int):
        self.pos += (-(self.pos - 4)) % align
        end = self.pos + size
        if end > len(self.data):
            raise DecodeError("truncated message")
        value = struct.unpack_from(self.order + fmt, self.data, self.pos)
        self.pos = end
        return value

    def u32(self) -> int:
        return self._take("I", 4, 4)[0]

    def doubles(self, n: int) -> tuple[float, ...]:
        return self._take(f"{n}d", 8 * n, 8) if n else ()

    def string(self, limit: int = MAX_FRAME) -> str:
        length = self.u32()
        if length == 0 or length > limit + 1 or self.pos + length > len(self.data):
            raise DecodeError("bad string")
        raw = self.data[self.pos:self.pos + length]
        self.pos += length
        if raw[-1:] != b"\x00":
            raise DecodeError("bad string")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError:
            raise DecodeError("bad string") from None

    def header(self) -> tuple[float, str]:
        sec = self._take("i", 4, 4)[0]
        nanosec = self.u32()
        if nanosec >= 1_000_000_000:
            raise DecodeError("bad stamp")
        return sec + 1e-9 * nanosec, self.string()

    def end(self) -> None:
        # a CDR message may be padded to a multiple of 8 bytes, nothing more
        if len(self.data) - self.pos > 7:
            raise DecodeError("trailing bytes")


def _stamped(data, total: int) -> Stamped:
    """Header, then ``total`` doubles of which the first three are kept."""
    reader = _Reader(data)
    stamp, frame = reader.header()
    values = reader.doubles(total)
    reader.end()
    return Stamped(stamp, frame, (values[0], values[1], values[2]))


def decode_twist(data) -> Stamped:
    """``TwistStamped``: the linear velocity (m/s)."""
    return _stamped(data, 6)


def decode_pose(data) -> Stamped:
    """``PoseStamped``: the position (m); the orientation is read and dropped."""
    return _stamped(data, 7)


def decode_wrench(data) -> Stamped:
    """``WrenchStamped``: the force (N); the torque is read and dropped."""
    return _stamped(data, 6)


def decode_joint_state(data) -> JointSample:
    """``sensor_msgs/JointState``."""
    reader = _Reader(data)
    stamp, frame = reader.header()
    count = reader.u32()
    if count > MAX_JOINTS:
        raise DecodeError("too many joints")
    names = tuple(reader.string() for _ in range(count))
    arrays = []
    for _ in range(3):
        n = reader.u32()
        if n > MAX_JOINTS:
            raise DecodeError("too many joints")
        arrays.append(tuple(reader.doubles(n)))
    reader.end()
    return JointSample(stamp, frame, names, *arrays)


class _Writer:
    def __init__(self) -> None:
        self.parts, self.size = [_LE], 0

    def _put(self, fmt: str, values, align: int) -> None:
        pad = (-self.size) % align
        if pad:
            self.parts.append(b"\x00" * pad)
            self.size += pad
        raw = struct.pack("<" + fmt, *values)
        self.parts.append(raw)
        self.size += len(raw)

    def u32(self, value: int) -> None:
        self._put("I", (value,), 4)

    def doubles(self, values) -> None:
        if values:
            self._put(f"{len(values)}d", values, 8)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8") + b"\x00"
        self.u32(len(raw))
        self.parts.append(raw)
        self.size += len(raw)

    def header(self, stamp: float, frame: str) -> None:
        sec = math.floor(stamp)
        nanosec = min(999_999_999, int(round((stamp - sec) * 1e9)))
        self._put("iI", (int(sec), nanosec), 4)
        self.string(frame)

    def bytes(self) -> bytes:
        pad = (-self.size) % 4
        return b"".join(self.parts) + b"\x00" * pad


def _encode(stamp: float, frame: str, values) -> bytes:
    out = _Writer()
    out.header(stamp, frame)
    out.doubles(list(values))
    return out.bytes()


def encode_twist(stamp: float, frame: str, linear) -> bytes:
    """``TwistStamped`` with the linear velocity ``linear`` (3 values, m/s), no rotation."""
    return _encode(stamp, frame, [*linear, 0.0, 0.0, 0.0])


def encode_pose(stamp: float, frame: str, position) -> bytes:
    """``PoseStamped`` at ``position`` (3 values, m), identity orientation."""
    return _encode(stamp, frame, [*position, 0.0, 0.0, 0.0, 1.0])


def encode_wrench(stamp: float, frame: str, force) -> bytes:
    """``WrenchStamped`` with the force ``force`` (3 values, N), no torque."""
    return _encode(stamp, frame, [*force, 0.0, 0.0, 0.0])


def encode_joint_state(stamp: float, frame: str, names, position, velocity, effort) -> bytes:
    """``sensor_msgs/JointState``."""
    out = _Writer()
    out.header(stamp, frame)
    out.u32(len(names))
    for name in names:
        out.string(name)
    for values in (position, velocity, effort):
        out.u32(len(values))
        out.doubles(list(values))
    return out.bytes()
