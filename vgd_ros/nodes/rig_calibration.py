"""``vgd calibration assemble``: the rig calibration of live cameras, the ROS way.

Subscribes to ``<camera>/camera_info`` of each named camera (intrinsics, and in its
``header.frame_id`` the optical frame) and to ``/tf_static`` (where the rig's extrinsics live),
and publishes ``rig_calibration`` latched as soon as every camera's intrinsics are known and its
optical frame is placed in the world frame; again whenever either changes. While something is
missing it says what, once per health period.
"""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo
from tf2_msgs.msg import TFMessage
from vgd_msgs.msg import RigCalibration

from vgd_ros.conversions.tf import rig_from_camera_infos, static_transforms
from vgd_ros.errors import CalibrationError
from vgd_ros.nodes.common import LATCHED_QOS, SENSOR_QOS, ProblemLog, error_cause

__all__ = ["RigCalibrationAssembler"]

#: /tf_static as tf2's static broadcasters offer it: every broadcaster's last message is kept.
TF_STATIC_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class RigCalibrationAssembler(Node):
    """Builds ``rig_calibration`` from ``<camera>/camera_info`` and ``/tf_static``.

    Args:
        cameras: camera names, also their topic prefixes.
        world: the world frame the camera poses are expressed in (REP 103, z up).
        image_kind: ``RigCalibration.IMAGE_KIND_FRAMES`` or ``IMAGE_KIND_SILHOUETTES``.
        health_period_s: seconds between reports of what is still missing.
    """

    def __init__(
        self,
        cameras: Sequence[str],
        *,
        world: str = "world",
        image_kind: int = RigCalibration.IMAGE_KIND_FRAMES,
        health_period_s: float = 5.0,
        **kwargs,
    ) -> None:
        super().__init__("vgd_calibration_assembler", **kwargs)
        if not cameras:
            raise CalibrationError("no camera named: give the cameras' names")
        self.cameras = tuple(cameras)
        self.world = world
        self.image_kind = image_kind
        self.problems = ProblemLog(self)
        self._infos: dict[str, CameraInfo] = {}
        self._tf: list[TFMessage] = []
        #: The calibration last published (None before the first).
        self.published: RigCalibration | None = None
        self.publisher = self.create_publisher(RigCalibration, "rig_calibration", LATCHED_QOS)
        for name in self.cameras:
            self.create_subscription(
                CameraInfo,
                f"{name}/camera_info",
                lambda msg, name=name: self._on_info(name, msg),
                SENSOR_QOS,
            )
        self.create_subscription(TFMessage, "/tf_static", self._on_tf, TF_STATIC_QOS)
        self._waiting = ""
        self.create_timer(health_period_s, self._report)

    def _on_info(self, name: str, msg: CameraInfo) -> None:
        old = self._infos.get(name)
        self._infos[name] = msg
        if old is None or _intrinsics(old) != _intrinsics(msg):
            self._assemble()

    def _on_tf(self, msg: TFMessage) -> None:
        self._tf.append(msg)
        self._assemble()

    def _assemble(self) -> None:
        missing = [n for n in self.cameras if n not in self._infos]
        if missing:
            self._waiting = f"no camera_info yet from {', '.join(missing)}"
            return
        infos = {n: self._infos[n] for n in self.cameras}
        stamp = self.get_clock().now().nanoseconds
        try:
            msg = rig_from_camera_infos(
                infos, static_transforms(self._tf), world=self.world, stamp_ns=stamp,
                image_kind=self.image_kind,
            )  # fmt: skip
        except CalibrationError as err:
            self._waiting = str(err)
            return
        self._waiting = ""
        if self.published is not None and _same(self.published, msg):
            return
        self.publisher.publish(msg)
        self.published = msg
        self.get_logger().info(
            f"rig_calibration published: {len(self.cameras)} cameras in {self.world!r}"
        )

    def _report(self) -> None:
        if self._waiting:
            self.problems.report(
                f"waiting:{error_cause(CalibrationError(self._waiting))}",
                f"rig_calibration not published yet: {self._waiting}",
            )


def _intrinsics(info: CameraInfo) -> tuple:
    return (
        info.header.frame_id, info.width, info.height, tuple(info.k), tuple(info.d),
        info.distortion_model,
    )  # fmt: skip


def _same(a: RigCalibration, b: RigCalibration) -> bool:
    """Equal but for the stamps."""
    return (
        list(a.camera_names) == list(b.camera_names)
        and [_intrinsics(i) for i in a.camera_infos] == [_intrinsics(i) for i in b.camera_infos]
        and list(a.camera_poses) == list(b.camera_poses)
        and a.image_kind == b.image_kind
        and a.header.frame_id == b.header.frame_id
    )
