"""The rosbags typestore of vgd_ros: ROS 2 Kilted types plus the `vgd_msgs` definitions.

The `.msg` files of the `vgd_msgs` interface package (``msg_defs/msg`` in the source tree) are the
single source of message truth: rclpy uses the package generated from them, and every bag vgd_ros
reads or writes uses this typestore, registered from the same files at run time.
"""

from __future__ import annotations

import os
import sys
from functools import cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from vgd_ros.errors import VgdError

__all__ = ["MSG_PACKAGE", "message_definition_dir", "vgd_typestore"]

MSG_PACKAGE = "vgd_msgs"


def message_definition_dir() -> Path:
    """Directory holding the `vgd_msgs` ``.msg`` files.

    Looked up in this order: ``$VGD_MSG_DIR``; the source checkout this module lives in
    (``msg_defs/msg``); ``share/vgd_msgs/msg`` under the interpreter prefix and under each entry
    of ``$AMENT_PREFIX_PATH`` (a colcon or ``make setup`` install).
    """
    candidates = []
    if env := os.environ.get("VGD_MSG_DIR"):
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[2] / "msg_defs" / "msg")
    prefixes = [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    candidates += [Path(p) / "share" / MSG_PACKAGE / "msg" for p in prefixes if p]
    for path in candidates:
        if any(path.glob("*.msg")):
            return path
    searched = ", ".join(str(p) for p in candidates)
    raise VgdError(f"no {MSG_PACKAGE} .msg files found; searched {searched}")


@cache
def vgd_typestore() -> Typestore:
    """The Kilted typestore with every `vgd_msgs` message registered (built once, then shared)."""
    store = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for path in sorted(message_definition_dir().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{MSG_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store
