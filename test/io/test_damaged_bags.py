"""Bags that were cut, corrupted or never finished: read up to what is good, one line per damage
naming the file and the offset; a full disk ends the writer in one line; ``repair_bag``."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

import vgd_ros.io.bag as bag_module
from vgd_ros.errors import BagError
from vgd_ros.io.bag import BagReader, BagWriter, repair_bag

pytestmark = pytest.mark.ros

TOPIC, TYPE = "chatter", "std_msgs/msg/String"
#: A chunk every ~4 messages of 2000 bytes.
CHUNK = 8000


def string_msg(i: int):
    from std_msgs.msg import String

    return String(data=f"{i:04d}" + "x" * 1996)


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(bag_module, "CHUNK_BYTES", CHUNK)


def write_bag(path: Path, n: int = 20, compression: str = "none") -> Path:
    with BagWriter(path, compression=compression) as bag:
        bag.add_topic(TOPIC, TYPE)
        for i in range(n):
            bag.write(TOPIC, 1_000 + i, string_msg(i))
    return path


def chunk_offsets(mcap: Path) -> list[int]:
    with mcap.open("rb") as f:
        summary = make_reader(f).get_summary()
    return [c.chunk_start_offset for c in summary.chunk_indexes]


def crc_checked_count(mcap: Path) -> int:
    """Messages the mcap library reads with every CRC checked."""
    with mcap.open("rb") as f:
        return sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())


def read_all(path: Path) -> tuple[list[int], list[str]]:
    with BagReader(path) as bag:
        stamps = [m.log_time_ns for m in bag.messages()]
        return stamps, list(bag.damage)


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_what_is_written_has_chunk_crcs_and_a_current_metadata_yaml(
    tmp_path, small_chunks, compression
):
    path = tmp_path / "b"
    with BagWriter(path, compression=compression) as bag:
        assert (path / "metadata.yaml").is_file()  # from the start
        bag.add_topic(TOPIC, TYPE)
        for i in range(9):
            bag.write(TOPIC, 1_000 + i, string_msg(i))
        info = yaml.safe_load((path / "metadata.yaml").read_text())
        assert 0 < info["rosbag2_bagfile_information"]["message_count"] < 9  # chunks put out
    assert crc_checked_count(path / "b.mcap") == 9
    with (path / "b.mcap").open("rb") as f:
        from mcap.records import Chunk
        from mcap.stream_reader import StreamReader

        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    crcs = [chunk.uncompressed_crc for chunk in chunks]
    assert len(crcs) >= 3
    assert all(crcs)
    assert {r.compression for r in chunks} == {"" if compression == "none" else compression}
    assert read_all(path) == (list(range(1_000, 1_009)), [])


@pytest.mark.parametrize("compression", ["none", "zstd"])
@pytest.mark.parametrize("where", ["mid_chunk", "chunk_boundary", "summary", "footer"])
def test_a_truncated_bag_is_read_up_to_its_last_whole_chunk(
    tmp_path, small_chunks, where, compression
):
    path = write_bag(tmp_path / "b", compression=compression)
    mcap = path / "b.mcap"
    offsets, size = chunk_offsets(mcap), mcap.stat().st_size
    cut = {
        "mid_chunk": offsets[2] + 100,
        "chunk_boundary": offsets[2],
        "summary": size - 200,
        "footer": size - 10,
    }[where]
    mcap.write_bytes(mcap.read_bytes()[:cut])
    stamps, damage = read_all(path)
    whole = 20 if where in ("summary", "footer") else 8  # two chunks of four before the cut
    assert stamps == list(range(1_000, 1_000 + whole))
    (line,) = damage
    assert line.startswith(f"bag {str(path)!r}: b.mcap: offset ")
    assert "bytes skipped" in line
    assert f"{whole} messages in" in line


def test_only_the_magic_left_is_an_empty_bag_with_a_warning(tmp_path, small_chunks):
    path = write_bag(tmp_path / "b")
    mcap = path / "b.mcap"
    mcap.write_bytes(mcap.read_bytes()[:8])
    stamps, (line,) = read_all(path)
    assert stamps == []
    assert "b.mcap: offset 8: no footer" in line


def test_an_unknown_compression_names_the_field(tmp_path):
    with pytest.raises(BagError, match="compression must be one of none, zstd, lz4, got 'gzip'"):
        BagWriter(tmp_path / "b", compression="gzip")
    assert not (tmp_path / "b").exists()


def test_a_flipped_byte_in_a_chunk_skips_that_chunk_only(tmp_path, small_chunks):
    path = write_bag(tmp_path / "b")
    mcap = path / "b.mcap"
    offsets = chunk_offsets(mcap)
    data = bytearray(mcap.read_bytes())
    data[offsets[1] + 500] ^= 0xFF  # inside the second chunk's messages
    mcap.write_bytes(bytes(data))
    stamps, (line,) = read_all(path)
    assert stamps == [s for s in range(1_000, 1_020) if not 1_004 <= s < 1_008]
    assert f"offset {offsets[1]}: chunk CRC mismatch" in line


def test_a_flipped_record_length_loses_only_its_chunk(tmp_path, small_chunks):
    path = write_bag(tmp_path / "b")
    mcap = path / "b.mcap"
    offsets = chunk_offsets(mcap)
    data = bytearray(mcap.read_bytes())
    data[offsets[1] + 6] ^= 0x40  # the chunk's length now runs far past the end of the file
    mcap.write_bytes(bytes(data))
    stamps, (line,) = read_all(path)
    assert stamps == [s for s in range(1_000, 1_020) if not 1_004 <= s < 1_008]
    assert f"offset {offsets[1]}: a record length" in line


def test_a_flipped_byte_in_the_chunk_index_rebuilds_it(tmp_path, small_chunks):
    path = write_bag(tmp_path / "b")
    mcap = path / "b.mcap"
    data = bytearray(mcap.read_bytes())
    index = data.rfind(bytes([0x08]), 0, len(data) - 40)  # a chunk index record
    data[index + 12] ^= 0xFF  # its message_start_time
    mcap.write_bytes(bytes(data))
    stamps, (line,) = read_all(path)
    assert stamps == list(range(1_000, 1_020))
    assert "summary CRC mismatch" in line


def test_a_topic_of_a_protobuf_schema_is_skipped_alone(tmp_path):
    from rclpy.serialization import serialize_message

    path = tmp_path / "mixed"
    path.mkdir()
    with (path / "mixed.mcap").open("wb") as f:
        writer = McapWriter(f, compression=CompressionType.NONE)
        writer.start(profile="ros2")
        ros = writer.register_schema(TYPE, "ros2msg", b"string data")
        proto = writer.register_schema("demo.Point", "protobuf", b"\x0a\x00")
        chatter = writer.register_channel(TOPIC, "cdr", ros)
        points = writer.register_channel("points", "protobuf", proto)
        for i in range(3):
            writer.add_message(chatter, 10 + i, serialize_message(string_msg(i)), 10 + i)
            writer.add_message(points, 10 + i, b"\x08\x01", 10 + i)
        writer.finish()
    with BagReader(path) as bag:
        assert list(bag.topics()) == [TOPIC]
        texts = [msg.data[:4] for _, msg in bag.read()]
        damage = bag.damage
    assert texts == ["0000", "0001", "0002"]
    assert "topic 'points' skipped: schema encoding 'protobuf'" in damage[-1]
    assert "no metadata.yaml" in damage[0]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "rosbag2_bagfile_information is missing or not a mapping"),
        ("rosbag2_bagfile_information: [1, 2", "is not valid YAML at line 1"),
        ("rosbag2_bagfile_information: {version: 9}", "storage_identifier is None, not a str"),
    ],
    ids=["empty", "malformed", "field"],
)
def test_a_bad_metadata_yaml_is_one_line_naming_file_and_field(tmp_path, text, needle):
    path = write_bag(tmp_path / "b", n=2)
    (path / "metadata.yaml").write_text(text)
    with pytest.raises(BagError) as err:
        BagReader(path)
    message = str(err.value)
    assert "\n" not in message
    assert f"{str(path / 'metadata.yaml')!r}" in message
    assert needle in message


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_repair_rebuilds_a_killed_writer_s_bag_in_place(tmp_path, small_chunks, compression):
    path = write_bag(tmp_path / "b", compression=compression)
    mcap = path / "b.mcap"
    offsets = chunk_offsets(mcap)
    mcap.write_bytes(mcap.read_bytes()[: offsets[3] + 50])
    (path / "metadata.yaml").unlink()
    missing, cut = repair_bag(path)
    assert missing.endswith("metadata.yaml' cannot be read: No such file or directory: rebuilt")
    assert f"b.mcap: offset {offsets[3]}:" in cut
    assert repair_bag(path) == []  # sound now
    assert read_all(path) == (list(range(1_000, 1_012)), [])
    assert crc_checked_count(mcap) == 12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]  # no work folder left
    with mcap.open("rb") as f:  # the repaired copy keeps the chunks' compression
        summary = make_reader(f).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {
        "" if compression == "none" else compression
    }


class _FullDisk:
    """A file that takes ``room`` bytes, then fails as a full disk does."""

    def __init__(self, real, room: int) -> None:
        self._real, self._room = real, room

    def write(self, data) -> int:
        if len(data) > self._room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self._room -= len(data)
        return self._real.write(data)

    def __getattr__(self, name):
        return getattr(self._real, name)


def test_a_full_disk_ends_the_writer_in_one_line_and_keeps_what_was_written(
    tmp_path, small_chunks, monkeypatch
) -> None:
    real_open = open
    monkeypatch.setattr(
        bag_module, "open", lambda *a, **k: _FullDisk(real_open(*a, **k), 30_000), raising=False
    )
    path = tmp_path / "b"
    with pytest.raises(BagError) as err:
        write_bag(path, n=40)
    message = str(err.value)
    assert "\n" not in message
    assert "No space left on device (ENOSPC) after" in message
    assert str(path) in message
    stamps, (line,) = read_all(path)
    assert stamps == list(range(1_000, 1_000 + len(stamps)))
    assert len(stamps) >= 8
    assert "b.mcap: offset" in line


def test_a_full_disk_during_vgd_run_is_one_line_and_exit_2(
    tmp_path, small_chunks, monkeypatch, capsys
) -> None:
    from vgd_ros.cli.main import main
    from vgd_ros.io.synth_bag import write_scene_bag

    bag = write_scene_bag("balls", tmp_path / "in", cameras=3, frames=4, size=(96, 72))
    real_open = open
    monkeypatch.setattr(
        bag_module, "open", lambda *a, **k: _FullDisk(real_open(*a, **k), 200_000), raising=False
    )
    out = tmp_path / "out"
    assert main(["run", str(bag), "--out", str(out), "--quiet"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"vgd run: error: output bag {str(out)!r}: No space left on device")
    with BagReader(out) as written:
        assert written.topics()["rig_calibration"].count == 1


def test_a_flipped_opcode_loses_only_its_chunk_and_says_so(tmp_path, small_chunks):
    path = write_bag(tmp_path / "b")
    mcap = path / "b.mcap"
    offsets = chunk_offsets(mcap)
    data = bytearray(mcap.read_bytes())
    data[offsets[1]] = 0x42
    mcap.write_bytes(bytes(data))
    stamps, (line,) = read_all(path)
    assert stamps == [s for s in range(1_000, 1_020) if not 1_004 <= s < 1_008]
    assert f"offset {offsets[1]}: no record starts here (opcode 0x42)" in line
