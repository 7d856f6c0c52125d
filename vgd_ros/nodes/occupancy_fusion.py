"""``occupancy_fusion``: silhouettes → Franco-Boyer occupancy grid and occupied-voxel cloud.

Subscribes to ``rig_calibration`` (latched) and to the silhouette topics of parameter ``inputs``
(one per camera_ingest instance; with several, their sets are synchronized by stamp and merged);
publishes ``occupancy`` (OccupancyGrid3D) and ``occupied_voxels`` (PointCloud2) with the capture
stamp. Runs :class:`vgd_ros.core.occupancy.OccupancyFusion`.
"""

from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from vgd_msgs.msg import MultiViewSilhouettes, OccupancyGrid3D, RigCalibration

from vgd_ros.config import FusionSettings
from vgd_ros.conversions.camera import rig_from_msg, silhouettes_from_msg
from vgd_ros.conversions.grid import occupancy_to_cloud, occupancy_to_msg
from vgd_ros.core.occupancy import OccupancyFusion
from vgd_ros.core.sync import MultiViewSynchronizer
from vgd_ros.core.types import Silhouettes
from vgd_ros.errors import VgdError
from vgd_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, ProblemLog, declare_settings, run_node

TIME_JUMP_NS = 1_000_000_000


class OccupancyFusionNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("occupancy_fusion", **kwargs)
        self.settings = declare_settings(self, FusionSettings)
        self.problems = ProblemLog(self)
        self.fusion: OccupancyFusion | None = None
        self._frame_id = "world"
        self._newest_ns = -1
        self._sync = MultiViewSynchronizer(
            self.settings.inputs,
            queue_size=10,
            max_interval_ns=round(self.settings.max_interval_s * 1e9) or None,
        )
        self.grid_pub = self.create_publisher(OccupancyGrid3D, "occupancy", RELIABLE_QOS)
        self.cloud_pub = self.create_publisher(PointCloud2, "occupied_voxels", RELIABLE_QOS)
        self.create_subscription(
            RigCalibration, "rig_calibration", self._on_calibration, LATCHED_QOS
        )
        for topic in self.settings.inputs:
            self.create_subscription(
                MultiViewSilhouettes, topic, lambda m, t=topic: self._on_silhouettes(t, m),
                RELIABLE_QOS,
            )  # fmt: skip
        self.create_timer(5.0, self._check_calibration)

    def _on_calibration(self, msg: RigCalibration) -> None:
        try:
            rig, _, _ = rig_from_msg(msg)
            self.fusion = OccupancyFusion(rig, self.settings.geometry(), self.settings.fusion)
            self._frame_id = rig.frame_id
        except (VgdError, ValueError) as err:
            self.problems.report("calibration", f"rig_calibration rejected: {err}")

    def _check_calibration(self) -> None:
        if self.fusion is None:
            self.get_logger().warning(
                f"no rig calibration received yet on {self.resolve_topic_name('rig_calibration')}"
            )

    def _on_silhouettes(self, topic: str, msg: MultiViewSilhouettes) -> None:
        if self.fusion is None:
            return
        try:
            silhouettes = silhouettes_from_msg(msg)
        except VgdError as err:
            self.problems.report(f"silhouettes:{topic}", f"{topic}: {err}")
            return
        if silhouettes.stamp_ns + TIME_JUMP_NS < self._newest_ns:
            self.get_logger().info("time jumped backwards (source restarted): state reset")
            self._sync.reset()
            self._newest_ns = -1
        self._newest_ns = max(self._newest_ns, silhouettes.stamp_ns)
        if len(self.settings.inputs) == 1:
            self._fuse(silhouettes)
            return
        for synced in self._sync.add(topic, silhouettes.stamp_ns, silhouettes):
            parts = [m.payload for m in synced.messages]
            self._fuse(
                Silhouettes(
                    stamp_ns=synced.stamp_ns,
                    names=tuple(n for p in parts for n in p.names),
                    probabilities=tuple(x for p in parts for x in p.probabilities),
                )
            )

    def _fuse(self, silhouettes: Silhouettes) -> None:
        assert self.fusion is not None
        unknown = [n for n in silhouettes.names if n not in self.fusion.rig.names]
        for name in unknown:
            self.problems.report(
                f"unknown:{name}", f"camera {name!r} is not in the rig calibration"
            )
        try:
            grid = self.fusion.update(silhouettes)
        except ValueError as err:
            self.problems.report(f"fusion:{type(err).__name__}", f"silhouettes rejected: {err}")
            return
        self.grid_pub.publish(occupancy_to_msg(grid, frame_id=self._frame_id))
        self.cloud_pub.publish(occupancy_to_cloud(grid, frame_id=self._frame_id))


def main(args=None) -> int:
    return run_node(OccupancyFusionNode, args)
