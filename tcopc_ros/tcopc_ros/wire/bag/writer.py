"""Write rosbag2 bags the way the recorder does (rosbags ``Writer``; no rclpy import).

One place for everything a bag of this package holds besides the payloads: format
version 9, message definitions and type hashes from the ROS 2 Jazzy type store,
the QoS each topic is published with (``offered_qos_profiles``, from
:data:`tcopc_ros.wire.topics.QOS`), custom data, and the periodic chunk flush that
makes a killed recording recoverable (:class:`ChunkFlusher`). The recorder node,
the offline simulator (``tcopc_sim --bag``), the synthetic bags of the tests and
the recovery of a torn bag all write through :class:`BagWriter`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import lru_cache
from pathlib import Path

from .. import topics as T

__all__ = ["STORAGES", "BagWriter", "ChunkFlusher", "bag_qos", "full_topic", "qos_kind",
           "recorded_topics", "typestore", "write_messages"]

#: rosbag2 storage plugins a bag can be written with.
STORAGES = ("mcap", "sqlite3")


@lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Jazzy type store of rosbags (message definitions and type hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def qos_kind(topic: str) -> str:
    """The :data:`~tcopc_ros.wire.topics.QOS` kind a topic (relative name) is published with."""
    if topic in (T.RUN_INFO, T.RELAY_INFO):
        return "latched"
    if topic == T.DIAGNOSTICS:
        return "diagnostics"
    if topic in (T.HUB_STATE, T.RELAY_LOG) or topic.endswith("/follower_state") \
            or topic.endswith("/port_state"):
        return "analysis"
    return "stream"


def bag_qos(kind: str):
    """The offered QoS of a topic kind, as rosbags stores it in the bag metadata."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    spec = T.QOS[kind]
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, spec.depth,
               QosReliability.RELIABLE if spec.reliability == "reliable"
               else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if spec.durability == "transient_local"
               else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def recorded_topics(names: list[str], links: bool = True,
                    fanout: bool = False) -> list[tuple[str, str]]:
    """(topic, type) the recorder records: the run's topics and the relay's ``relay/info``
    (``fanout``: the hub's commands on ``hub/cmd_out``, see :data:`topics.HUB_CMD`)."""
    return [*T.network_topics(names, links=links, fanout=fanout), (T.RELAY_INFO, T.STRING)]


class ChunkFlusher:
    """Close the pending MCAP chunk of a rosbags ``Writer`` and flush the file to the OS.

    Uses rosbags' MCAP storage internals (``Writer.storage``: ``chunk``,
    ``close_chunk()``, ``bio``; rosbags 0.11). When they are missing (another
    storage or rosbags version) :attr:`available` is False and :meth:`flush`
    does nothing: the bag is still complete after a normal close.
    """

    def __init__(self, writer) -> None:
        self.storage = getattr(writer, "storage", None)
        st = self.storage
        self.available = bool(st is not None and hasattr(st, "close_chunk")
                              and hasattr(st, "chunk") and hasattr(st, "bio")
                              and hasattr(getattr(st, "chunk", None), "bio"))
        self.flushes = 0

    def flush(self, force: bool = False) -> bool:
        """Write the pending chunk (if it holds messages, or ``force``) and flush; True if so."""
        if not self.available:
            return False
        st = self.storage
        chunk = st.chunk
        if not chunk.msgs and not (force and chunk.bio.tell()):
            return False
        if not chunk.msgs:
            # a chunk of schema/channel records only: MCAP writers give it times 0
            chunk.message_start_time = 0
            chunk.message_end_time = 0
        st.close_chunk()
        st.bio.flush()
        self.flushes += 1
        return True


class BagWriter:
    """A rosbag2 bag being written (format version 9, ROS 2 Jazzy type store).

    Parameters
    ----------
    path : str or Path
        Bag folder to create; it must not exist (rosbags names the storage file
        after it: ``path/<name>.mcap``).
    storage : str
        ``"mcap"`` (default) or ``"sqlite3"``.

    Raises
    ------
    OSError
        The folder cannot be created.
    rosbags.rosbag2.WriterError
        The folder exists.

    Notes
    -----
    :attr:`write` is rosbags' ``Writer.write`` itself (``write(connection, stamp_ns,
    cdr_bytes)``): the recorder's per-message path has no extra call.
    """

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise ValueError(f"storage: expected one of {STORAGES}, got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(self.path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.write = self.writer.write
        self.flusher = ChunkFlusher(self.writer)

    def add_topic(self, topic: str, msgtype: str, qos: str | Sequence | None = "stream"):
        """Add a topic (its full name) and return its connection for :attr:`write`.

        ``qos`` is a :data:`~tcopc_ros.wire.topics.QOS` kind (see :func:`qos_kind`),
        a list of rosbags ``Qos`` profiles, or None (no profile stored).
        """
        profiles = [bag_qos(qos)] if isinstance(qos, str) else list(qos or [])
        return self.writer.add_connection(topic, msgtype, typestore=typestore(),
                                          offered_qos_profiles=profiles)

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``metadata.yaml`` custom-data entry (e.g. ``tcopc_ros.recorder: "1"``)."""
        self.writer.set_custom_data(key, value)

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and ``metadata.yaml``."""
        self.writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def full_topic(namespace: str, topic: str) -> str:
    """The full name of a relative topic under ``namespace`` (absolute names stay)."""
    if topic.startswith("/"):
        return topic
    ns = namespace.rstrip("/")
    return f"{ns}/{topic}" if ns else f"/{topic}"


def write_messages(path: str | Path, topics: Sequence[tuple[str, str, str | Sequence | None]],
                   messages: Iterable[tuple[int, int, bytes]], *, storage: str = "mcap",
                   custom_data: dict[str, str] | None = None) -> Path:
    """Write a whole bag at once.

    Parameters
    ----------
    path : str or Path
        Bag folder to create.
    topics : list of (topic, type, qos)
        Full topic names, ROS types and QoS (see :meth:`BagWriter.add_topic`).
    messages : iterable of (stamp_ns, topic index, cdr bytes)
        Written in the order given (sort by stamp first for a bag in time order).
    storage : str
        ``"mcap"`` or ``"sqlite3"``.
    custom_data : dict, optional
        ``metadata.yaml`` custom data.
    """
    with BagWriter(path, storage) as bag:
        conns = [bag.add_topic(topic, msgtype, qos) for topic, msgtype, qos in topics]
        write = bag.write
        for stamp, index, data in messages:
            write(conns[index], stamp, data)
        for key, value in (custom_data or {}).items():
            bag.set_custom_data(key, value)
    return Path(path)
