"""``loose_limbed_model``: per-frame ellipsoids and joints → the Loose-Limbed model over time.

Subscribes to ``ellipsoids`` and ``joints`` and pairs them by stamp (both are published for every
frame with the same stamp); publishes ``loose_limbed_model`` (LooseLimbedModel, latched, so a late
subscriber gets the latest model) and ``model_markers``. Time jumping backwards (a bag loop)
restarts the model. Runs :class:`vgd_ros.core.loose_limbed.LooseLimbedModel`.
"""

from __future__ import annotations

from rclpy.node import Node
from vgd_msgs.msg import EllipsoidArray, JointArray, LooseLimbedModel
from visualization_msgs.msg import MarkerArray

from vgd_ros.config import ModelSettings
from vgd_ros.conversions.camera import time_to_ns
from vgd_ros.conversions.model import model_markers, model_to_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg, joints_from_msg
from vgd_ros.core.loose_limbed import LooseLimbedModel as Model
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
        self.stamps = StampOrder()
        self._ellipsoids: dict[int, EllipsoidArray] = {}
        self._joints: dict[int, JointArray] = {}
        self.model_pub = self.create_publisher(LooseLimbedModel, "loose_limbed_model", LATCHED_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "model_markers", RELIABLE_QOS)
        self.create_subscription(EllipsoidArray, "ellipsoids", self._on_ellipsoids, RELIABLE_QOS)
        self.create_subscription(JointArray, "joints", self._on_joints, RELIABLE_QOS)

    def _on_ellipsoids(self, msg: EllipsoidArray) -> None:
        self._ellipsoids[time_to_ns(msg.header.stamp)] = msg
        self._pair(time_to_ns(msg.header.stamp))

    def _on_joints(self, msg: JointArray) -> None:
        self._joints[time_to_ns(msg.header.stamp)] = msg
        self._pair(time_to_ns(msg.header.stamp))

    def _pair(self, stamp: int) -> None:
        if stamp not in self._ellipsoids or stamp not in self._joints:
            self._forget_older_than(stamp - round(self.settings.pair_timeout_s * 1e9))
            return
        ellipsoid_msg = self._ellipsoids.pop(stamp)
        joint_msg = self._joints.pop(stamp)
        verdict = check_stamp(
            self, self.stamps, self.problems, "frames", stamp, label="frames", what="frame"
        )
        if verdict is StampVerdict.RESTART:
            self.model = Model(self.settings.model)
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

    def _forget_older_than(self, stamp: int) -> None:
        for pending in (self._ellipsoids, self._joints):
            for old in [s for s in pending if s < stamp]:
                del pending[old]


def main(args=None) -> int:
    return run_node(LooseLimbedModelNode, args)
