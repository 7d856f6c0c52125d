"""Small rigs, messages and recorders shared by the camera_ingest and occupancy_fusion tests."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vgd_ros.conversions.camera import array_to_image, rig_to_msg
from vgd_ros.core.ingest.silhouettes import IMAGE_KIND_SILHOUETTES
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.core.types import Rig

WIDTH, HEIGHT = 32, 24
SECOND = 1_000_000_000


def small_rig(n: int = 3) -> Rig:
    """n cameras in a ring around a 1 m sphere at (0, 0, 1), WIDTH x HEIGHT images."""
    return camera_ring(n, size=(WIDTH, HEIGHT), center=np.array([0.0, 0.0, 1.0]), radius=1.0)


def calibration(rig: Rig, *, k: list[float] | None = None, camera: int = 0):
    """The rig's calibration message (images are silhouettes); ``k`` replaces one camera's K."""
    msg = rig_to_msg(rig, stamp_ns=0, image_kind=IMAGE_KIND_SILHOUETTES)
    if k is not None:
        msg.camera_infos[camera].k = k
    return msg


def mask_image(stamp_ns: int, *, size: tuple[int, int] = (WIDTH, HEIGHT), value: int = 200):
    """A mono8 silhouette image: a bright square in the middle of a dark frame."""
    w, h = size
    pixels = np.zeros((h, w), np.uint8)
    pixels[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = value
    return array_to_image(pixels, encoding="mono8", stamp_ns=stamp_ns, frame_id="optical")


@dataclass
class Recorder:
    """Stands in for a publisher: keeps what the node publishes (no DDS needed). Serialized
    bytes (a node may publish those) are kept as the message of ``msg_type`` they hold."""

    msg_type: type | None = None
    messages: list[Any] = field(default_factory=list)

    #: Subscribers it reports (a node may publish only while someone listens).
    listeners: int = 1

    def get_subscription_count(self) -> int:
        return self.listeners

    def publish(self, msg: Any) -> None:
        if isinstance(msg, bytes):
            from rclpy.serialization import deserialize_message

            assert self.msg_type is not None, "serialized bytes published: give the msg_type"
            msg = deserialize_message(msg, self.msg_type)
        self.messages.append(msg)


def recorded_ingest_node(context, **overrides):
    """A camera_ingest node with ``overrides`` as parameters, publishing into a
    :class:`Recorder` (its ``publisher``) instead of DDS."""
    from rclpy.parameter import Parameter
    from vgd_msgs.msg import MultiViewSilhouettes

    from vgd_ros.nodes.camera_ingest import CameraIngestNode

    params = [Parameter(name, value=value) for name, value in overrides.items()]
    node = CameraIngestNode(context=context, parameter_overrides=params)
    node.publisher = Recorder(MultiViewSilhouettes)
    return node


def warnings_about(err: str, needle: str) -> list[str]:
    """The warning lines of captured stderr that contain ``needle``."""
    return [line for line in err.splitlines() if "WARN" in line and needle in line]
