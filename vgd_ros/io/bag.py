"""Reading and writing rosbag2 MCAP bags with the vgd_ros typestore.

Bags written here are what ``ros2 bag record`` writes (DESIGN §8): a folder with ``metadata.yaml``
(version 9, storage ``mcap``, the offered QoS of every topic) and one ``.mcap`` file whose schemas
carry the full message definitions, so ``rosbags.highlevel.AnyReader``, the ``mcap`` library and
``ros2 bag play`` all read them.

Nothing written is lost to a kill or a full disk: the writer puts out a chunk (with its CRC) at
least every :data:`CHUNK_BYTES` or :data:`FLUSH_INTERVAL_S` and keeps ``metadata.yaml`` current
from the start. A reader finds the damage of a file (no footer, truncated, a CRC mismatch, a
schema of another encoding: :mod:`vgd_ros.io.mcap_file`), says once what it skips, and reads the
rest from a recovered copy; :func:`repair_bag` rebuilds the bag in place (``vgd info --repair``).
"""

from __future__ import annotations

import array
import contextlib
import errno
import functools
import importlib
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9
from ruamel.yaml import YAML

from vgd_ros.errors import BagError
from vgd_ros.io.bag_metadata import (
    TopicRecord,
    check_metadata,
    metadata_yaml,
    serialized_metadata,
    write_metadata,
)
from vgd_ros.io.mcap_file import McapScan, recover, scan
from vgd_ros.io.typestore import vgd_typestore

__all__ = [
    "COMPRESSIONS",
    "QOS_LATCHED",
    "QOS_RELIABLE",
    "QOS_SENSOR",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "TopicSummary",
    "find_topic",
    "message_class",
    "repair_bag",
]

_log = logging.getLogger(__name__)

#: A chunk is written out (and ``metadata.yaml`` brought up to date) once it holds this many
#: bytes of messages, or ...
CHUNK_BYTES = 1 << 20
#: ... this many seconds after the previous one: a kill loses at most that much.
FLUSH_INTERVAL_S = 1.0
#: Chunk compressions a writer offers. zstd shrinks `vgd run`'s outputs 12× (64³ grids, mostly
#: empty) for about 3 ms per MB; camera images, noisy, only 1.2× for the same time.
COMPRESSIONS = {
    "none": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}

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

    Use as a context manager. The bag is closed — summary and ``metadata.yaml`` written — on
    every exit, including Ctrl-C and errors. Before that, every chunk put out (at least every
    :data:`CHUNK_BYTES` or :data:`FLUSH_INTERVAL_S`) is in the file with its CRC and counted in
    ``metadata.yaml``, so a kill or a full disk loses at most the chunk being filled. A write
    that fails (ENOSPC) raises :class:`~vgd_ros.errors.BagError` in one line; what was written
    stays readable.

    Args:
        path: the bag folder to create.
        overwrite: replace an existing folder instead of refusing.
        compression: of the MCAP chunks, one of :data:`COMPRESSIONS` (rosbag2's MCAP storage,
            Foxglove and the mcap tools read all three).
    """

    def __init__(
        self, path: str | Path, *, overwrite: bool = False, compression: str = "none"
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(
                f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}"
            )
        self._compression = COMPRESSIONS[compression]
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
        self._file_name = f"{self.path.name}.mcap"
        self._topics: dict[str, TopicRecord] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._pending_bytes = 0
        self._last_flush = time.monotonic()
        self._stream = None
        self._mcap: McapWriter | None = None
        self._failed = False

    def __enter__(self) -> BagWriter:
        try:
            self.path.mkdir()
            self._stream = open(self.path / self._file_name, "xb")
            self._mcap = McapWriter(
                self._stream, chunk_size=2 * CHUNK_BYTES, compression=self._compression
            )
            self._mcap.start(profile="ros2", library="vgd_ros")
            self._write_metadata()
        except OSError as err:
            raise BagError(f"cannot create output bag {str(self.path)!r}: {err}") from None
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Finish the bag; safe to call twice. After a failed write it adds nothing (the disk
        is full: the summary would not fit either) and keeps the last ``metadata.yaml``."""
        writer, self._mcap = self._mcap, None
        if writer is None:
            return
        try:
            if not self._failed:
                writer.add_metadata("rosbag2", {"serialized_metadata": self._serialized()})
                writer.finish()
            self._stream.close()
            if not self._failed:
                self._write_metadata()
        except OSError as err:
            with contextlib.suppress(OSError):  # the buffered tail did not fit either
                self._stream.close()
            if not self._failed:
                self._failed = True
                raise self._error(err) from None

    def add_topic(self, topic: str, msgtype: str, qos: Qos = QOS_RELIABLE) -> None:
        """Declare a topic before writing to it (a second call with the same topic is ignored)."""
        if topic in self._topics:
            return
        writer = self._open_writer()
        if msgtype not in self._schemas:
            msgdef, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
        self._channels[topic] = writer.register_channel(
            topic, "cdr", self._schemas[msgtype], {"offered_qos_profiles": _qos_text(qos)}
        )
        self._topics[topic] = TopicRecord(
            topic, msgtype, [qos], self._typestore.hash_rihs01(msgtype)
        )

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._topics)

    def write(self, topic: str, log_time_ns: int, message: Any) -> None:
        """Serialize an rclpy message object to CDR (the bytes a publisher sends) and write it.

        The typestore serializes it, not rclpy: rclpy's ``serialize_message`` leaves the CDR
        alignment padding uninitialized (whatever was in memory), so the same message would
        give different bytes from run to run; the typestore zeroes it (the same layout
        otherwise), and reading the rclpy message directly costs a fifth of serializing it
        twice and parsing it once.
        """
        msgtype = self._record(topic).msgtype
        canonical = self._typestore.serialize_cdr(_CdrView(message), msgtype)
        self.write_raw(topic, log_time_ns, canonical)

    def write_raw(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        """Write already serialized CDR bytes."""
        record = self._record(topic)
        writer = self._open_writer()
        try:
            writer.add_message(self._channels[topic], log_time_ns, bytes(data), log_time_ns)
        except OSError as err:
            self._failed = True
            raise self._error(err) from None
        record.count += 1
        start = self._start_ns
        self._start_ns = log_time_ns if start is None else min(start, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)
        self._pending_bytes += len(data)
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Put out the chunk being filled if it is :data:`CHUNK_BYTES` large or older than
        :data:`FLUSH_INTERVAL_S` (a recorder calls this while waiting for messages)."""
        if self._mcap is None or self._failed or not self._pending_bytes:
            return
        if (
            self._pending_bytes < CHUNK_BYTES
            and time.monotonic() - self._last_flush < FLUSH_INTERVAL_S
        ):
            return
        try:
            self._mcap.flush()
            self._write_metadata()
        except OSError as err:
            self._failed = True
            raise self._error(err) from None
        self._pending_bytes = 0
        self._last_flush = time.monotonic()

    def _open_writer(self) -> McapWriter:
        if self._mcap is None:
            raise BagError(f"bag {str(self.path)!r} is not open for writing")
        if self._failed:
            raise BagError(f"bag {str(self.path)!r}: an earlier write failed, no more is written")
        return self._mcap

    def _record(self, topic: str) -> TopicRecord:
        try:
            return self._topics[topic]
        except KeyError:
            raise BagError(f"topic {topic!r} was not added to bag {str(self.path)!r}") from None

    def _error(self, err: OSError) -> BagError:
        name = errno.errorcode.get(err.errno or 0, "error")
        written = sum(t.count for t in self._topics.values())
        return BagError(
            f"output bag {str(self.path)!r}: {err.strerror or err} ({name}) after {written} "
            "messages: writing stopped, the chunks written before are readable"
        )

    def _times(self) -> tuple[int, int]:
        return (self._start_ns or 0), self._end_ns

    def _serialized(self) -> str:
        return serialized_metadata(self._file_name, list(self._topics.values()), *self._times())

    def _write_metadata(self) -> None:
        text = metadata_yaml(self._file_name, list(self._topics.values()), *self._times())
        write_metadata(self.path, text)


class _CdrView:
    """An rclpy message as the typestore's serializer reads it: the same fields, with the
    primitive sequences that rclpy keeps as ``array.array`` seen as numpy arrays (no copy)."""

    __slots__ = ("_message",)

    def __init__(self, message: Any) -> None:
        self._message = message

    def __getattr__(self, name: str) -> Any:
        return _cdr_value(getattr(self._message, name))


def _cdr_value(value: Any) -> Any:
    if isinstance(value, array.array):
        return np.frombuffer(value, dtype=value.typecode)
    if isinstance(value, list):
        return [_cdr_value(item) for item in value]
    if hasattr(type(value), "get_fields_and_field_types") and _holds_arrays(type(value)):
        return _CdrView(value)
    return value


@functools.cache
def _holds_arrays(rclpy_class: type) -> bool:
    """Whether an rclpy message class holds a primitive sequence at any depth (a Point, a
    Header need no view: the typestore reads them as they are)."""
    for kind in rclpy_class.get_fields_and_field_types().values():
        sequence = kind.startswith("sequence<")
        element = kind.removeprefix("sequence<").split(",")[0].rstrip(">").split("[")[0]
        if "/" in element:
            package, name = element.split("/")
            if _holds_arrays(message_class(f"{package}/msg/{name}")):
                return True
        elif sequence and not element.startswith(("string", "wstring")):
            return True
    return False


def _qos_text(qos: Qos) -> str:
    """A QoS profile list as rosbag2 stores it in an MCAP channel's metadata (YAML text)."""
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    stream = StringIO()
    yaml.dump(dump_qos_v9([qos]), stream)
    return stream.getvalue().strip()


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

    Use as a context manager. A missing bag or a bad ``metadata.yaml`` raises
    :class:`~vgd_ros.errors.BagError` with one line naming the file and the field. A damaged
    MCAP file (no footer, truncated, a chunk whose CRC fails, a topic of a non-ROS 2 schema) or
    a missing ``metadata.yaml`` is read from a recovered copy: everything readable, with one
    warning per damage (file, offset, bytes skipped) logged and kept in :attr:`damage`.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag {str(self.path)!r} does not exist")
        files = sorted(self.path.glob("*.mcap")) if self.path.is_dir() else []
        has_metadata = (self.path / "metadata.yaml").is_file()
        if not has_metadata and not files:
            raise BagError(
                f"bag {str(self.path)!r} is not a rosbag2 folder (no metadata.yaml in it)"
            )
        if has_metadata:
            check_metadata(self.path)
        self._typestore = vgd_typestore()
        #: One line per part of the bag that could not be read (empty for a sound bag).
        self.damage: list[str] = []
        self._recovered: tempfile.TemporaryDirectory | None = None
        source = self.path
        if not has_metadata or not all(scan(f).clean for f in files):
            self._recovered = tempfile.TemporaryDirectory(prefix="vgd-recovered-")
            source = Path(self._recovered.name) / self.path.name
            self.damage = _rebuild(self.path, files, source, self._typestore)
            if not has_metadata:
                self.damage.insert(0, f"bag {str(self.path)!r}: no metadata.yaml: rebuilt")
            for line in self.damage:
                _log.warning("%s", line)
        try:
            self._reader = AnyReader([source], default_typestore=self._typestore)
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
        if self._recovered is not None:
            self._recovered.cleanup()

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


def _rebuild(folder: Path, files: list[Path], out: Path, typestore) -> list[str]:
    """Write the readable part of the bag ``folder`` as a complete bag ``out``; return one line
    per damage found."""
    if len(files) != 1:
        raise BagError(
            f"bag {str(folder)!r} holds {len(files)} .mcap files: a damaged bag can be read "
            "only with one"
        )
    (file,) = files
    out.mkdir(parents=True)
    topics: list[TopicRecord] = []

    def metadata(found: McapScan) -> str:
        topics.extend(_topic_records(found, typestore))
        return serialized_metadata(file.name, topics, found.start_ns, found.end_ns)

    found = recover(file, out / file.name, metadata)
    write_metadata(out, metadata_yaml(file.name, topics, found.start_ns, found.end_ns))
    lines = [f"bag {str(folder)!r}: {file.name}: {d.describe()}" for d in found.damage]
    lines += [
        f"bag {str(folder)!r}: {file.name}: topic {topic!r} skipped: {why}"
        for topic, why in found.skipped_topics.items()
    ]
    read = sum(found.counts.values())
    if lines:
        lines[-1] += f"; {read} messages in {found.chunks} chunks read"
    return lines


def _topic_records(found: McapScan, typestore) -> list[TopicRecord]:
    records = []
    for channel in found.channels.values():
        msgtype = found.schemas[channel.schema_id].name
        qos = YAML(typ="safe").load(channel.metadata.get("offered_qos_profiles", "")) or []
        known = msgtype in typestore.fielddefs
        records.append(
            TopicRecord(
                channel.topic,
                msgtype,
                qos if isinstance(qos, list) else [],
                typestore.hash_rihs01(msgtype) if known else "",
                found.counts.get(channel.id, 0),
            )
        )
    return records


def repair_bag(path: str | Path) -> list[str]:
    """Rebuild a damaged bag in place, as ``mcap recover`` and ``ros2 bag reindex`` do: its
    MCAP file rewritten from every readable message with a fresh summary, and
    ``metadata.yaml`` rebuilt from it. What could not be read is dropped; returns one line per
    damage found (empty: the bag was sound and is left as it is)."""
    folder = Path(path)
    files = sorted(folder.glob("*.mcap")) if folder.is_dir() else []
    if not files:
        raise BagError(f"bag {str(folder)!r} has no .mcap file to repair")
    try:
        check_metadata(folder)
        problem = None
    except BagError as err:
        problem = str(err)  # a missing or bad metadata.yaml: rebuilt below
    if problem is None and all(scan(f).clean for f in files):
        return []
    work = Path(tempfile.mkdtemp(prefix=f".{folder.name}.repair-", dir=folder.parent))
    try:
        lines = _rebuild(folder, files, work / folder.name, vgd_typestore())
        os.replace(work / folder.name / files[0].name, files[0])
        os.replace(work / folder.name / "metadata.yaml", folder / "metadata.yaml")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return ([f"{problem}: rebuilt"] if problem else []) + lines
