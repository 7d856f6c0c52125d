"""``loose_limbed_model``: per-frame ellipsoids and voxels → the Loose-Limbed model over time.

Subscribes to ``ellipsoids`` and ``labelled_voxels`` and pairs them by stamp (the decomposition
publishes both for every frame with the same stamp): the model explains each frame's occupied
voxels itself, and takes the frame's ellipsoids as its detector's candidates. Publishes
``loose_limbed_model`` (LooseLimbedModel, latched, so a late subscriber gets the latest model),
``model_markers`` and, with ``part_voxels`` (default on), ``part_voxels`` (PointCloud2: x, y, z
and the model's ``part`` id of every occupied voxel; -1 for none). Time jumping backwards (a bag
loop, by any amount) restarts the model at its first frame. A frame whose two messages do not
both arrive within ``pair_timeout_s``, or whose messages are malformed, is skipped and logged
once per cause. Runs
:class:`vgd_ros.core.model.loose_limbed.LooseLimbedModel`. The confirmed parts' poses also go out
on ``/tf``, as frames ``part_<id>`` under the model's frame, for RViz and Foxglove.
"""

from __future__ import annotations

from sensor_msgs.msg import PointCloud2
from tf2_msgs.msg import TFMessage
from vgd_msgs.msg import EllipsoidArray, LooseLimbedModel
from visualization_msgs.msg import MarkerArray

from vgd_ros.config import ModelSettings
from vgd_ros.conversions.grid import labelled_voxels_from_cloud, labelled_voxels_to_cloud
from vgd_ros.conversions.model import model_markers, model_to_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg
from vgd_ros.conversions.tf import parts_to_tf
from vgd_ros.core.model.loose_limbed import LooseLimbedModel as Model
from vgd_ros.core.stamps import StampOrder, StampVerdict
from vgd_ros.errors import MessageError
from vgd_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    GuardedNode,
    ProblemLog,
    check_stamp,
    declare_settings,
    error_cause,
    received_stamp,
    run_node,
)
from vgd_ros.nodes.diagnostics import NodeDiagnostics
from vgd_ros.warmup import warm_up


class LooseLimbedModelNode(GuardedNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("loose_limbed_model", **kwargs)
        self.settings = declare_settings(self, ModelSettings)
        self.problems = ProblemLog(self)
        self.model = Model(self.settings.model)
        # Compiled before the subscriptions: the first frames must not wait for it.
        warm_s = warm_up(["model"])
        # Frames come in order from the decomposition: one stamped before the previous is a
        # restart of the source (a loop of the bag), at once.
        self.stamps = StampOrder(stale_run=1)
        self._ellipsoids: dict[int, EllipsoidArray] = {}
        self._voxels: dict[int, PointCloud2] = {}
        #: Ids of the confirmed parts of the latest model, to log each confirmation once.
        self._confirmed: set[int] = set()
        self.diagnostics = NodeDiagnostics(self)
        self.model_pub = self.create_publisher(LooseLimbedModel, "loose_limbed_model", LATCHED_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "model_markers", RELIABLE_QOS)
        self.tf_pub = self.create_publisher(TFMessage, "/tf", RELIABLE_QOS)  # part_<id> frames
        self.voxel_pub = None
        if self.settings.part_voxels:
            self.voxel_pub = self.create_publisher(PointCloud2, "part_voxels", RELIABLE_QOS)
        self.create_subscription(EllipsoidArray, "ellipsoids", self._on_ellipsoids, RELIABLE_QOS)
        self.create_subscription(PointCloud2, "labelled_voxels", self._on_voxels, RELIABLE_QOS)
        self.diagnostics.ready(warm_s)

    def _on_ellipsoids(self, msg: EllipsoidArray) -> None:
        self._keep(self._ellipsoids, "ellipsoids", msg)

    def _on_voxels(self, msg: PointCloud2) -> None:
        self._keep(self._voxels, "labelled_voxels", msg)

    def _keep(self, pending: dict, topic: str, msg) -> None:
        self.diagnostics.received(topic)
        stamp = received_stamp(self.problems, topic, msg.header.stamp)
        if stamp is not None:
            pending[stamp] = msg
            if stamp in self._ellipsoids and stamp in self._voxels:
                self._update(stamp)
            self._forget_older_than(stamp - round(self.settings.pair_timeout_s * 1e9))

    def _update(self, stamp: int) -> None:
        ellipsoid_msg = self._ellipsoids.pop(stamp)
        voxel_msg = self._voxels.pop(stamp)
        verdict = check_stamp(
            self, self.stamps, self.problems, "frames", stamp, label="frames", what="frame"
        )
        if verdict is StampVerdict.RESTART:
            self.model = Model(self.settings.model)
            self._confirmed.clear()
            # What is left of the pass before the restart has later stamps than this frame, and
            # would never expire (nor should it pair with this pass's messages).
            self._ellipsoids = {s: m for s, m in self._ellipsoids.items() if s <= stamp}
            self._voxels = {s: v for s, v in self._voxels.items() if s <= stamp}
        elif verdict is StampVerdict.STALE:
            return
        try:
            _, ellipsoids = ellipsoids_from_msg(ellipsoid_msg)
            voxels = labelled_voxels_from_cloud(
                voxel_msg, field="ellipsoid", voxel_size=ellipsoid_msg.voxel_size
            )
            with self.diagnostics.stage("model"):
                state = self.model.update(stamp, ellipsoids, voxels)
        except (MessageError, ValueError) as err:
            self.problems.report(f"frame:{error_cause(err)}", f"frame {stamp} skipped: {err}")
            return
        confirmed = {p.id for p in state.parts if not p.tentative}
        if confirmed - self._confirmed:
            self.get_logger().info(
                f"parts confirmed: {sorted(confirmed - self._confirmed)} "
                f"({len(confirmed)} confirmed, {len(state.parts) - len(confirmed)} tentative)"
            )
        self._confirmed = confirmed
        frame_id = ellipsoid_msg.header.frame_id
        self.model_pub.publish(model_to_msg(state, frame_id=frame_id))
        self.diagnostics.sent("loose_limbed_model")
        if self.marker_pub.get_subscription_count():  # for viewers only, as the decomposition's
            self.marker_pub.publish(
                model_markers(state, frame_id=frame_id, voxel_size=ellipsoid_msg.voxel_size)
            )
        self.tf_pub.publish(parts_to_tf(state.parts, frame_id=frame_id, stamp_ns=stamp))
        if self.voxel_pub is not None:
            self.voxel_pub.publish(
                labelled_voxels_to_cloud(state.part_voxels, frame_id=frame_id, field="part")
            )

    def _forget_older_than(self, stamp: int) -> None:
        for topic, pending, other in (
            ("labelled_voxels", self._ellipsoids, "ellipsoids"),
            ("ellipsoids", self._voxels, "labelled_voxels"),
        ):
            expired = [s for s in pending if s < stamp]
            if expired:
                self.problems.report(
                    f"unpaired:{topic}",
                    f"no {topic} for frame {expired[0]} within pair_timeout_s "
                    f"({self.settings.pair_timeout_s} s): the frame's {other} are dropped (does "
                    f"the decomposition publish {self.resolve_topic_name(topic)}?)",
                )
            for old in expired:
                del pending[old]


def main(args=None) -> int:
    return run_node(LooseLimbedModelNode, args)
