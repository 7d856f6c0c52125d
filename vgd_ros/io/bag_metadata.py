"""A rosbag2 folder's ``metadata.yaml`` (version 9): built from what a bag holds, and checked
when read, so that a bad one is one line naming the file and the field."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
from ruamel.yaml import YAML, YAMLError

from vgd_ros.errors import BagError

__all__ = [
    "TopicRecord",
    "check_metadata",
    "metadata_yaml",
    "serialized_metadata",
    "write_metadata",
]

#: rosbag2's metadata version written (Jazzy and later read it).
VERSION = 9


@dataclass
class TopicRecord:
    """What ``metadata.yaml`` says of one topic."""

    name: str
    msgtype: str
    qos: Sequence[Qos] | list[dict]
    type_hash: str
    count: int = 0


def _information(file_name: str, topics: Sequence[TopicRecord], start_ns: int, end_ns: int):
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        "version": VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": (
                        dump_qos_v9(list(t.qos))
                        if t.qos and isinstance(t.qos[0], Qos)
                        else list(t.qos)
                    ),
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            }
        ],
        "custom_data": None,
        "ros_distro": "vgd_ros",
    }


# libyaml's emitter where PyYAML has it: a writer puts the metadata out with every chunk (about
# once a frame in vgd run), and ruamel's pure-Python emitter took 16 ms for a run's 12 topics.
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _dump(data) -> str:
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


def metadata_yaml(
    file_name: str, topics: Sequence[TopicRecord], start_ns: int, end_ns: int
) -> str:
    """The text of ``metadata.yaml`` for one MCAP file ``file_name`` holding ``topics``."""
    information = _information(file_name, topics, start_ns, end_ns)
    return _dump({"rosbag2_bagfile_information": information})


def serialized_metadata(
    file_name: str, topics: Sequence[TopicRecord], start_ns: int, end_ns: int
) -> str:
    """The same information as the MCAP file's ``rosbag2`` metadata record carries it."""
    return _dump(_information(file_name, topics, start_ns, end_ns)).strip()


def write_metadata(folder: Path, text: str) -> None:
    """Replace ``folder/metadata.yaml`` atomically: a reader (or a kill) never sees half of it,
    and a failed write (a full disk) leaves the previous one."""
    path = folder / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    try:
        tmp.write_text(text, "utf8")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


#: Fields every reader of a bag needs, with their YAML type.
_REQUIRED = {
    "version": int,
    "storage_identifier": str,
    "relative_file_paths": list,
    "topics_with_message_count": list,
}


def check_metadata(folder: Path) -> None:
    """Raise :class:`BagError` with one line naming ``metadata.yaml`` and the first bad field.

    Only what readers rely on is checked: the YAML itself, the ``rosbag2_bagfile_information``
    mapping, its version, storage, file list and topics (each with a name and type).
    """
    path = folder / "metadata.yaml"
    where = f"{str(path)!r}"
    try:
        text = path.read_text("utf8")
    except OSError as err:
        raise BagError(f"{where} cannot be read: {err.strerror or err}") from None
    try:
        data = YAML(typ="safe").load(text)
    except (YAMLError, UnicodeDecodeError) as err:
        mark = getattr(err, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        raise BagError(
            f"{where} is not valid YAML{line} (vgd info --repair rebuilds it)"
        ) from None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(
            f"{where}: rosbag2_bagfile_information is missing or not a mapping "
            "(vgd info --repair rebuilds it)"
        )
    for field, kind in _REQUIRED.items():
        if not isinstance(info.get(field), kind):
            raise BagError(
                f"{where}: rosbag2_bagfile_information.{field} is {info.get(field)!r}, not a "
                f"{kind.__name__} (vgd info --repair rebuilds it)"
            )
    for i, entry in enumerate(info["topics_with_message_count"]):
        topic = entry.get("topic_metadata") if isinstance(entry, dict) else None
        for field in ("name", "type"):
            if not isinstance(topic, dict) or not isinstance(topic.get(field), str):
                raise BagError(
                    f"{where}: topics_with_message_count[{i}].topic_metadata.{field} is missing "
                    "or not a string (vgd info --repair rebuilds it)"
                )
