"""Rebuild a readable bag from a recording whose recorder was killed (no rclpy import).

A recorder stopped by SIGKILL (or a crash, or a power-off after the data reached
the disk) leaves ``bag/bag.mcap`` without its summary and footer and no
``metadata.yaml``: rosbags (and ``ros2 bag``) refuse to open it. The recorder
writes a complete MCAP chunk at least every ``flush_period`` s (0.25 s), so the
file is a sequence of complete records, possibly ending in one torn record.

:func:`recover_bag` reads the complete chunks with the bag reader's salvage
path (:func:`~.reader.salvage_mcap`: the one MCAP scanner, stopping at the first
cut or damaged record, chunk CRCs checked where stored) and writes them into a
new, normal rosbag2 bag with :class:`~.writer.BagWriter` (message definitions and
type hashes from the ROS 2 Jazzy type store; each channel's offered QoS) — by
default in place: the damaged file is kept as ``<name>.mcap.truncated`` next to
the rebuilt ``<name>.mcap`` and ``metadata.yaml``.

What is lost is exactly what never reached the file: the chunk the recorder was
filling (at most ``flush_period + poll_period`` s of data) and whatever was
still queued in its subscriptions. Command line::

    python -m tcopc_ros.wire.bag.recover DIR/bag [--out NEW_BAG]
"""

from __future__ import annotations

import argparse
import heapq
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .reader import BagError, RawBag, salvage_mcap
from .writer import BagWriter

__all__ = ["RecoveryReport", "recover_bag", "bag_is_readable", "main"]

#: ``metadata.yaml`` custom data of a rebuilt bag (the analysis reports it).
RECOVERED_KEY = "tcopc_ros.recovered"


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


def _messages(td, conn):
    """``(stamp, connection, bytes)`` of every message of one salvaged topic, in time order."""
    for k, stamp in enumerate(td.stamps.tolist()):
        yield stamp, conn, td.payload(k)


def _write_bag(raw: RawBag, out: Path) -> dict[str, int]:
    """Write the salvaged topics as a new rosbag2 bag at ``out``, in time order."""
    from rosbags.rosbag2.metadata import parse_qos

    per_topic: dict[str, int] = {}
    with BagWriter(out, "mcap") as bag:
        streams = []
        for td in raw.topics.values():
            try:
                qos = parse_qos(td.qos) if td.qos else []
            except Exception:  # noqa: BLE001 - QoS is informative only
                qos = []
            try:
                conn = bag.add_topic(td.topic, td.msgtype, qos)
            except Exception:  # noqa: BLE001 - a type this type store does not know
                continue
            per_topic[td.topic] = td.count
            streams.append(_messages(td, conn))
        bag.set_custom_data(RECOVERED_KEY, "1")
        write = bag.write
        for stamp, conn, data in heapq.merge(*streams, key=lambda m: m[0]):
            write(conn, stamp, data)
    return per_topic


def _storage_file(bag: Path) -> Path:
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise FileNotFoundError(f"expected one .mcap file in {bag}, found {len(files)}")
    return files[0]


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
        mcap = _storage_file(bag)
        raw = salvage_mcap(mcap)
    except (FileNotFoundError, BagError) as exc:
        return RecoveryReport("failed", bag, reason=f"{why}; {exc}")
    cut = raw.recovered or {}
    report = RecoveryReport("failed", bag, chunks=cut.get("chunks", 0),
                            bytes_total=cut.get("file_size", mcap.stat().st_size),
                            bytes_used=cut.get("bytes_used", mcap.stat().st_size),
                            reason=f"{why}; scan: {cut.get('reason') or 'the data is intact'}")
    bag_dir = mcap.parent
    if out is not None:
        target = Path(out)
        if target.exists():
            report.reason = f"output {target} exists"
            return report
        per_topic = _write_bag(raw, target)
        report.bag = target
    else:
        # rosbags names the file after the folder: build it in a same-named temporary folder
        tmp_root = bag_dir.parent / f".{bag_dir.name}.recover-{os.getpid()}"
        tmp = tmp_root / mcap.stem
        if tmp_root.exists():
            shutil.rmtree(tmp_root)
        tmp_root.mkdir()
        try:
            per_topic = _write_bag(raw, tmp)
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
    report.last_time_ns = max((int(td.stamps[-1]) for td in raw.topics.values()
                               if td.count), default=0)
    return report


def main(argv: list[str] | None = None) -> int:
    prog = "python -m tcopc_ros.wire.bag.recover"
    ap = argparse.ArgumentParser(prog=prog,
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
