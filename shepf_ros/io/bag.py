"""Bag input and output without a ROS runtime, through the ``rosbags`` library.

Reading: ROS 1 ``.bag`` files and rosbag2 recordings (a directory with ``metadata.yaml``, or a
lone ``.db3`` / ``.mcap`` storage file) through :class:`rosbags.highlevel.AnyReader`. Message
definitions stored in the bag are used; the ROS 2 Jazzy typestore is the default. A message
that cannot be deserialised is skipped and counted per topic (:attr:`BagReader.skipped`); a
file that cannot be opened at all raises :class:`BagError` with a one-line message.

Writing: rosbag2 (storage ``sqlite3`` or ``mcap``) with the metadata Jazzy's rosbag2 writes:
version 9, ``ros_distro: jazzy`` and each topic's ``offered_qos_profiles`` (by default what
``ros2 bag record`` notes for an rclpy publisher of the default profile: reliable, volatile,
history unknown, infinite durations; a reliable publisher is heard by reliable and best-effort
subscribers alike on ``ros2 bag play``). Messages are built from the Jazzy typestore and
serialised with ``typestore.serialize_cdr``. :class:`BagWriter` is a context manager that always closes
the bag (writes ``metadata.yaml``), also on ``KeyboardInterrupt``, so an interrupted run
leaves a valid bag of what was written.

Times are integers in nanoseconds at this API (the bag's own unit); ``stamp_to_ns`` and
``ns_to_stamp`` convert header stamps.
"""
from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

STORAGE_FORMATS = ("sqlite3", "mcap")
ROSBAG2_VERSION = 9  # what Jazzy's rosbag2 writes
ROS_DISTRO = "jazzy"
_INFINITE = QosTime(sec=9223372036, nsec=854775807)  # RMW_DURATION_INFINITE, as rosbag2 writes it


def recorded_qos(reliability: str = "reliable", durability: str = "volatile") -> Qos:
    """A publisher's QoS as ``ros2 bag record`` notes it from discovery (Jazzy): history unknown,
    depth 0, the publisher's reliability and durability, infinite deadline, lifespan and lease."""
    return Qos(history=QosHistory.UNKNOWN, depth=0, reliability=QosReliability[reliability.upper()],
               durability=QosDurability[durability.upper()], deadline=_INFINITE, lifespan=_INFINITE,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
               avoid_ros_namespace_conventions=False)


RELIABLE_QOS = recorded_qos("reliable")  # rclpy's default publisher profile (the estimator's outputs)
SENSOR_DATA_QOS = recorded_qos("best_effort")  # the sensor-data profile (the bridge's outputs)
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
# Everything the storage layer raises for an unreadable, truncated or corrupt file.
_READ_ERRORS = (AnyReaderError, Ros1ReaderError, Ros2ReaderError, OSError, ValueError, KeyError, EOFError)


class BagError(Exception):
    """A bag that cannot be read or written; the message is one line, fit for a CLI user."""


@lru_cache(maxsize=1)
def jazzy_typestore():
    """The rosbags typestore with the ROS 2 Jazzy message definitions (shared, cached)."""
    return get_typestore(Stores.ROS2_JAZZY)


def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time``-like object (``sec``, ``nanosec``) -> integer ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(t_ns: int):
    """Integer ns (>= 0) -> Jazzy ``builtin_interfaces/msg/Time``."""
    t_ns = int(t_ns)
    if t_ns < 0:
        raise ValueError(f"a ROS time stamp cannot be negative, got {t_ns} ns")
    time_cls = jazzy_typestore().types["builtin_interfaces/msg/Time"]
    return time_cls(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def seconds_to_ns(t_s: float) -> int:
    """Seconds (float) -> integer ns, rounded to the nearest ns."""
    return int(round(float(t_s) * 1e9))


def is_bag_path(path: Path) -> bool:
    """True when ``path`` looks like something :class:`BagReader` can open (by name only)."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file() or any(path.glob("*.db3")) or any(path.glob("*.mcap"))
    return path.suffix.lower() in BAG_SUFFIXES


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, ROS 2 message type name (``pkg/msg/Type``), message count."""

    topic: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class BagMessage:
    """One deserialised message: topic, type name, the bag's record time [ns] and the message."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


class BagReader:
    """Read any bag :class:`rosbags.highlevel.AnyReader` accepts.

    Use as a context manager. ``topics`` maps topic -> :class:`TopicInfo` (several connections
    of one topic are merged). :meth:`messages` yields :class:`BagMessage` in record-time
    order; undecodable messages are skipped and counted in ``skipped`` (topic -> count).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"no such file or directory: {self.path}")
        if not is_bag_path(self.path):
            raise BagError(
                f"unknown input format: {self.path} (expected a rosbag2 directory, .db3, .mcap or ROS 1 .bag)"
            )
        self.skipped: Counter[str] = Counter()
        try:
            self._reader = AnyReader([self.path], default_typestore=jazzy_typestore())
            self._reader.open()
        except _READ_ERRORS as exc:
            raise BagError(f"cannot read {self.path}: {_one_line(exc)}") from exc
        self.topics: dict[str, TopicInfo] = {}
        for conn in self._reader.connections:
            old = self.topics.get(conn.topic)
            count = conn.msgcount + (old.count if old else 0)
            self.topics[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count)

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the underlying files (idempotent)."""
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None

    @property
    def start_ns(self) -> int:
        """Record time of the first message [ns]."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Record time just after the last message [ns]."""
        return int(self._reader.end_time)

    @property
    def duration_s(self) -> float:
        """Recorded time span [s]."""
        return max(0, self.end_ns - self.start_ns) * 1e-9

    @property
    def message_count(self) -> int:
        """Total number of messages on all topics."""
        return sum(info.count for info in self.topics.values())

    def describe(self) -> str:
        """One line listing the topics and their types, for error messages."""
        if not self.topics:
            return "no topics"
        return ", ".join(f"{t.topic} [{t.msgtype}, {t.count}]" for t in self.topics.values())

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Deserialised messages on ``topics`` (default all), in record-time order.

        A corrupt record raises :class:`BagError` only when the storage itself fails; a message
        whose payload does not deserialise is skipped and counted in ``skipped``.
        """
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            for conn, log_ns, raw in self._reader.messages(connections=conns):
                try:
                    msg = self._reader.deserialize(raw, conn.msgtype)
                except Exception:  # any decoding failure means a corrupt message
                    self.skipped[conn.topic] += 1
                    continue
                yield BagMessage(conn.topic, conn.msgtype, int(log_ns), msg)
        except _READ_ERRORS as exc:
            raise BagError(f"cannot read {self.path}: {_one_line(exc)}") from exc


class BagWriter:
    """Write a rosbag2 (``sqlite3`` or ``mcap``) with Jazzy message types.

    ``out_dir`` must not exist (rosbag2's rule); its parent is created. Topics are added on
    first use with :meth:`add_topic` (offered QoS ``default_qos`` unless one is given);
    :meth:`write` takes a typestore message object and the record time [ns]. ``counts`` tracks
    messages written per topic.
    """

    def __init__(self, out_dir: str | Path, storage: str = "sqlite3", default_qos: Qos = RELIABLE_QOS):
        if storage not in STORAGE_FORMATS:
            raise BagError(f"unknown storage format {storage!r}: choose one of {', '.join(STORAGE_FORMATS)}")
        self.path = Path(out_dir)
        if self.path.exists():
            raise BagError(f"output bag {self.path} already exists: choose a new directory or delete it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.typestore = jazzy_typestore()
        self.default_qos = default_qos
        self._writer = _JazzyWriter(self.path, version=ROSBAG2_VERSION, storage_plugin=plugin)
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"cannot write {self.path}: {_one_line(exc)}") from exc
        self._connections: dict[str, tuple[Any, str]] = {}
        self.counts: Counter[str] = Counter()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Finish the bag: flush storage and write ``metadata.yaml`` (idempotent)."""
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None

    def add_topic(self, topic: str, msgtype: str, qos: Qos | None = None) -> None:
        """Declare ``topic`` with the Jazzy type ``msgtype`` (e.g. ``sensor_msgs/msg/NavSatFix``),
        offered with ``qos`` (default: ``default_qos``)."""
        if topic in self._connections:
            if self._connections[topic][1] != msgtype:
                raise BagError(f"topic {topic} already has type {self._connections[topic][1]}, not {msgtype}")
            return
        if msgtype not in self.typestore.types:
            raise BagError(f"unknown message type {msgtype} for topic {topic}")
        conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                           offered_qos_profiles=[qos or self.default_qos])
        self._connections[topic] = (conn, msgtype)

    def write(self, topic: str, log_time_ns: int, msg: Any, msgtype: str | None = None) -> None:
        """Serialise ``msg`` (a typestore object) to CDR and append it at ``log_time_ns``."""
        msgtype = msgtype or msg.__msgtype__
        self.add_topic(topic, msgtype)
        conn, _ = self._connections[topic]
        self._writer.write(conn, int(log_time_ns), self.typestore.serialize_cdr(msg, msgtype))
        self.counts[topic] += 1

    def write_raw(self, topic: str, msgtype: str, log_time_ns: int, data: bytes) -> None:
        """Append already-serialised CDR bytes (used to copy messages and in tests)."""
        self.add_topic(topic, msgtype)
        conn, _ = self._connections[topic]
        self._writer.write(conn, int(log_time_ns), bytes(data))
        self.counts[topic] += 1


class _JazzyWriter(Writer):
    """rosbags' writer with ``ros_distro: jazzy`` (rosbags writes its own name there) in both
    copies of the metadata: ``metadata.yaml`` and the one inside the storage file."""

    def close(self) -> None:
        storage = self.storage
        if storage is not None:
            close_storage = storage.close
            storage.close = lambda version, metadata: close_storage(version, _jazzy(metadata))
        super().close()
        self.metapath.write_text(_jazzy(self.metapath.read_text()))


def _jazzy(metadata: str) -> str:
    text, n = re.subn(r"^(\s*)ros_distro: rosbags$", rf"\1ros_distro: {ROS_DISTRO}", metadata, flags=re.M)
    if n != 1:
        raise BagError("cannot set ros_distro in the bag metadata (a rosbags version this code does not "
                       "know)")
    return text


def read_topics(path: str | Path) -> dict[str, TopicInfo]:
    """Topics of the bag at ``path`` (convenience for tests and ``--help`` messages)."""
    with BagReader(path) as reader:
        return dict(reader.topics)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:300]
