"""An MCAP file record by record: where it is damaged, and a copy of what is good.

rosbags reads an MCAP through its summary and footer, so a file whose writer was killed (no
footer), a truncated copy, a chunk index with a flipped byte or a schema of another encoding
make it refuse the whole file. :func:`scan` walks the data section instead, as ``mcap recover``
does: every complete record is read, each chunk's CRC checked (when written: rosbags writes 0),
and what cannot be read is a :class:`Damage` with its offset and size. After a record whose
length runs past the end of the file the scan looks for the next chunk whose CRC holds, so the
chunks after a corrupted length are not lost. :func:`recover` writes the good records into a
new, complete MCAP file. The record layouts are the ``mcap`` library's.
"""

from __future__ import annotations

import mmap
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

__all__ = ["MAGIC", "Damage", "McapScan", "recover", "scan"]

MAGIC = b"\x89MCAP0\r\n"
#: Opcodes of the records the scan reads (the MCAP specification's).
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _DATA_END, _FOOTER = 0x03, 0x04, 0x05, 0x06, 0x0F, 0x02
#: Every opcode the specification defines (0x01 header ... 0x0F data end).
_OPCODES = frozenset(range(0x01, 0x10))
#: Message encodings of the schemas a ROS 2 bag's messages can be deserialized with.
ROS2_SCHEMA_ENCODINGS = ("ros2msg", "ros2idl")
_RECORD_HEADER = 9  # opcode and length


@dataclass(frozen=True)
class Damage:
    """A part of a file that could not be read: ``size`` bytes from ``offset``, and why."""

    offset: int
    size: int
    what: str

    def describe(self) -> str:
        return f"offset {self.offset}: {self.what} ({self.size} bytes skipped)"


@dataclass
class McapScan:
    """What :func:`scan` found. Counts and times are of the readable messages only."""

    path: Path
    size: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    chunks: int = 0
    damage: list[Damage] = field(default_factory=list)
    #: Topic → why its messages are left out (a schema no ROS 2 reader can use).
    skipped_topics: dict[str, str] = field(default_factory=dict)
    #: Whether the file ends with a footer and a summary whose CRC (if written) holds.
    complete: bool = False

    @property
    def clean(self) -> bool:
        """Nothing to repair: rosbags can read the file as it is."""
        return self.complete and not self.damage and not self.skipped_topics


Sink = Callable[[Schema | Channel | Message], None]


def scan(path: Path, sink: Sink | None = None) -> McapScan:
    """Walk ``path``'s records; hand each readable schema, channel and message to ``sink`` in
    file order.

    A channel whose schema is not ros2msg / ros2idl is left out with its messages (its topic
    named in ``skipped_topics``); so are messages of a channel no readable record declares.
    """
    result = McapScan(Path(path), Path(path).stat().st_size)
    if result.size < len(MAGIC):
        result.damage.append(Damage(0, result.size, "the file is shorter than the MCAP magic"))
        return result
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        if data[: len(MAGIC)] != MAGIC:
            result.damage.append(Damage(0, result.size, "no MCAP magic at the start"))
            return result
        _walk(data, result, sink)
    return result


def _walk(data: mmap.mmap, result: McapScan, sink: Sink | None) -> None:
    size, pos = result.size, len(MAGIC)
    in_summary = False
    while pos < size:
        if pos + _RECORD_HEADER > size:
            result.damage.append(Damage(pos, size - pos, "the file ends inside a record header"))
            return
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + _RECORD_HEADER], "little")
        end = pos + _RECORD_HEADER + length
        if end > size or opcode not in _OPCODES:
            what = (
                f"the file ends inside a record of {length} bytes (truncated)"
                if opcode in _OPCODES
                else f"no record starts here (opcode {opcode:#04x})"
            )
            pos = _resume(data, pos, what, result)
            if pos is None:
                return
            continue
        body = data[pos + _RECORD_HEADER : end]
        try:
            records = _records(opcode, body, in_summary)
        except _CrcMismatchError as err:
            # The record's length held, so the walk goes on right after it.
            result.damage.append(Damage(pos, _RECORD_HEADER + length, str(err)))
            records = []
        except Exception as err:  # the mcap library raises several types for a bad record
            what = f"a record that cannot be parsed ({type(err).__name__}: {err})"
            pos = _resume(data, pos, what, result)
            if pos is None:
                return
            continue
        if opcode == _CHUNK:
            result.chunks += 1
        for record in records:
            _take(record, result, sink)
        if opcode == _DATA_END:
            in_summary = True
        elif opcode == _FOOTER:
            footer = Footer.read(ReadDataStream(BytesIO(body)))
            result.complete = _summary_holds(data, pos, footer, result)
            return
        pos = end
    result.damage.append(Damage(size, 0, "no footer: the writer did not finish (killed?)"))


def _resume(data: mmap.mmap, pos: int, what: str, result: McapScan) -> int | None:
    """Record the damage at ``pos`` and return the offset of the next chunk whose CRC holds
    (a record's length or opcode cannot be trusted: the next record is searched for), or None
    when there is none: the rest of the file is skipped."""
    resume = _next_good_chunk(data, pos + 1)
    if resume is not None and "truncated" in what:
        what = what.replace("the file ends inside a record of", "a record length of")
        what = what.replace("(truncated)", "that runs past the end of the file")
    result.damage.append(Damage(pos, (len(data) if resume is None else resume) - pos, what))
    return resume


class _CrcMismatchError(ValueError):
    """A chunk whose data does not give its stored CRC."""


def _parse(opcode: int, body: bytes):
    stream = ReadDataStream(BytesIO(body))
    if opcode == _SCHEMA:
        return Schema.read(stream)
    if opcode == _CHANNEL:
        return Channel.read(stream)
    return Message.read(stream, len(body))


def _records(opcode: int, body: bytes, in_summary: bool) -> list:
    """The schemas, channels and messages of a data-section record (none of other records)."""
    if opcode == _CHUNK:
        chunk = Chunk.read(ReadDataStream(BytesIO(body)))
        if chunk.uncompressed_crc and _crc(chunk) != chunk.uncompressed_crc:
            raise _CrcMismatchError(f"chunk CRC mismatch (stored {chunk.uncompressed_crc:#010x})")
        return breakup_chunk(chunk)
    if opcode in (_SCHEMA, _CHANNEL, _MESSAGE) and not in_summary:
        return [_parse(opcode, body)]
    return []


def _crc(chunk: Chunk) -> int:
    if chunk.compression == "":
        return zlib.crc32(chunk.data)
    from mcap.stream_reader import get_chunk_data_stream

    stream, length = get_chunk_data_stream(chunk)
    return zlib.crc32(stream.read(length))


def _take(record, result: McapScan, sink: Sink | None) -> None:
    if isinstance(record, Schema):
        if record.id in result.schemas:
            return  # repeated in a later chunk
        result.schemas[record.id] = record
    elif isinstance(record, Channel):
        if record.id in result.channels:
            return
        schema = result.schemas.get(record.schema_id)
        if schema is None or schema.encoding not in ROS2_SCHEMA_ENCODINGS:
            why = "no schema" if schema is None else f"schema encoding {schema.encoding!r}"
            result.skipped_topics[record.topic] = why
            return
        result.channels[record.id] = record
    elif isinstance(record, Message):
        channel = result.channels.get(record.channel_id)
        if channel is None:
            return
        first = not result.counts
        result.start_ns = record.log_time if first else min(result.start_ns, record.log_time)
        result.end_ns = record.log_time if first else max(result.end_ns, record.log_time)
        result.counts[channel.id] = result.counts.get(channel.id, 0) + 1
    if sink is not None:
        sink(record)


def _summary_holds(data: mmap.mmap, footer_pos: int, footer: Footer, result: McapScan) -> bool:
    """Whether the summary a reader will trust is intact: its CRC where one is written, else
    each chunk index naming a chunk the scan read."""
    if not footer.summary_start:
        return True  # no summary: rosbags scans the data section itself
    if footer.summary_crc:
        # The CRC covers the summary and the footer up to its own crc field.
        covered = data[footer.summary_start : footer_pos + _RECORD_HEADER + 16]
        if zlib.crc32(covered) != footer.summary_crc:
            what = "summary CRC mismatch (the chunk index is rebuilt from the chunks)"
            size = footer_pos - footer.summary_start
            result.damage.append(Damage(footer.summary_start, size, what))
            return False
        return True
    return _chunk_indexes_hold(data, footer.summary_start, footer_pos, result)


def _chunk_indexes_hold(data: mmap.mmap, start: int, stop: int, result: McapScan) -> bool:
    from mcap.records import ChunkIndex

    pos = start
    while pos < stop:
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + _RECORD_HEADER], "little")
        body = data[pos + _RECORD_HEADER : pos + _RECORD_HEADER + length]
        try:
            if opcode == 0x08:
                index = ChunkIndex.read(ReadDataStream(BytesIO(body)))
                if data[index.chunk_start_offset] != _CHUNK:
                    raise ValueError(f"chunk_start_offset {index.chunk_start_offset}")
            elif opcode in (_SCHEMA, _CHANNEL):
                _parse(opcode, body)
        except Exception as err:  # any malformed summary record: rebuild the summary
            what = f"summary record cannot be read ({type(err).__name__}: {err})"
            result.damage.append(Damage(pos, stop - pos, what))
            return False
        pos += _RECORD_HEADER + length
    return True


def _next_good_chunk(data: mmap.mmap, start: int) -> int | None:
    """Offset of the first chunk record after ``start`` whose CRC holds, or None."""
    pos = data.find(bytes([_CHUNK]), start)
    while pos != -1 and pos + _RECORD_HEADER <= len(data):
        length = int.from_bytes(data[pos + 1 : pos + _RECORD_HEADER], "little")
        end = pos + _RECORD_HEADER + length
        if length >= 40 and end <= len(data):
            try:
                chunk = Chunk.read(ReadDataStream(BytesIO(data[pos + _RECORD_HEADER : end])))
                if chunk.uncompressed_crc and _crc(chunk) == chunk.uncompressed_crc:
                    return pos
            except Exception:  # not a chunk after all: look further
                pass
        pos = data.find(bytes([_CHUNK]), pos + 1)
    return None


def _chunk_compression(path: Path) -> CompressionType:
    """The compression of the file's first whole chunk (none without one), which a repaired
    copy keeps: a zstd bag of 4 MB does not come back as 40."""
    if path.stat().st_size <= len(MAGIC):
        return CompressionType.NONE
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        pos = _next_good_chunk(data, len(MAGIC))
        if pos is None:
            return CompressionType.NONE
        length = int.from_bytes(data[pos + 1 : pos + _RECORD_HEADER], "little")
        body = data[pos + _RECORD_HEADER : pos + _RECORD_HEADER + length]
    compression = Chunk.read(ReadDataStream(BytesIO(body))).compression
    return {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(
        compression, CompressionType.NONE
    )


def recover(src: Path, dst: Path, metadata: Callable[[McapScan], str]) -> McapScan:
    """Write the readable messages of ``src`` into a new, complete MCAP file ``dst``.

    ``metadata`` gives the ``rosbag2`` metadata record's text from the scan (its counts are
    final when it is called). Returns the scan of ``src``.
    """
    ids: dict[tuple[type, int], int] = {}
    with open(dst, "wb") as out:
        writer = McapWriter(out, compression=_chunk_compression(src))
        writer.start(profile="ros2", library="vgd_ros recover")

        def copy(record: Schema | Channel | Message) -> None:
            if isinstance(record, Schema):
                ids[Schema, record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
            elif isinstance(record, Channel):
                ids[Channel, record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    ids[Schema, record.schema_id],
                    record.metadata,
                )
            else:
                writer.add_message(
                    ids[Channel, record.channel_id],
                    record.log_time,
                    record.data,
                    record.publish_time,
                    record.sequence,
                )

        result = scan(src, copy)
        writer.add_metadata("rosbag2", {"serialized_metadata": metadata(result)})
        writer.finish()
    return result
