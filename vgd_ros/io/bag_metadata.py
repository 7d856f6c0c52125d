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
    head, tail = _head_and_tail(file_name, topics, start_ns, end_ns)
    entries = [{"topic_metadata": _topic_metadata(t), "message_count": t.count} for t in topics]
    return {**head, "topics_with_message_count": entries, **tail}


def _head_and_tail(
    file_name: str, topics: Sequence[TopicRecord], start_ns: int, end_ns: int
) -> tuple[dict, dict]:
    """The fields before and after ``topics_with_message_count``, in rosbag2's order."""
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    head = {
        "version": VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
    }
    tail = {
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
    return head, tail


def _topic_metadata(t: TopicRecord) -> dict:
    return {
        "name": t.name,
        "type": t.msgtype,
        "serialization_format": "cdr",
        "offered_qos_profiles": (
            dump_qos_v9(list(t.qos)) if t.qos and isinstance(t.qos[0], Qos) else list(t.qos)
        ),
        "type_description_hash": t.type_hash,
    }


# libyaml's emitter where PyYAML has it: a writer puts the metadata out with every chunk (about
# once a frame in vgd run), and ruamel's pure-Python emitter took 16 ms for a run's 12 topics.
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _dump(data) -> str:
    return yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


#: Each topic's entry up to its message count, as ``_dump`` puts it out in the list of topics.
#: Only the counts change from one chunk to the next, and dumping the QoS profiles of a run's
#: 13 topics again took 3 ms of every frame of `vgd run`.
_TOPIC_ENTRIES: dict[tuple, str] = {}


def _topic_entry(t: TopicRecord) -> str:
    key = (t.name, t.msgtype, t.type_hash, repr(list(t.qos)))
    entry = _TOPIC_ENTRIES.get(key)
    if entry is None:
        if len(_TOPIC_ENTRIES) >= 4096:  # a long-lived process writing many bags
            _TOPIC_ENTRIES.clear()
        text = _dump([{"topic_metadata": _topic_metadata(t), "message_count": 0}])
        entry = _TOPIC_ENTRIES[key] = text[: text.rindex("  message_count: 0\n")]
    return entry


def metadata_yaml(
    file_name: str, topics: Sequence[TopicRecord], start_ns: int, end_ns: int
) -> str:
    """The text of ``metadata.yaml`` for one MCAP file ``file_name`` holding ``topics``: what
    ``_dump`` gives for the whole document, assembled from the topics' cached entries."""
    head, tail = _head_and_tail(file_name, topics, start_ns, end_ns)
    key = "rosbag2_bagfile_information"
    parts = [_dump({key: head}), "  topics_with_message_count:"]
    if not topics:
        parts.append(" []\n")
    else:
        parts.append("\n")
        for t in topics:
            entry = _topic_entry(t) + f"  message_count: {int(t.count)}\n"
            parts.append("".join(f"  {line}\n" for line in entry.splitlines()))
    parts.append(_dump({key: tail}).split("\n", 1)[1])
    return "".join(parts)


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
