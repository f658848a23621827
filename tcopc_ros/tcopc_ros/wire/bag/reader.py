"""Open a rosbag2 bag (MCAP or sqlite3) with rosbags and collect its messages per topic.

Accepted paths: a bag folder (with ``metadata.yaml``), a run folder that holds
``bag/``, or a storage file (``.mcap``, ``.db3``). rosbags opens and validates
the bag (metadata, storage plugin, connections and their message counts); the
payloads of an MCAP bag are then extracted with :func:`~.mcap_scan.scan_mcap`
(same messages, several times faster), those of a sqlite3 bag with one query
per topic on the database connection rosbags opened; both are checked against
rosbags' per-topic counts and fall back to ``Reader.messages()`` (with a
warning) on any disagreement.

A cut MCAP file (a recorder that was killed, a partial copy) does not open in
rosbags; with ``recover=True`` :func:`salvage_mcap` reads every complete chunk
before the cut and :attr:`RawBag.recovered` says how much (the same function
feeds :func:`~.recover.recover_bag`). Every other failure raises
:class:`BagError` with a one-line reason.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import TcopcError
from .. import topics as T
from .mcap_scan import McapScanError, payload_list, payload_matrix, scan_mcap

__all__ = ["BagError", "TopicData", "RawBag", "resolve_bag", "read_bag", "salvage_mcap"]


class BagError(TcopcError):
    """Bad input: a bag that is missing, unreadable, corrupt, empty or lacks a topic."""


@dataclass
class TopicData:
    """All messages of one topic, sorted by timestamp (stable).

    Attributes
    ----------
    name : str
        Topic name relative to the run's namespace (``hub/state``,
        ``link/node1/cmd_out``); absolute names (``/diagnostics``) are kept as they are.
    msgtype : str
        ROS type name, e.g. ``std_msgs/msg/Float64MultiArray``.
    stamps : ndarray of int64, shape (K,)
        Recorder timestamps (reception time), ns since the epoch.
    payloads : list or ndarray
        CDR bytes of each message: a list of bytes-like objects, or a (K, L)
        uint8 matrix when every message has L bytes (fast MCAP path).
    topic : str
        The name as recorded (``/tcopc/hub/state``).
    qos : str
        The offered QoS profiles as the bag stores them (YAML text; MCAP channel
        metadata), "" when not read.
    """

    name: str
    msgtype: str
    stamps: np.ndarray
    payloads: list | np.ndarray
    topic: str = ""
    qos: str = ""

    @property
    def count(self) -> int:
        return len(self.payloads)

    def payload(self, k: int) -> bytes:
        """The CDR bytes of message ``k``."""
        p = self.payloads[k]
        return p.tobytes() if isinstance(p, np.ndarray) else bytes(p)


@dataclass
class RawBag:
    """What was read from one bag.

    Attributes
    ----------
    path : Path
        The bag (folder or storage file) that was opened.
    storage : str
        ``"mcap"`` or ``"sqlite3"``.
    namespace : str
        Namespace of the run's topics (from the ``run/info`` topic), e.g. ``/tcopc``.
    topics : dict
        Relative topic name → :class:`TopicData`.
    message_count : int
        Messages read.
    recovered : dict or None
        Set when a cut MCAP file was partially read: ``reason``, ``bytes_used``,
        ``file_size``, ``messages``, ``chunks``.
    warnings : list of str
    """

    path: Path
    storage: str
    namespace: str
    topics: dict[str, TopicData]
    message_count: int
    recovered: dict | None = None
    warnings: list[str] = field(default_factory=list)


def resolve_bag(path: str | Path) -> tuple[Path, str]:
    """The bag to open for ``path`` and its storage kind (``"mcap"``/``"sqlite3"``).

    Raises
    ------
    BagError
        The path does not exist or is not a bag.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f"{path}: no such file or folder")
    if p.is_dir():
        if not (p / "metadata.yaml").is_file() and (p / "bag").is_dir():
            p = p / "bag"  # a run folder (runner layout: DIR/bag/)
        files = sorted(p.glob("*.mcap")) + sorted(p.glob("*.db3"))
        if (p / "metadata.yaml").is_file():
            kind = "sqlite3" if files and files[0].suffix == ".db3" else "mcap"
            return p, kind
        if len(files) == 1:
            return files[0], "mcap" if files[0].suffix == ".mcap" else "sqlite3"
        if not files:
            raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml, .mcap or .db3 file)")
        raise BagError(f"{path}: several storage files and no metadata.yaml; name one file")
    if p.name == "metadata.yaml":
        return resolve_bag(p.parent)
    if p.suffix == ".mcap":
        return p, "mcap"
    if p.suffix == ".db3":
        return p, "sqlite3"
    raise BagError(f"{path}: not a rosbag2 bag (expected a bag folder, a .mcap or a .db3 file)")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text.rstrip(".")


def _storage_files(reader) -> list[Path]:
    """Storage files behind an open rosbags Reader (directory or single file)."""
    storage = reader.storage
    subs = getattr(storage, "storages", None)
    if subs is None:
        return [Path(storage.path)]
    return [Path(s.path) for s in subs]


def _fast_read(reader, kind: str, expected: dict[str, int],
               warnings: list[str]) -> dict[str, tuple]:
    """Every topic's (stamps, payloads) by the fast path, or {} (then rosbags reads them).

    The fast path's per-topic counts must equal rosbags' (the bag's metadata); any
    failure or disagreement is a warning and an empty result.
    """
    what = "MCAP scan" if kind == "mcap" else "sqlite3 read"
    try:
        if kind == "mcap":
            parts, _channels, _results = _scan_files(_storage_files(reader))
            by_topic = {t: _join(*v) for t, v in parts.items()}
        else:
            by_topic = _sqlite_topics(reader)
    except (McapScanError, OSError, AttributeError, sqlite3.Error) as exc:
        warnings.append(f"fast {what} failed ({_one_line(exc)}); read with rosbags")
        return {}
    counts = {t: len(v[0]) for t, v in by_topic.items()}
    if by_topic and any(counts.get(t, 0) != n for t, n in expected.items() if n):
        warnings.append(f"fast {what} disagrees with the bag's message counts; read with "
                        "rosbags")
        return {}
    return by_topic


def read_bag(path: str | Path, recover: bool = True) -> RawBag:
    """Read every message of a bag, grouped by topic.

    Parameters
    ----------
    path : str or Path
        Bag folder, run folder or storage file.
    recover : bool
        Read what is there in a cut MCAP file (see the module docstring);
        False: a cut file is a BagError.

    Raises
    ------
    BagError
        Missing path, not a bag, unreadable or corrupt storage, no messages.
    """
    from rosbags.rosbag2 import Reader

    target, kind = resolve_bag(path)
    try:
        reader = Reader(target)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags/sqlite/yaml errors all mean "bad bag"
        if kind == "mcap" and recover:
            return _read_cut(target, path, exc)
        raise BagError(f"{path}: cannot open the bag ({_one_line(exc)})") from None
    try:
        conns = list(reader.connections)
        expected = {c.topic: c.msgcount for c in conns}
        types = {c.topic: c.msgtype for c in conns}
        warnings: list[str] = []
        by_topic: dict[str, tuple] = {}
        if not getattr(reader, "compression_mode", None):
            by_topic = _fast_read(reader, kind, expected, warnings)
        if not by_topic:
            for conn, stamp, data in reader.messages():
                entry = by_topic.get(conn.topic)
                if entry is None:
                    entry = by_topic[conn.topic] = ([], [])
                entry[0].append(stamp)
                entry[1].append(data)
    except Exception as exc:  # noqa: BLE001
        if isinstance(exc, BagError):
            raise
        kind_text = "database" if isinstance(exc, sqlite3.Error) else "storage"
        raise BagError(f"{path}: corrupt bag {kind_text} ({_one_line(exc)})") from None
    finally:
        try:
            reader.close()
        except Exception:  # noqa: BLE001
            pass
    return _assemble(target, kind, by_topic, types, {}, None, warnings, path)


def _sqlite_topics(reader) -> dict[str, tuple[list, list]]:
    """All messages per topic through the database connections rosbags opened (one query
    per topic and file instead of one Python object per message)."""
    storage = reader.storage
    subs = getattr(storage, "storages", None) or [storage]
    out: dict[str, tuple[list, list]] = {}
    for sub in subs:
        db = sub.dbconn
        names = [row[0] for row in db.execute("SELECT name FROM topics")]
        for name in names:
            rows = list(db.execute(
                "SELECT messages.timestamp, messages.data FROM messages JOIN topics ON "
                "messages.topic_id = topics.id WHERE topics.name = ? ORDER BY "
                "messages.timestamp", (name,)))
            if rows:
                entry = out.setdefault(name, ([], []))
                stamps, payloads = zip(*rows)
                entry[0].extend(stamps)
                entry[1].extend(payloads)
    return out


def _scan_files(files: list[Path], salvage: bool = False) -> tuple[dict, dict, list]:
    """Scan MCAP files: topic → (stamp parts, payload parts), topic → Channel, scan results.

    Without ``salvage`` every file must be complete (McapScanError otherwise); with it,
    each file is read up to its first cut or damaged record.
    """
    out: dict[str, tuple[list, list]] = {}
    channels: dict = {}
    results = []
    for f in files:
        res = scan_mcap(f, stop_at_damage=salvage, verify_crc=salvage)
        if not salvage and not res.complete:
            raise McapScanError(res.stop_reason)
        results.append(res)
        for cid, channel in res.channels.items():
            channels.setdefault(channel.topic, channel)
            if cid not in res.stamps:
                continue
            entry = out.setdefault(channel.topic, ([], []))
            entry[0].extend(res.stamps[cid])
            entry[1].extend(res.payloads[cid])
    return out, channels, results


def _join(stamp_parts: list, payload_parts: list) -> tuple[np.ndarray, list | np.ndarray]:
    """One stamp array and one payload list/matrix from scanned parts."""
    stamps = np.concatenate([np.asarray(p, dtype=np.int64) for p in stamp_parts]) \
        if stamp_parts else np.zeros(0, dtype=np.int64)
    matrix = payload_matrix(payload_parts)
    return stamps, matrix if matrix is not None else payload_list(payload_parts)


def salvage_mcap(path: str | Path) -> RawBag:
    """Read the complete chunks of an MCAP bag without rosbags (a cut or damaged recording).

    Each ``.mcap`` file of the bag (or the file given) is read up to its first cut or
    damaged record (chunk CRCs are checked where stored). :attr:`RawBag.recovered`
    says how much was read (None when every file was intact); each
    :class:`TopicData` keeps the recorded topic name and offered QoS.

    Raises
    ------
    BagError
        No MCAP file, not an MCAP file, or no complete chunk with messages.
    """
    target = Path(path)
    files = [target] if target.is_file() else sorted(target.glob("*.mcap"))
    if not files:
        raise BagError(f"{path}: no .mcap file to read")
    try:
        parts, channels, results = _scan_files(files, salvage=True)
    except (McapScanError, OSError) as exc:
        raise BagError(f"{path}: {_one_line(exc)}") from None
    by_topic = {t: _join(*v) for t, v in parts.items()}
    details = [f"{f.name}: {r.stop_reason}" for f, r in zip(files, results) if r.stop_reason]
    n = sum(len(v[0]) for v in by_topic.values())
    if n == 0:
        raise BagError(f"{path}: truncated MCAP with no complete chunk, nothing to recover "
                       f"({'; '.join(details) or 'no messages'})")
    recovered = None
    if not all(r.complete for r in results):
        recovered = {"reason": "; ".join(details), "bytes_used": sum(r.bytes_used for r in results),
                     "file_size": sum(r.file_size for r in results), "messages": n,
                     "chunks": sum(r.chunks for r in results)}
    types = {t: c.schema for t, c in channels.items()}
    qos = {t: c.metadata.get("offered_qos_profiles", "") for t, c in channels.items()}
    return _assemble(target, "mcap", by_topic, types, qos, recovered, [], path)


def _read_cut(target: Path, shown: str | Path, exc: BaseException) -> RawBag:
    """:func:`read_bag` of an MCAP bag rosbags refused: its complete chunks, if it was cut."""
    try:
        raw = salvage_mcap(target)
    except BagError as salvage_exc:
        text = str(salvage_exc).removeprefix(f"{target}: ")
        if "nothing to recover" in text:
            raise BagError(f"{shown}: {text}") from None
        raise BagError(f"{shown}: cannot open the bag ({_one_line(exc)}; {text})") from None
    if raw.recovered is None:
        # The data is intact: rosbags refused something else (e.g. metadata.yaml).
        raise BagError(f"{shown}: cannot open the bag ({_one_line(exc)})") from None
    raw.recovered["rosbags_error"] = _one_line(exc)
    r = raw.recovered
    raw.warnings.append(f"truncated MCAP: recovered {r['messages']} messages from "
                        f"{r['chunks']} complete chunk(s) ({r['bytes_used']} of {r['file_size']} "
                        f"bytes); {r['reason']}")
    return raw


def _assemble(target: Path, kind: str, by_topic: dict[str, tuple], types: dict[str, str],
              qos: dict[str, str], recovered: dict | None, warnings: list[str],
              shown: str | Path) -> RawBag:
    total = sum(len(v[0]) for v in by_topic.values())
    if total == 0:
        raise BagError(f"{shown}: the bag contains no messages")
    namespace = ""
    for topic in by_topic:
        if topic == T.RUN_INFO or topic.endswith("/" + T.RUN_INFO):
            namespace = topic[: -len(T.RUN_INFO)].rstrip("/")
    topics: dict[str, TopicData] = {}
    for topic, (stamps, payloads) in by_topic.items():
        rel = topic
        if namespace and topic.startswith(namespace + "/"):
            rel = topic[len(namespace) + 1:]
        elif not namespace and topic.startswith("/") and topic != T.DIAGNOSTICS:
            rel = topic[1:]
        st = np.asarray(stamps, dtype=np.int64)
        if st.size > 1 and np.any(st[1:] < st[:-1]):
            order = np.argsort(st, kind="stable")
            payloads = payloads[order] if isinstance(payloads, np.ndarray) else \
                [payloads[i] for i in order]
            st = st[order]
        if not isinstance(payloads, np.ndarray):
            payloads = list(payloads)
        topics[rel] = TopicData(rel, types.get(topic, ""), st, payloads, topic,
                                qos.get(topic, ""))
    return RawBag(Path(target), kind, namespace, topics, total, recovered, warnings)
