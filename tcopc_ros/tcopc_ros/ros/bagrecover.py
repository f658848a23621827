"""Rebuild a readable bag from a recording whose recorder was killed (no rclpy import).

A recorder stopped by SIGKILL (or a crash, or a power-off after the data reached
the disk) leaves ``bag/bag.mcap`` without its summary and footer and no
``metadata.yaml``: rosbags (and ``ros2 bag``) refuse to open it. The recorder
writes a complete MCAP chunk at least every ``flush_period`` s (0.25 s), so the
file is a sequence of complete records, possibly ending in one torn record.

:func:`scan_mcap` reads the records in file order up to the last complete
one (a chunk whose stored size, decompressed size or CRC does not check out ends
the scan), collecting schemas, channels and messages. :func:`recover_bag` writes
them into a new, normal rosbag2 bag with rosbags (message definitions and type
hashes from the ROS 2 Jazzy type store; each channel's offered QoS) — by default
in place: the damaged file is kept as ``<name>.mcap.truncated`` next to the
rebuilt ``<name>.mcap`` and ``metadata.yaml``.

What is lost is exactly what never reached the file: the chunk the recorder was
filling (at most ``flush_period + poll_period`` s of data) and whatever was
still queued in its subscriptions. Command line::

    python -m tcopc_ros.ros.bagrecover DIR/bag [--out NEW_BAG]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from binascii import crc32
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["McapScan", "McapTail", "RecoveryReport", "scan_mcap", "recover_bag",
           "bag_is_readable", "main"]

_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_DATA_END = 0x0F


@dataclass
class McapScan:
    """What :func:`scan_mcap` found in an MCAP file.

    Attributes
    ----------
    schemas : dict
        ``{id: (name, encoding, data)}``.
    channels : dict
        ``{id: (schema_id, topic, message_encoding, metadata)}`` (metadata: ``{str: str}``).
    messages : list
        ``(channel_id, log_time_ns, data)`` in file order.
    chunks : int
        Complete chunks read.
    size : int
        File size, bytes.
    used : int
        Bytes up to the end of the last complete record.
    complete : bool
        True if the file ends with a valid footer (a closed recording).
    stop_reason : str
        Why the scan stopped (``"footer"``, ``"end of file"``, ``"torn record ..."``).
    """

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    chunks: int = 0
    size: int = 0
    used: int = 0
    complete: bool = False
    stop_reason: str = ""


@dataclass
class RecoveryReport:
    """Result of :func:`recover_bag`.

    Attributes
    ----------
    status : str
        ``"intact"`` (the bag already opens: nothing written), ``"recovered"`` or ``"failed"``.
    bag : Path
        The readable bag (the input if intact, else the rebuilt one).
    messages : int
        Messages in the rebuilt bag.
    per_topic : dict
        Message count per topic.
    chunks : int
        Complete chunks read from the damaged file.
    bytes_total, bytes_used : int
        Size of the damaged file and the bytes up to its last complete record.
    last_time_ns : int
        Largest message timestamp recovered, ns since the epoch (0 if none).
    kept_as : Path or None
        Where the damaged file was kept (in-place recovery).
    reason : str
        Why the input was not readable / why recovery failed / why the scan stopped.
    """

    status: str
    bag: Path
    messages: int = 0
    per_topic: dict = field(default_factory=dict)
    chunks: int = 0
    bytes_total: int = 0
    bytes_used: int = 0
    last_time_ns: int = 0
    kept_as: Path | None = None
    reason: str = ""


class _Torn(Exception):
    pass


def _u16(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 2], "little")


def _u32(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 4], "little")


def _u64(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 8], "little")


def _string(b: memoryview, o: int) -> tuple[str, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise _Torn("string past the end of its record")
    return bytes(b[o + 4:o + 4 + n]).decode("utf-8"), o + 4 + n


def _decompress(data: bytes, compression: str) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd  # the wheel rosbags depends on
        return zstd.decompress(data)
    if compression == "lz4":
        from lz4.frame import decompress

        return decompress(data)
    raise _Torn(f"unsupported chunk compression {compression!r}")


def _records(buf: memoryview, scan: McapScan, in_chunk: bool) -> None:
    """Parse the records of ``buf`` (the file body or a chunk's records) into ``scan``."""
    o, end = 0, len(buf)
    while o < end:
        if o + 9 > end:
            raise _Torn(f"record header cut at byte {o}")
        op = buf[o]
        n = _u64(buf, o + 1)
        body_start, body_end = o + 9, o + 9 + n
        if body_end > end:
            raise _Torn(f"record 0x{op:02x} of {n} bytes cut at byte {o}")
        body = buf[body_start:body_end]
        if op == _OP_SCHEMA:
            sid = _u16(body, 0)
            name, p = _string(body, 2)
            encoding, p = _string(body, p)
            dlen = _u32(body, p)
            scan.schemas[sid] = (name, encoding, bytes(body[p + 4:p + 4 + dlen]).decode("utf-8"))
        elif op == _OP_CHANNEL:
            cid, sid = _u16(body, 0), _u16(body, 2)
            topic, p = _string(body, 4)
            encoding, p = _string(body, p)
            mlen = _u32(body, p)
            p += 4
            meta, mend = {}, p + mlen
            while p < mend:
                key, p = _string(body, p)
                value, p = _string(body, p)
                meta[key] = value
            scan.channels[cid] = (sid, topic, encoding, meta)
        elif op == _OP_MESSAGE:
            if n < 22:
                raise _Torn(f"message record of {n} bytes")
            scan.messages.append((_u16(body, 0), _u64(body, 6), bytes(body[22:])))
        elif op == _OP_CHUNK and not in_chunk:
            usize, crc = _u64(body, 16), _u32(body, 24)
            compression, p = _string(body, 28)
            clen = _u64(body, p)
            p += 8
            if p + clen > len(body):
                raise _Torn("chunk data past the end of its record")
            raw = _decompress(bytes(body[p:p + clen]), compression)
            if len(raw) != usize or (crc and crc32(raw) != crc):
                raise _Torn("chunk size or CRC mismatch")
            # parse into a copy first: a chunk counts only if all its records parse
            part = McapScan()
            _records(memoryview(raw), part, True)
            scan.schemas.update(part.schemas)
            scan.channels.update(part.channels)
            scan.messages.extend(part.messages)
            scan.chunks += 1
        elif op == _OP_FOOTER and not in_chunk:
            scan.complete = True
            scan.used = body_end
            scan.stop_reason = "footer"
            return
        # header, message index, chunk index, statistics, metadata, data end: skipped
        o = body_end
        if not in_chunk:
            scan.used = o


def scan_mcap(path: str | Path) -> McapScan:
    """Read an MCAP file record by record up to its last complete record.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.

    Returns
    -------
    McapScan
        Schemas, channels and messages of every complete record; ``stop_reason``
        says where and why the scan ended.
    """
    data = Path(path).read_bytes()
    scan = McapScan(size=len(data))
    if data[:8] != _MAGIC:
        scan.stop_reason = "not an MCAP file (bad magic)"
        return scan
    body = memoryview(data)[8:]
    try:
        _records(body, scan, False)
        if not scan.stop_reason:
            scan.stop_reason = "end of file (no footer)"
    except _Torn as exc:
        scan.stop_reason = f"torn record: {exc}"
    scan.used += 8
    return scan


class McapTail:
    """Read the complete records a recorder has flushed so far, incrementally (a live bag).

    Each :meth:`poll` parses only what was appended since the previous call, up to
    the last complete record, and returns the new messages. The recorder flushes
    a chunk every ``flush_period`` s, so a live recording can be followed with a
    delay of about that much.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file being written.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.offset = 8           # after the magic
        self.schemas: dict = {}
        self.channels: dict = {}

    def topic_ids(self, topic: str) -> set[int]:
        """Channel ids of ``topic`` seen so far."""
        return {cid for cid, ch in self.channels.items() if ch[1] == topic}

    def poll(self) -> list[tuple[int, int, bytes]]:
        """New ``(channel_id, log_time_ns, data)`` messages since the last call."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except OSError:
            return []
        part = McapScan(schemas=self.schemas, channels=self.channels)
        try:
            _records(memoryview(data), part, False)
        except _Torn:
            pass              # the rest is not complete yet: read it next time
        self.offset += part.used
        return part.messages


def bag_is_readable(bag: str | Path) -> tuple[bool, str]:
    """(True, "") if rosbags opens the bag and reads all its messages, else (False, why)."""
    from rosbags.rosbag2 import Reader

    try:
        with Reader(Path(bag)) as reader:
            for _ in reader.messages():
                pass
    except Exception as exc:  # noqa: BLE001 - any failure means "not readable"
        return False, f"{type(exc).__name__}: {exc}"
    return True, ""


def _find_mcap(bag: Path) -> Path:
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise FileNotFoundError(f"expected one .mcap file in {bag}, found {len(files)}")
    return files[0]


def _write_bag(scan: McapScan, out: Path) -> dict:
    """Write the scanned connections and messages as a new rosbag2 bag at ``out``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns, per_topic = {}, {}
    try:
        for cid in sorted(scan.channels):
            sid, topic, encoding, meta = scan.channels[cid]
            msgtype = scan.schemas.get(sid, ("", "", ""))[0]
            try:
                qos = parse_qos(meta.get("offered_qos_profiles", "")) \
                    if meta.get("offered_qos_profiles") else []
            except Exception:  # noqa: BLE001 - QoS is informative only
                qos = []
            try:
                conns[cid] = writer.add_connection(topic, msgtype, typestore=typestore,
                                                   serialization_format=encoding or "cdr",
                                                   offered_qos_profiles=qos)
            except Exception:  # noqa: BLE001 - a type this type store does not know
                continue
            per_topic[topic] = 0
        writer.set_custom_data("tcopc_ros.recovered", "1")
        for cid, stamp, data in scan.messages:
            conn = conns.get(cid)
            if conn is None:
                continue
            writer.write(conn, stamp, data)
            per_topic[conn.topic] += 1
    finally:
        writer.close()
    return per_topic


def recover_bag(bag: str | Path, out: str | Path | None = None) -> RecoveryReport:
    """Make a killed recording readable.

    Parameters
    ----------
    bag : str or Path
        The bag folder (or its ``.mcap`` file).
    out : str or Path, optional
        Write the rebuilt bag here (a folder that must not exist). Default: in
        place — ``bag`` gets the rebuilt ``<name>.mcap`` and ``metadata.yaml``,
        the damaged file is kept as ``<name>.mcap.truncated``.

    Returns
    -------
    RecoveryReport
        ``status`` ``"intact"`` if the bag already opens (nothing is written).
    """
    bag = Path(bag)
    ok, why = bag_is_readable(bag)
    if ok:
        return RecoveryReport("intact", bag)
    try:
        mcap = _find_mcap(bag)
    except FileNotFoundError as exc:
        return RecoveryReport("failed", bag, reason=str(exc))
    scan = scan_mcap(mcap)
    report = RecoveryReport("failed", bag, chunks=scan.chunks, bytes_total=scan.size,
                            bytes_used=scan.used, reason=f"{why}; scan: {scan.stop_reason}")
    if not scan.channels:
        report.reason += "; no complete chunk with the channel definitions"
        return report
    bag_dir = mcap.parent
    if out is not None:
        target = Path(out)
        if target.exists():
            report.reason = f"output {target} exists"
            return report
        per_topic = _write_bag(scan, target)
        report.bag = target
    else:
        # rosbags names the file after the folder: build it in a same-named temporary folder
        tmp_root = bag_dir.parent / f".{bag_dir.name}.recover-{os.getpid()}"
        tmp = tmp_root / mcap.stem
        if tmp_root.exists():
            shutil.rmtree(tmp_root)
        tmp_root.mkdir()
        try:
            per_topic = _write_bag(scan, tmp)
            kept = mcap.with_name(mcap.name + ".truncated")
            os.replace(mcap, kept)
            for item in tmp.iterdir():
                os.replace(item, bag_dir / item.name)
            report.kept_as = kept
        finally:
            shutil.rmtree(tmp_root, ignore_errors=True)
        report.bag = bag_dir
    report.status = "recovered"
    report.per_topic = per_topic
    report.messages = sum(per_topic.values())
    report.last_time_ns = max((m[1] for m in scan.messages), default=0)
    return report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tcopc_ros.ros.bagrecover",
                                 description="Rebuild a readable bag from a killed recording.")
    ap.add_argument("bag", help="bag folder (or its .mcap file)")
    ap.add_argument("--out", help="write the rebuilt bag here instead of in place")
    args = ap.parse_args(argv)
    if not Path(args.bag).exists():
        print(f"bagrecover: error: {args.bag} does not exist", file=sys.stderr)
        return 2
    rep = recover_bag(args.bag, args.out)
    if rep.status == "intact":
        print(f"bagrecover: {rep.bag} is intact; nothing to do")
        return 0
    if rep.status == "failed":
        print(f"bagrecover: could not recover {args.bag}: {rep.reason}", file=sys.stderr)
        return 1
    lost = rep.bytes_total - rep.bytes_used
    print(f"bagrecover: recovered {rep.messages} messages from {rep.chunks} complete chunks "
          f"into {rep.bag}; {lost} trailing bytes were not usable ({rep.reason})")
    for topic, count in sorted(rep.per_topic.items()):
        print(f"  {topic}: {count}")
    if rep.kept_as is not None:
        print(f"bagrecover: the damaged file is kept as {rep.kept_as}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
