"""``loose_limbed_model``: per-frame ellipsoids and joints → the Loose-Limbed model over time.

Subscribes to ``ellipsoids``, ``joints`` and (parameter ``part_voxels``, default on)
``labelled_voxels`` and pairs them by stamp (the decomposition publishes all three for every
frame with the same stamp); publishes ``loose_limbed_model`` (LooseLimbedModel, latched, so a late
subscriber gets the latest model), ``model_markers`` and ``part_voxels`` (PointCloud2: x, y, z and
the ``part`` id of every occupied voxel, refined by the parts' motion; -1 for none). Time jumping
backwards (a bag loop) restarts the model. The model does not wait for the voxels: a frame
whose labelled voxels are malformed, never come (a decomposition that publishes none) or come
after a later frame's still updates the model and publishes it, only not its ``part_voxels``
(a malformed, late or missing cloud is logged once per cause). Runs
:class:`vgd_ros.core.model.loose_limbed.LooseLimbedModel` and
:class:`vgd_ros.core.model.motion_labels.MotionLabeller`.
"""

from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from vgd_msgs.msg import EllipsoidArray, JointArray, LooseLimbedModel
from visualization_msgs.msg import MarkerArray

from vgd_ros.config import ModelSettings
from vgd_ros.conversions.grid import labelled_voxels_from_cloud, labelled_voxels_to_cloud
from vgd_ros.conversions.model import model_markers, model_to_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg, joints_from_msg
from vgd_ros.core.model.loose_limbed import LooseLimbedModel as Model
from vgd_ros.core.model.loose_limbed import ModelState
from vgd_ros.core.model.motion_labels import MotionLabeller, refine_part_voxels
from vgd_ros.core.stamps import StampOrder, StampVerdict
from vgd_ros.errors import MessageError
from vgd_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    ProblemLog,
    check_stamp,
    declare_settings,
    error_cause,
    received_stamp,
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
        self._states: dict[int, _Frame] = {}
        #: Stamp of the last frame whose part voxels were published (the labeller's order).
        self._labelled_ns: int | None = None
        self.model_pub = self.create_publisher(LooseLimbedModel, "loose_limbed_model", LATCHED_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "model_markers", RELIABLE_QOS)
        self.create_subscription(EllipsoidArray, "ellipsoids", self._on_ellipsoids, RELIABLE_QOS)
        self.create_subscription(JointArray, "joints", self._on_joints, RELIABLE_QOS)
        self.voxel_pub = None
        if self.settings.part_voxels:
            self.voxel_pub = self.create_publisher(PointCloud2, "part_voxels", RELIABLE_QOS)
            self.create_subscription(PointCloud2, "labelled_voxels", self._on_voxels, RELIABLE_QOS)

    def _on_ellipsoids(self, msg: EllipsoidArray) -> None:
        self._keep(self._ellipsoids, "ellipsoids", msg)

    def _on_joints(self, msg: JointArray) -> None:
        self._keep(self._joints, "joints", msg)

    def _on_voxels(self, msg: PointCloud2) -> None:
        self._keep(self._voxels, "labelled_voxels", msg)

    def _keep(self, pending: dict, topic: str, msg) -> None:
        stamp = received_stamp(self.problems, topic, msg.header.stamp)
        if stamp is not None:
            pending[stamp] = msg
            self._pair(stamp)

    def _pair(self, stamp: int) -> None:
        # The model does not wait for the voxels: a decomposition that publishes none (or a
        # cloud lost on the way) costs only that frame's part_voxels.
        if stamp in self._ellipsoids and stamp in self._joints:
            self._update(stamp)
        if stamp in self._states and stamp in self._voxels:
            self._label(stamp)
        self._forget_older_than(stamp - round(self.settings.pair_timeout_s * 1e9))

    def _update(self, stamp: int) -> None:
        ellipsoid_msg = self._ellipsoids.pop(stamp)
        joint_msg = self._joints.pop(stamp)
        verdict = check_stamp(
            self, self.stamps, self.problems, "frames", stamp, label="frames", what="frame"
        )
        if verdict is StampVerdict.RESTART:
            self.model = Model(self.settings.model)
            self.labeller.reset()
            self._labelled_ns = None
            # What is left of the pass before the restart has later stamps than this frame, and
            # would never expire (nor should it pair with this pass's messages).
            self._states.clear()
            self._ellipsoids = {s: m for s, m in self._ellipsoids.items() if s <= stamp}
            self._joints = {s: m for s, m in self._joints.items() if s <= stamp}
            self._voxels = {s: v for s, v in self._voxels.items() if s <= stamp}
        elif verdict is StampVerdict.STALE:
            return
        try:
            _, ellipsoids = ellipsoids_from_msg(ellipsoid_msg)
            _, joints = joints_from_msg(joint_msg)
            state = self.model.update(stamp, ellipsoids, joints)
        except (MessageError, ValueError) as err:
            self.problems.report(f"frame:{error_cause(err)}", f"frame {stamp} skipped: {err}")
            return
        frame_id = ellipsoid_msg.header.frame_id
        self.model_pub.publish(model_to_msg(state, frame_id=frame_id))
        self.marker_pub.publish(
            model_markers(state, frame_id=frame_id, voxel_size=ellipsoid_msg.voxel_size)
        )
        if self.voxel_pub is not None:
            ids = [e.id for e in ellipsoids]
            self._states[stamp] = _Frame(state, ids, ellipsoid_msg.voxel_size, frame_id)

    def _label(self, stamp: int) -> None:
        """The part voxels of a frame the model has taken, once its labelled voxels are in."""
        frame = self._states.pop(stamp)
        voxel_msg = self._voxels.pop(stamp)
        assert self.voxel_pub is not None
        if self._labelled_ns is not None and stamp <= self._labelled_ns:
            # The labeller votes with the frames before this one: it takes them in order.
            self.problems.report(
                "voxels:late",
                f"labelled_voxels of frame {stamp} came after those of a later frame: skipped",
            )
            return
        try:
            voxels = labelled_voxels_from_cloud(
                voxel_msg, field="ellipsoid", voxel_size=frame.voxel_size
            )
            parts = refine_part_voxels(self.labeller, voxels, frame.ellipsoid_ids, frame.state)
        except (MessageError, ValueError) as err:
            self.problems.report(
                f"voxels:{error_cause(err)}", f"labelled_voxels of frame {stamp} skipped: {err}"
            )
            return
        self._labelled_ns = stamp
        self.voxel_pub.publish(
            labelled_voxels_to_cloud(parts, frame_id=frame.frame_id, field="part")
        )

    def _forget_older_than(self, stamp: int) -> None:
        expired = [s for s in self._states if s < stamp]
        if expired:
            self.problems.report(
                "voxels:missing",
                f"no labelled_voxels for frame {expired[0]} within pair_timeout_s "
                f"({self.settings.pair_timeout_s} s): no part_voxels for it (does the "
                f"decomposition publish {self.resolve_topic_name('labelled_voxels')}? "
                "part_voxels: false turns them off)",
            )
        for pending in (self._ellipsoids, self._joints, self._voxels, self._states):
            for old in [s for s in pending if s < stamp]:
                del pending[old]


@dataclass(frozen=True)
class _Frame:
    """What the part voxels of a frame need from its model update."""

    state: ModelState
    ellipsoid_ids: list[int]
    voxel_size: float
    frame_id: str


def main(args=None) -> int:
    return run_node(LooseLimbedModelNode, args)
