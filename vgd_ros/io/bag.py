"""Reading and writing rosbag2 MCAP bags with the vgd_ros typestore.

Bags written here are what ``ros2 bag record`` writes (DESIGN §8): a folder with ``metadata.yaml``
(version 9, storage ``mcap``, the offered QoS of every topic) and one ``.mcap`` file whose schemas
carry the full message definitions, so ``rosbags.highlevel.AnyReader``, the ``mcap`` library and
``ros2 bag play`` all read them.
"""

from __future__ import annotations

import importlib
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer

from vgd_ros.errors import BagError
from vgd_ros.io.typestore import vgd_typestore

__all__ = [
    "QOS_LATCHED",
    "QOS_RELIABLE",
    "QOS_SENSOR",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "TopicSummary",
    "find_topic",
    "message_class",
]

_NO_TIME = QosTime(sec=0, nsec=0)


def _qos(depth: int, reliability: QosReliability, durability: QosDurability) -> Qos:
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
        deadline=_NO_TIME,
        lifespan=_NO_TIME,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_NO_TIME,
        avoid_ros_namespace_conventions=False,
    )


#: rclpy's ``qos_profile_sensor_data``: images and other high-rate streams.
QOS_SENSOR = _qos(5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
#: Latched topics (rig calibration, the latest model), as tf_static.
QOS_LATCHED = _qos(1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)
#: Results that must not be lost on the way (grids, ellipsoids, joints).
QOS_RELIABLE = _qos(10, QosReliability.RELIABLE, QosDurability.VOLATILE)


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag: ``log_time_ns`` is the time it was recorded."""

    topic: str
    msgtype: str
    log_time_ns: int
    raw: bytes


@dataclass(frozen=True)
class TopicSummary:
    """A topic of a bag: type, number of messages and offered QoS profiles."""

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...]


class BagWriter:
    """Writes a rosbag2 MCAP bag (metadata version 9) with recorded QoS.

    Use as a context manager. The bag is closed — index and ``metadata.yaml`` written — on every
    exit, including Ctrl-C and errors, so what was written until then stays readable.

    Args:
        path: the bag folder to create.
        overwrite: replace an existing folder instead of refusing.
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagError(f"output bag {str(self.path)!r} exists (use --overwrite)")
            _check_replaceable(self.path)
            shutil.rmtree(self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BagError(f"cannot create output bag {str(self.path)!r}: {err}") from None
        self._typestore = vgd_typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Connection] = {}
        self._open = False

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except OSError as err:
            raise BagError(f"cannot create output bag {str(self.path)!r}: {err}") from None
        self._open = True
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Finish the bag; safe to call twice."""
        if self._open:
            self._open = False
            self._writer.close()

    def add_topic(self, topic: str, msgtype: str, qos: Qos = QOS_RELIABLE) -> None:
        """Declare a topic before writing to it (a second call with the same topic is ignored)."""
        if topic in self._connections:
            return
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self._typestore, offered_qos_profiles=[qos]
        )

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._connections)

    def write(self, topic: str, log_time_ns: int, message: Any) -> None:
        """Serialize an rclpy message object to CDR (as a publisher would) and write it.

        rclpy's ``serialize_message`` leaves the CDR alignment padding uninitialized (whatever
        was in memory), so the same message would give different bytes from run to run. One pass
        through the rosbags typestore (same layout, zeroed padding) makes bags reproducible.
        """
        from rclpy.serialization import serialize_message

        connection = self._connection(topic)
        store = self._typestore
        canonical = store.serialize_cdr(
            store.deserialize_cdr(serialize_message(message), connection.msgtype),
            connection.msgtype,
        )
        self._writer.write(connection, log_time_ns, canonical)

    def write_raw(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        """Write already serialized CDR bytes."""
        self._writer.write(self._connection(topic), log_time_ns, data)

    def _connection(self, topic: str) -> Connection:
        try:
            return self._connections[topic]
        except KeyError:
            raise BagError(f"topic {topic!r} was not added to bag {str(self.path)!r}") from None


def find_topic(wanted: str, names: Iterable[str]) -> str | None:
    """The one of ``names`` that is topic ``wanted``, given with or without the leading slash."""
    names = set(names)
    for name in (wanted, wanted.lstrip("/"), "/" + wanted.lstrip("/")):
        if name in names:
            return name
    return None


def _check_replaceable(path: Path) -> None:
    """Raise :class:`BagError` unless ``path`` is a bag folder (or an empty one).

    ``--overwrite`` replaces an earlier output, never a folder of other files (a dataset being
    imported, a results folder given by mistake). A bag folder holds ``metadata.yaml`` and
    ``.mcap`` files; one without the metadata is a bag whose writer was killed.
    """
    if not path.is_dir():
        raise BagError(f"{str(path)!r} is a file, not a bag: not replacing it")
    foreign = sorted(
        p.name for p in path.iterdir() if p.name != "metadata.yaml" and p.suffix != ".mcap"
    )
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise BagError(
            f"{str(path)!r} is not a bag (it holds {foreign[0]!r}{more}): not replacing it"
        )


class BagReader:
    """Reads a rosbag2 bag (MCAP or SQLite 3), deserializing with the vgd_ros typestore.

    Use as a context manager. Opening checks that the bag exists and is complete, and raises
    :class:`~vgd_ros.errors.BagError` with one clear line otherwise.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag {str(self.path)!r} does not exist")
        if not self.path.is_dir() or not (self.path / "metadata.yaml").is_file():
            raise BagError(
                f"bag {str(self.path)!r} is not a rosbag2 folder (no metadata.yaml in it)"
            )
        self._typestore = vgd_typestore()
        try:
            self._reader = AnyReader([self.path], default_typestore=self._typestore)
        except Exception as err:  # rosbags raises several unrelated types for broken bags
            raise BagError(f"bag {str(self.path)!r} cannot be read: {err}") from None

    def __enter__(self) -> BagReader:
        try:
            self._reader.open()
        except Exception as err:
            raise BagError(f"bag {str(self.path)!r} cannot be opened: {err}") from None
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._reader.close()

    @property
    def start_ns(self) -> int:
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        return self._reader.end_time

    def topics(self) -> dict[str, TopicSummary]:
        """Every topic of the bag, by name, sorted."""
        summaries: dict[str, TopicSummary] = {}
        for conn in sorted(self._reader.connections, key=lambda c: c.topic):
            qos = tuple(getattr(conn.ext, "offered_qos_profiles", ()) or ())
            previous = summaries.get(conn.topic)
            count = conn.msgcount + (previous.count if previous else 0)
            summaries[conn.topic] = TopicSummary(conn.topic, conn.msgtype, count, qos)
        return summaries

    def topic_name(self, wanted: str) -> str | None:
        """The bag's name of a topic given with or without the leading slash, None if absent.

        Our bags record relative names (``cam00/image_raw``); ``ros2 bag record`` stores them
        resolved (``/cam00/image_raw``).
        """
        return find_topic(wanted, self.topics())

    def require_topics(self, topics: Iterable[str]) -> None:
        """Raise :class:`BagError` naming the first of ``topics`` the bag lacks."""
        have = self.topics()
        for topic in topics:
            if topic not in have:
                raise BagError(f"bag {str(self.path)!r} has no topic {topic!r}")

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order, raw, optionally only those of ``topics``."""
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if wanted is not None and not conns:
            return
        try:
            for conn, log_time, raw in self._reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, log_time, bytes(raw))
        except Exception as err:
            raise BagError(f"bag {str(self.path)!r} is damaged: {err}") from None

    def deserialize(self, message: BagMessage) -> Any:
        """The rclpy message object of a raw message (as a subscriber would receive it)."""
        from rclpy.serialization import deserialize_message

        try:
            return deserialize_message(message.raw, message_class(message.msgtype))
        except Exception as err:
            raise BagError(
                f"bag {str(self.path)!r}: a {message.msgtype} message on {message.topic!r} "
                f"cannot be deserialized: {err}"
            ) from None

    def read(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """Messages with their rclpy message objects, in log-time order."""
        for message in self.messages(topics):
            yield message, self.deserialize(message)


def message_class(msgtype: str) -> type:
    """The rclpy message class of a type name such as ``sensor_msgs/msg/Image``."""
    package, _, name = msgtype.rpartition("/msg/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError, ValueError):
        raise BagError(f"message type {msgtype!r} is not installed") from None
