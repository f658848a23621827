"""The MCAP record scanner: fast message extraction, tolerant of a cut or damaged file.

rosbags opens and validates every bag (:mod:`.reader`); this scanner only
extracts the message payloads of an MCAP file in one pass
(``struct.unpack_from`` on one in-memory buffer, payloads kept as zero-copy
memoryviews), which is several times faster than iterating
``Reader.messages()`` (and than the official ``mcap`` reader) for the ~10⁶
small messages of a long recording.

Chunks followed by their message index records (what rosbags and rosbag2
write) are read vectorized: the index gives every message's offset, and the
payloads of a channel whose messages have one length become one
``(K, L)`` uint8 matrix. Other chunks are read record by record. A chunk
counts only as a whole: its messages are added once all its records parse.

A file without footer or summary section (a recorder that was killed, a file
that was cut) is read up to the first record that does not fit in the file;
every complete chunk before it is kept and :attr:`ScanResult.complete` is
False. With ``stop_at_damage`` a malformed record (a chunk whose size,
compression or CRC does not check out, e.g. the zeros a power cut leaves)
ends the scan the same way instead of raising: what the recovery of a torn
recording needs. :class:`McapTail` follows a file while it is being written.

Format reference: the MCAP specification (records are ``opcode u8, length
u64, content``; strings and byte arrays are ``u32`` length prefixed).
"""

from __future__ import annotations

import struct
from binascii import crc32
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["MAGIC", "Channel", "McapScanError", "ScanResult", "McapTail", "scan_mcap",
           "payload_list", "payload_matrix"]

MAGIC = b"\x89MCAP0\r\n"

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX = 0x07
_OP_DATA_END = 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK = struct.Struct("<QQQI")


class McapScanError(ValueError):
    """The file is not a readable MCAP file (the message names the problem).

    Attributes
    ----------
    offset : int or None
        Byte offset of the record that is malformed, when known.
    """

    def __init__(self, message: str, offset: int | None = None) -> None:
        super().__init__(message)
        self.offset = offset


class Channel(NamedTuple):
    """An MCAP channel: topic, schema (message type) name, message encoding, metadata."""

    topic: str
    schema: str
    encoding: str
    metadata: dict


@dataclass
class ScanResult:
    """Messages of one MCAP file, grouped by channel.

    Attributes
    ----------
    channels : dict
        Channel id → :class:`Channel`.
    stamps : dict
        Channel id → list of parts of log times (ns), in file order.
    payloads : dict
        Channel id → list of parts of payloads, in file order: a (K, L) uint8
        matrix (an indexed chunk whose messages of that channel all have L
        bytes) or a list of memoryviews into the file buffer.
    complete : bool
        True when the data section ended properly (DataEnd or footer record).
    stop_reason : str
        Why the scan stopped early ("" when complete).
    bytes_used : int
        Offset up to which records were read (the end of the last complete record), bytes.
    file_size : int
        Size of the file, bytes.
    chunks : int
        Number of chunks read.
    """

    channels: dict[int, Channel] = field(default_factory=dict)
    stamps: dict[int, list] = field(default_factory=dict)
    payloads: dict[int, list] = field(default_factory=dict)
    complete: bool = False
    stop_reason: str = ""
    bytes_used: int = 0
    file_size: int = 0
    chunks: int = 0

    @property
    def message_count(self) -> int:
        return sum(len(part) for parts in self.stamps.values() for part in parts)

    def merge(self, part: ScanResult) -> None:
        """Add the channels and messages of ``part`` (a chunk read on its own)."""
        self.channels.update(part.channels)
        for cid, parts in part.stamps.items():
            self.stamps.setdefault(cid, []).extend(parts)
            self.payloads.setdefault(cid, []).extend(part.payloads[cid])
        self.chunks += part.chunks


def _decompressors() -> dict[str, Callable[[bytes], bytes]]:
    out: dict[str, Callable[[bytes], bytes]] = {"": lambda data: data}
    try:
        from backports import zstd  # rosbags' own dependency on Python < 3.14
    except ImportError:  # pragma: no cover - Python >= 3.14
        try:
            from compression import zstd  # type: ignore[no-redef]
        except ImportError:
            zstd = None  # type: ignore[assignment]
    if zstd is not None:
        out["zstd"] = zstd.decompress
    try:
        from lz4.frame import decompress as lz4_decompress
    except ImportError:  # pragma: no cover
        pass
    else:
        out["lz4"] = lz4_decompress
    return out


class _Truncated(Exception):
    """A record extends past the end of its buffer (argument: the record's offset)."""


def _string(buf: memoryview, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise _Truncated
    (n,) = _U32.unpack_from(buf, pos)
    if pos + 4 + n > end:
        raise _Truncated
    return bytes(buf[pos + 4:pos + 4 + n]).decode("utf-8", errors="replace"), pos + 4 + n


def _add(res: ScanResult, cid: int, stamps, payloads) -> None:
    """Append one part (array of stamps + uint8 matrix, or lists) to a channel."""
    res.stamps.setdefault(cid, []).append(stamps)
    res.payloads.setdefault(cid, []).append(payloads)


def _channel(buf: memoryview, body: int, nxt: int, pos: int,
             schemas: dict[int, str]) -> tuple[int, Channel]:
    """``(id, Channel)`` of the channel record whose content is ``buf[body:nxt]``."""
    try:
        cid, sid = struct.unpack_from("<HH", buf, body)
        topic, p = _string(buf, body + 4, nxt)
        encoding, p = _string(buf, p, nxt)
        if p + 4 > nxt:
            raise _Truncated
        (size,) = _U32.unpack_from(buf, p)
        p += 4
        end = p + size
        if end > nxt:
            raise _Truncated
        metadata = {}
        while p < end:
            key, p = _string(buf, p, end)
            metadata[key], p = _string(buf, p, end)
    except (_Truncated, struct.error):
        raise McapScanError(f"malformed channel record at offset {pos}", pos) from None
    return cid, Channel(topic, schemas.get(sid, ""), encoding, metadata)


def _records(buf: memoryview, pos: int, end: int, res: ScanResult, schemas: dict[int, str],
             top: bool, verify_crc: bool = False) -> int:
    """Read the records of ``buf[pos:end]`` one by one into ``res``; return the offset reached.

    Used for the top level of the file and for chunks without a message index.
    Raises ``_Truncated`` (the cut record's offset as its argument) when a record
    does not fit, McapScanError on a malformed record.
    """
    unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
    lists: dict[int, tuple[list, list]] = {}
    pending: tuple | None = None     # (chunk record offset, body, end) waiting for its indexes
    index: dict[int, np.ndarray] = {}
    try:
        while pos < end:
            if pos + 9 > end:
                raise _Truncated(pos)
            op, length = unpack_rec(buf, pos)
            body = pos + 9
            nxt = body + length
            if nxt > end:
                raise _Truncated(pos)
            if op == _OP_MESSAGE_INDEX and pending is not None:
                index.setdefault(*_message_index(buf, body, nxt, pos))
                pos = nxt
                continue
            if pending is not None:
                _chunk(buf, pending, index, res, schemas, verify_crc)
                pending, index = None, {}
            if op == _OP_MESSAGE:
                if length < 22:
                    raise McapScanError(f"invalid message record length {length} at offset {pos}",
                                        pos)
                cid, _seq, log_time, _pub = unpack_msg(buf, body)
                entry = lists.get(cid)
                if entry is None:
                    entry = lists[cid] = ([], [])
                entry[0].append(log_time)
                entry[1].append(buf[body + 22:nxt])
            elif op == _OP_CHUNK:
                if not top:
                    raise McapScanError(f"nested MCAP chunk at offset {pos}", pos)
                pending = (pos, body, nxt)
            elif op == _OP_SCHEMA:
                try:
                    (sid,) = _U16.unpack_from(buf, body)
                    name, _ = _string(buf, body + 2, nxt)
                except (_Truncated, struct.error):
                    raise McapScanError(f"malformed schema record at offset {pos}", pos) from None
                schemas[sid] = name
            elif op == _OP_CHANNEL:
                cid, channel = _channel(buf, body, nxt, pos, schemas)
                res.channels[cid] = channel
            elif top and op in (_OP_DATA_END, _OP_FOOTER):
                res.complete = True
                pos = nxt
                break
            elif op == 0 or op > 0x0F:
                raise McapScanError(f"unknown record opcode 0x{op:02x} at offset {pos}", pos)
            pos = nxt
    except _Truncated:
        # A complete chunk before a cut is still read; its indexes may be incomplete,
        # so it is scanned record by record.
        if pending is not None:
            _chunk(buf, pending, {}, res, schemas, verify_crc)
        raise
    else:
        if pending is not None:
            _chunk(buf, pending, index, res, schemas, verify_crc)
    finally:
        for cid, (stamps, payloads) in lists.items():
            _add(res, cid, stamps, payloads)
    return pos


def _chunk_data(buf: memoryview, body: int, nxt: int, pos: int, verify_crc: bool) -> memoryview:
    """The uncompressed records of the chunk record at ``pos``."""
    if nxt - body < 40:
        raise McapScanError(f"invalid chunk record length {nxt - body} at offset {pos}", pos)
    _start, _stop, size, crc = _CHUNK.unpack_from(buf, body)
    try:
        compression, p = _string(buf, body + 28, nxt)
        if p + 8 > nxt:
            raise _Truncated
        (csize,) = _U64.unpack_from(buf, p)
        if p + 8 + csize > nxt:
            raise _Truncated
    except _Truncated:
        raise McapScanError(f"malformed chunk record at offset {pos}", pos) from None
    data = buf[p + 8:p + 8 + csize]
    if compression:
        codecs = _decompressors()
        if compression not in codecs:
            raise McapScanError(f"unsupported chunk compression {compression!r}", pos)
        try:
            data = memoryview(codecs[compression](bytes(data)))
        except Exception as exc:  # noqa: BLE001 - any codec error is a corrupt chunk
            raise McapScanError(f"chunk at offset {pos} does not decompress "
                                f"({type(exc).__name__})", pos) from None
    if len(data) != size:
        raise McapScanError(f"chunk at offset {pos}: {len(data)} bytes, expected {size}", pos)
    if verify_crc and crc and crc32(data) != crc:
        raise McapScanError(f"chunk at offset {pos}: CRC mismatch", pos)
    return data


def _message_index(buf: memoryview, body: int, nxt: int, pos: int) -> tuple[int, np.ndarray]:
    """``(channel id, (K, 2) array of (log time, offset))`` of a MessageIndex record."""
    if nxt - body < 6:
        raise McapScanError(f"malformed message index at offset {pos}", pos)
    (cid,) = _U16.unpack_from(buf, body)
    (nbytes,) = _U32.unpack_from(buf, body + 2)
    if nbytes % 16 or body + 6 + nbytes > nxt:
        raise McapScanError(f"malformed message index at offset {pos}", pos)
    entries = np.frombuffer(buf, dtype="<u8", count=nbytes // 8, offset=body + 6)
    return cid, entries.reshape(-1, 2)


def _chunk(buf: memoryview, record: tuple[int, int, int], index: dict[int, np.ndarray],
           res: ScanResult, schemas: dict[int, str], verify_crc: bool) -> None:
    """Read one chunk (vectorized through its message index when it has one) into ``res``."""
    pos, body, nxt = record
    data = _chunk_data(buf, body, nxt, pos, verify_crc)
    part = ScanResult(chunks=1)
    if not index or not _chunk_indexed(data, index, part, schemas):
        part = ScanResult(chunks=1)
        try:
            _records(data, 0, len(data), part, schemas, top=False)
        except _Truncated:
            raise McapScanError(f"corrupt chunk at offset {pos} (a record overruns it)",
                                pos) from None
        except McapScanError as exc:
            raise McapScanError(f"corrupt chunk at offset {pos} ({exc})", pos) from None
    res.merge(part)


def _chunk_indexed(data: memoryview, index: dict[int, np.ndarray], res: ScanResult,
                   schemas: dict[int, str]) -> bool:
    """Vectorized read of an indexed chunk; False if the index does not fit the records."""
    size = len(data)
    u8 = np.frombuffer(data, dtype=np.uint8)
    cids = np.concatenate([np.full(e.shape[0], cid, dtype=np.int64) for cid, e in index.items()])
    offs = np.concatenate([e[:, 1] for e in index.values()]).astype(np.int64)
    if offs.size == 0:
        return False
    order = np.argsort(offs, kind="stable")
    offs, cids = offs[order], cids[order]
    if offs[0] < 0 or offs[-1] + 31 > size:
        return False
    head = u8[offs[:, None] + np.arange(11)]
    lengths = head[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64)
    rec_cid = head[:, 9:11].copy().view("<u2")[:, 0]
    ends = offs + 9 + lengths
    if np.any(head[:, 0] != _OP_MESSAGE) or np.any(rec_cid != cids) or np.any(lengths < 22) \
            or ends[-1] > size or np.any(ends[:-1] > offs[1:]):
        return False
    # Records between the indexed messages (schemas, channels): read one by one.
    starts = np.concatenate([[0], ends])
    stops = np.concatenate([offs, [size]])
    for lo, hi in zip(starts[starts < stops], stops[starts < stops]):
        try:
            _records(data, int(lo), int(hi), res, schemas, top=False)
        except (_Truncated, McapScanError):
            return False
    stamps_all = u8[(offs + 15)[:, None] + np.arange(8)].copy().view("<u8")[:, 0]
    for cid in np.unique(cids):
        sel = cids == cid
        o, ln = offs[sel], lengths[sel]
        if np.all(ln == ln[0]):
            width = int(ln[0]) - 22
            matrix = u8[(o + 31)[:, None] + np.arange(width)] if width else \
                np.zeros((o.size, 0), dtype=np.uint8)
            _add(res, int(cid), stamps_all[sel].astype(np.int64), matrix)
        else:
            _add(res, int(cid), stamps_all[sel].astype(np.int64).tolist(),
                 [data[int(a) + 31:int(a) + 9 + int(b)] for a, b in zip(o, ln)])
    return True


def payload_list(parts: list) -> list:
    """The payloads of a channel's parts as one list of bytes-like objects."""
    out: list = []
    for part in parts:
        if isinstance(part, np.ndarray):
            out.extend(memoryview(row) for row in part)
        else:
            out.extend(part)
    return out


def payload_matrix(parts: list) -> np.ndarray | None:
    """The payloads of a channel's parts as one (K, L) uint8 matrix, if they all have length L."""
    mats = [p for p in parts if isinstance(p, np.ndarray)]
    if len(mats) != len(parts) or not mats:
        return None
    if len({m.shape[1] for m in mats}) != 1:
        return None
    return mats[0] if len(mats) == 1 else np.concatenate(mats)


def _scan_body(buf: memoryview, pos: int, res: ScanResult, schemas: dict[int, str],
               stop_at_damage: bool, verify_crc: bool) -> None:
    """Scan the records from ``pos`` on; set ``bytes_used``, ``complete``, ``stop_reason``."""
    size = len(buf)
    try:
        res.bytes_used = _records(buf, pos, size, res, schemas, top=True, verify_crc=verify_crc)
    except _Truncated as cut:
        at = cut.args[0] if cut.args else pos
        res.bytes_used = at
        res.stop_reason = f"the file ends inside a record at byte {at} of {size} " \
                          "(cut or not closed)"
    except McapScanError as exc:
        if not stop_at_damage or exc.offset is None:
            raise
        res.bytes_used = exc.offset
        res.stop_reason = f"damaged record at byte {exc.offset} of {size}: {exc}"


def scan_mcap(path: str | Path, *, stop_at_damage: bool = False,
              verify_crc: bool = False) -> ScanResult:
    """Read every message of an MCAP file (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    stop_at_damage : bool
        A malformed record ends the scan (``complete`` False, ``stop_reason`` says
        where) instead of raising; everything before it is kept.
    verify_crc : bool
        Check each chunk's CRC where the writer stored one (rosbags stores none).

    Returns
    -------
    ScanResult
        ``complete`` is False when the file was cut (``stop_reason`` says where).

    Raises
    ------
    McapScanError
        Not an MCAP file, or (without ``stop_at_damage``) a malformed record before
        the point of truncation.
    OSError
        The file cannot be read.
    """
    data = Path(path).read_bytes()
    res = ScanResult(file_size=len(data))
    if not data:
        raise McapScanError("the file is empty (0 bytes)")
    if data[:8] != MAGIC:
        raise McapScanError("not an MCAP file (bad magic)")
    if len(data) < 17 or data[8] != _OP_HEADER:
        res.stop_reason = "the file ends inside the MCAP header"
        return res
    _scan_body(memoryview(data), 8, res, {}, stop_at_damage, verify_crc)
    if not res.complete and not res.stop_reason:
        res.stop_reason = f"no end-of-data record: the file ends after byte {res.bytes_used}"
    return res


class McapTail:
    """Follow an MCAP file while it is written: the messages of its complete records so far.

    Each :meth:`poll` reads only what was appended since the previous call, up to
    the last complete record. The recorder writes a complete chunk every
    ``flush_period`` s, so a live recording can be followed about that late.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file being written.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.offset = 8           # after the magic
        self.channels: dict[int, Channel] = {}
        self._schemas: dict[int, str] = {}

    def poll(self) -> list[tuple[str, int, memoryview]]:
        """New ``(topic, log_time_ns, payload)`` messages since the last call, by log time."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except OSError:
            return []
        part = ScanResult(channels=self.channels)
        _scan_body(memoryview(data), 0, part, self._schemas, stop_at_damage=False,
                   verify_crc=False)
        self.offset += part.bytes_used
        out = []
        for cid, parts in part.stamps.items():
            topic = self.channels[cid].topic if cid in self.channels else ""
            stamps = np.concatenate([np.asarray(p, dtype=np.int64) for p in parts])
            out.extend(zip([topic] * stamps.size, stamps.tolist(),
                           payload_list(part.payloads[cid])))
        out.sort(key=lambda item: item[1])
        return out
