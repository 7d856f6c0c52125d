"""``decomposition``: occupancy grid → ellipsoids, joints and markers (Simas et al. 2013, §5).

Subscribes to ``occupancy``; publishes ``ellipsoids`` (EllipsoidArray), ``joints`` (JointArray)
and ``labelled_voxels`` (PointCloud2: x, y, z and the ``ellipsoid`` id of every occupied voxel,
-1 for none) with the source stamp for every grid — empty arrays for an empty grid — and
``markers`` (MarkerArray). A malformed grid is logged once per cause and skipped.
Runs :func:`vgd_ros.core.decomposition.vgd.decompose`.
"""

from __future__ import annotations

from rclpy.subscription import MessageInfo
from sensor_msgs.msg import PointCloud2
from vgd_msgs.msg import EllipsoidArray, JointArray, OccupancyGrid3D
from visualization_msgs.msg import MarkerArray

from vgd_ros.config import DecompositionSettings
from vgd_ros.conversions.cdr import occupancy_from_cdr
from vgd_ros.conversions.grid import labelled_voxels_to_cloud, occupancy_from_msg
from vgd_ros.conversions.parts import decomposition_markers, ellipsoids_to_msg, joints_to_msg
from vgd_ros.core.decomposition.labels import ellipsoid_voxels
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.types import DecompositionResult, OccupancyGrid
from vgd_ros.errors import MessageError
from vgd_ros.nodes.common import (
    RELIABLE_QOS,
    GuardedNode,
    ProblemLog,
    declare_settings,
    received_stamp,
    run_node,
)
from vgd_ros.nodes.diagnostics import NodeDiagnostics
from vgd_ros.warmup import warm_up


class DecompositionNode(GuardedNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("decomposition", **kwargs)
        self.settings = declare_settings(self, DecompositionSettings)
        self.problems = ProblemLog(self)
        self._previous_count = 0
        # Compiled before the subscription: the first grids must not wait for it.
        warm_s = warm_up(["decomposition"])
        self.diagnostics = NodeDiagnostics(self)
        self.ellipsoid_pub = self.create_publisher(EllipsoidArray, "ellipsoids", RELIABLE_QOS)
        self.joint_pub = self.create_publisher(JointArray, "joints", RELIABLE_QOS)
        self.voxel_pub = self.create_publisher(PointCloud2, "labelled_voxels", RELIABLE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "markers", RELIABLE_QOS)
        # Raw: the grid is read as a view of the received bytes (conversions.cdr), not copied
        # by rclpy's conversion (5.7 ms at 128³).
        self.create_subscription(
            OccupancyGrid3D, "occupancy", self._on_grid, RELIABLE_QOS, raw=True
        )
        self.diagnostics.ready(warm_s)

    def _on_grid(self, msg: OccupancyGrid3D | bytes, info: MessageInfo | None = None) -> None:
        self.diagnostics.received("occupancy", info)
        if isinstance(msg, bytes):
            try:
                with self.diagnostics.stage("conversion"):
                    msg = occupancy_from_cdr(msg)
            except MessageError as err:
                self.problems.report("grid:cdr", f"grid skipped: {err}")
                return
        if received_stamp(self.problems, "occupancy", msg.header.stamp) is None:
            return
        try:
            with self.diagnostics.stage("conversion"):
                grid = occupancy_from_msg(msg)
        except MessageError as err:
            # Messages read "occupancy: <field> ...": one cause per bad field.
            self.problems.report(f"grid:{str(err).split()[1]}", f"grid skipped: {err}")
            return
        with self.diagnostics.stage("decomposition"):
            result = decompose(grid, self.settings.decomposition)
        with self.diagnostics.stage("publish"):
            self._publish(msg.header.frame_id, grid, result)
        self.diagnostics.sent("ellipsoids")

    def _publish(self, frame_id: str, grid: OccupancyGrid, result: DecompositionResult) -> None:
        self.ellipsoid_pub.publish(ellipsoids_to_msg(result, frame_id=frame_id))
        self.joint_pub.publish(joints_to_msg(result, frame_id=frame_id))
        self.voxel_pub.publish(
            labelled_voxels_to_cloud(
                ellipsoid_voxels(result, grid), frame_id=frame_id, field="ellipsoid"
            )
        )
        # Markers are for viewers: built only while one listens (a tracker needs none; they
        # took 2-4 ms a frame at 30 Hz).
        if self.marker_pub.get_subscription_count():
            markers = decomposition_markers(
                result, frame_id=frame_id, previous_count=self._previous_count
            )
            self.marker_pub.publish(markers)
            self._previous_count = len(result.ellipsoids)


def main(args=None) -> int:
    return run_node(DecompositionNode, args)
