"""``loose_limbed_model``: per-frame ellipsoids and joints → the Loose-Limbed model over time.

Subscribes to ``ellipsoids``, ``joints`` and (parameter ``part_voxels``, default on)
``labelled_voxels`` and pairs them by stamp (the decomposition publishes all three for every
frame with the same stamp); publishes ``loose_limbed_model`` (LooseLimbedModel, latched, so a late
subscriber gets the latest model), ``model_markers`` and ``part_voxels`` (PointCloud2: x, y, z and
the ``part`` id of every occupied voxel, refined by the parts' motion; -1 for none). Time jumping
backwards (a bag loop) restarts the model. A frame whose labelled voxels are malformed updates
the model but publishes no ``part_voxels`` (logged once per cause). Runs
:class:`vgd_ros.core.loose_limbed.LooseLimbedModel` and
:class:`vgd_ros.core.motion_labels.MotionLabeller`.
"""

from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from vgd_msgs.msg import EllipsoidArray, JointArray, LooseLimbedModel
from visualization_msgs.msg import MarkerArray

from vgd_ros.config import ModelSettings
from vgd_ros.conversions.camera import time_to_ns
from vgd_ros.conversions.grid import labelled_voxels_from_cloud, labelled_voxels_to_cloud
from vgd_ros.conversions.model import model_markers, model_to_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg, joints_from_msg
from vgd_ros.core.loose_limbed import LooseLimbedModel as Model
from vgd_ros.core.motion_labels import MotionLabeller, refine_part_voxels
from vgd_ros.core.stamps import StampOrder, StampVerdict
from vgd_ros.errors import MessageError
from vgd_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    ProblemLog,
    check_stamp,
    declare_settings,
    run_node,
)


class LooseLimbedModelNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("loose_limbed_model", **kwargs)
        self.settings = declare_settings(self, ModelSettings)
        self.problems = ProblemLog(self)
        self.model = Model(self.settings.model)
        self.labeller = MotionLabeller(self.settings.voxel_labels)
        self.stamps = StampOrder()
        self._ellipsoids: dict[int, EllipsoidArray] = {}
        self._joints: dict[int, JointArray] = {}
        self._voxels: dict[int, PointCloud2] = {}
        self.model_pub = self.create_publisher(LooseLimbedModel, "loose_limbed_model", LATCHED_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "model_markers", RELIABLE_QOS)
        self.create_subscription(EllipsoidArray, "ellipsoids", self._on_ellipsoids, RELIABLE_QOS)
        self.create_subscription(JointArray, "joints", self._on_joints, RELIABLE_QOS)
        self.voxel_pub = None
        if self.settings.part_voxels:
            self.voxel_pub = self.create_publisher(PointCloud2, "part_voxels", RELIABLE_QOS)
            self.create_subscription(PointCloud2, "labelled_voxels", self._on_voxels, RELIABLE_QOS)

    def _on_ellipsoids(self, msg: EllipsoidArray) -> None:
        self._ellipsoids[time_to_ns(msg.header.stamp)] = msg
        self._pair(time_to_ns(msg.header.stamp))

    def _on_joints(self, msg: JointArray) -> None:
        self._joints[time_to_ns(msg.header.stamp)] = msg
        self._pair(time_to_ns(msg.header.stamp))

    def _on_voxels(self, msg: PointCloud2) -> None:
        self._voxels[time_to_ns(msg.header.stamp)] = msg
        self._pair(time_to_ns(msg.header.stamp))

    def _pair(self, stamp: int) -> None:
        inputs = [self._ellipsoids, self._joints]
        if self.settings.part_voxels:
            inputs.append(self._voxels)
        if any(stamp not in pending for pending in inputs):
            self._forget_older_than(stamp - round(self.settings.pair_timeout_s * 1e9))
            return
        ellipsoid_msg = self._ellipsoids.pop(stamp)
        joint_msg = self._joints.pop(stamp)
        voxel_msg = self._voxels.pop(stamp, None)
        verdict = check_stamp(
            self, self.stamps, self.problems, "frames", stamp, label="frames", what="frame"
        )
        if verdict is StampVerdict.RESTART:
            self.model = Model(self.settings.model)
            self.labeller.reset()
        elif verdict is StampVerdict.STALE:
            return
        try:
            _, ellipsoids = ellipsoids_from_msg(ellipsoid_msg)
            _, joints = joints_from_msg(joint_msg)
            state = self.model.update(stamp, ellipsoids, joints)
        except (MessageError, ValueError) as err:
            self.problems.report(f"frame:{type(err).__name__}", f"frame {stamp} skipped: {err}")
            return
        frame_id = ellipsoid_msg.header.frame_id
        self.model_pub.publish(model_to_msg(state, frame_id=frame_id))
        self.marker_pub.publish(
            model_markers(state, frame_id=frame_id, voxel_size=ellipsoid_msg.voxel_size)
        )
        if voxel_msg is None or self.voxel_pub is None:
            return
        try:
            voxels = labelled_voxels_from_cloud(
                voxel_msg, field="ellipsoid", voxel_size=ellipsoid_msg.voxel_size
            )
            parts = refine_part_voxels(self.labeller, voxels, [e.id for e in ellipsoids], state)
        except (MessageError, ValueError) as err:
            self.problems.report(
                f"voxels:{type(err).__name__}", f"labelled_voxels of frame {stamp} skipped: {err}"
            )
            return
        self.voxel_pub.publish(labelled_voxels_to_cloud(parts, frame_id=frame_id, field="part"))

    def _forget_older_than(self, stamp: int) -> None:
        for pending in (self._ellipsoids, self._joints, self._voxels):
            for old in [s for s in pending if s < stamp]:
                del pending[old]


def main(args=None) -> int:
    return run_node(LooseLimbedModelNode, args)
