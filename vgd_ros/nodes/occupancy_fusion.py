"""``occupancy_fusion``: silhouettes → Franco-Boyer occupancy grid and occupied-voxel cloud.

Subscribes to ``rig_calibration`` (latched) and to the silhouette topics of parameter ``inputs``
(one per camera_ingest instance; with several, their sets are synchronized by stamp and merged);
publishes ``occupancy`` (OccupancyGrid3D) and ``occupied_voxels`` (PointCloud2) with the capture
stamp. Runs :class:`vgd_ros.core.fusion.occupancy.OccupancyFusion`.

Bad input is logged once per cause (the field and its value), counted in ``problems.counts``, and
skipped: a silhouette message that cannot be decoded, a set stamped as the previous one of its
topic (a duplicate), a camera missing from the calibration or whose image size differs from its
CameraInfo (that camera is left out, the others are fused), a calibration that is not valid or
whose header.frame_id is not the parameter ``frame_id`` (the previous one, if any, stays in use). A
restart of the source (a set stamped before its topic's previous one; camera_ingest has already
dropped single bad stamps: :mod:`vgd_ros.core.stamps`) resets the synchronizer at that set; an
input silent for ``silent_timeout_s``, or without a set for an instant, is left out of the sets.
Every ``health_period_s`` the node warns while no valid calibration has arrived and reports silent
inputs.
"""

from __future__ import annotations

from rclpy.subscription import MessageInfo
from sensor_msgs.msg import PointCloud2
from vgd_msgs.msg import MultiViewSilhouettes, OccupancyGrid3D, RigCalibration

from vgd_ros.config import FusionSettings
from vgd_ros.conversions.camera import rig_from_msg, silhouettes_from_msg
from vgd_ros.conversions.cdr import occupancy_to_cdr, silhouettes_from_cdr
from vgd_ros.conversions.grid import occupancy_to_cloud
from vgd_ros.core.fusion.occupancy import OccupancyFusion
from vgd_ros.core.ingest.sync import MultiViewSynchronizer, SyncedSet
from vgd_ros.core.stamps import StampOrder, StampVerdict
from vgd_ros.core.types import Silhouettes
from vgd_ros.errors import VgdError
from vgd_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    GuardedNode,
    ProblemLog,
    check_stamp,
    declare_settings,
    received_stamp,
    run_node,
)
from vgd_ros.nodes.diagnostics import NodeDiagnostics
from vgd_ros.warmup import warm_up


class OccupancyFusionNode(GuardedNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("occupancy_fusion", **kwargs)
        self.settings = declare_settings(self, FusionSettings)
        self.problems = ProblemLog(self)
        self.fusion: OccupancyFusion | None = None
        #: Times the state was reset because time jumped backwards.
        self.resets = 0
        #: Sets of fewer cameras than the fusion needs to make a voxel occupied (left out).
        self.thin_sets = 0
        #: Health checks that found no valid calibration (each one logs a warning).
        self.calibration_warnings = 0
        self._calibration: RigCalibration | None = None
        self._frame_id = "world"
        # Sets come in order from camera_ingest (which drops bad stamps): a set stamped before
        # its topic's previous one is a restart of the source, at once.
        self.stamps = StampOrder(stale_run=1)
        self._received = dict.fromkeys(self.settings.inputs, 0)
        self._last_health = dict(self._received)
        self._sync = MultiViewSynchronizer(
            self.settings.inputs,
            queue_size=10,
            max_interval_ns=round(self.settings.max_interval_s * 1e9) or None,
            silent_timeout_ns=round(self.settings.silent_timeout_s * 1e9) or None,
        )
        # Compiled before the first subscription: the first sets must not wait for it.
        warm_s = warm_up(["fusion"])
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.watch(self._sync_counters)
        self.grid_pub = self.create_publisher(OccupancyGrid3D, "occupancy", RELIABLE_QOS)
        self.cloud_pub = self.create_publisher(PointCloud2, "occupied_voxels", RELIABLE_QOS)
        self.create_subscription(
            RigCalibration, "rig_calibration", self._on_calibration, LATCHED_QOS
        )
        # Raw: the images are read as views of the received bytes (conversions.cdr), without
        # rclpy's conversion (5 ms a set of 8 at 640x480).
        for topic in self.settings.inputs:
            self.create_subscription(
                MultiViewSilhouettes, topic,
                lambda m, info, t=topic: self._on_silhouettes(t, m, info), RELIABLE_QOS,
                raw=True,
            )  # fmt: skip
        self.create_timer(self.settings.health_period_s, self._check_health)
        self.diagnostics.ready(warm_s)

    def _on_calibration(self, msg: RigCalibration) -> None:
        # Field-wise equality: serialized bytes differ in their uninitialised CDR padding.
        if msg == self._calibration:
            return  # a latched message received again: the tables are built already
        expected, frame = self.settings.frame_id, msg.header.frame_id
        if expected and frame != expected:
            self.problems.report(
                f"calibration:frame_id:{frame}",
                f"rig_calibration rejected: header.frame_id {frame!r} is not the world frame "
                f"{expected!r} of parameter frame_id, in which the grid bounds are given (an "
                "empty frame_id accepts any frame)",
            )
            return
        try:
            rig, _, _ = rig_from_msg(msg)
            self.fusion = OccupancyFusion(rig, self.settings.geometry(), self.settings.fusion)
        except (VgdError, ValueError) as err:
            # One cause per distinct error: its text names the camera, field and value.
            self.problems.report(f"calibration:{err}", f"rig_calibration rejected: {err}")
            return
        self._calibration = msg
        self._frame_id = rig.frame_id
        too_few = self.fusion.too_few_cameras()
        if too_few is not None:
            self.problems.report(f"rig-too-small:{len(rig.cameras)}", too_few)

    def _check_health(self) -> None:
        if self.fusion is None:
            self.calibration_warnings += 1
            self.get_logger().warning(
                "no valid rig calibration received yet on "
                f"{self.resolve_topic_name('rig_calibration')}: silhouettes are not fused "
                "(a calibration publisher must offer transient local durability)"
            )
            return
        counts = {t: self._received[t] - self._last_health[t] for t in self.settings.inputs}
        self._last_health = dict(self._received)
        busiest = max(counts.values())
        for topic, count in counts.items():
            if count == 0 and busiest > 0:
                self.problems.report(
                    f"silent:{topic}",
                    f"input {topic!r} is silent: no set in {self.settings.health_period_s} s, "
                    f"{busiest} on the busiest input",
                )

    def _on_silhouettes(
        self, topic: str, msg: MultiViewSilhouettes | bytes, info: MessageInfo | None = None
    ) -> None:
        if self.fusion is None:
            return
        self._received[topic] += 1
        self.diagnostics.received(topic, info)
        try:
            with self.diagnostics.stage("conversion"):
                if isinstance(msg, bytes):
                    msg = silhouettes_from_cdr(msg)
                silhouettes = silhouettes_from_msg(msg, levels=True)
        except VgdError as err:
            # Messages start with "silhouettes[<camera>].<field>": one cause per topic and field.
            self.problems.report(f"silhouettes:{topic}:{str(err).split()[0]}", f"{topic}: {err}")
            return
        stamp = received_stamp(self.problems, topic, msg.header.stamp)
        if stamp is None:
            return
        verdict = check_stamp(
            self, self.stamps, self.problems, topic, stamp, label=topic, what="set"
        )
        if verdict is StampVerdict.RESTART:
            for synced in self._sync.flush():  # the pass before ended: its last sets first
                self._fuse_synced(synced)
            self._sync.reset()
            self.resets += 1
        elif verdict is StampVerdict.STALE:
            return
        if len(self.settings.inputs) == 1:
            self._fuse(silhouettes)
            return
        for synced in self._sync.add(topic, stamp, silhouettes):
            self._fuse_synced(synced)

    def _fuse_synced(self, synced: SyncedSet) -> None:
        """Fuse one synchronized set of the inputs' silhouette sets as one."""
        parts = [m.payload for m in synced.messages]
        self._fuse(
            Silhouettes(
                stamp_ns=synced.stamp_ns,
                names=tuple(n for p in parts for n in p.names),
                probabilities=tuple(x for p in parts for x in p.probabilities),
                source_stamps_ns=tuple(t for p in parts for t in p.source_stamps_ns),
                frame_ids=tuple(f for p in parts for f in p.frame_ids),
            )
        )

    def _fuse(self, silhouettes: Silhouettes) -> None:
        assert self.fusion is not None
        cameras = {cam.name: cam for cam in self.fusion.rig.cameras}
        names, images = [], []
        for name, image in zip(silhouettes.names, silhouettes.probabilities, strict=True):
            cam = cameras.get(name)
            if cam is None:
                self.problems.report(
                    f"unknown:{name}",
                    f"silhouettes.camera_names has {name!r}, which rig_calibration.camera_names "
                    f"{list(cameras)} lacks: left out",
                )
            elif image.shape != (cam.height, cam.width):
                self.problems.report(
                    f"size:{name}",
                    f"silhouettes[{name!r}].width x height {image.shape[1]}x{image.shape[0]} "
                    f"differs from its CameraInfo's {cam.width}x{cam.height}: left out",
                )
            else:
                names.append(name)
                images.append(image)
        if not self.fusion.can_fill(len(names)):
            # A partial set of which no voxel could reach the threshold: an empty grid would
            # tell the model that every object is gone. Counted on /diagnostics ("thin sets"),
            # as vgd run counts it.
            self.thin_sets += 1
            return
        with self.diagnostics.stage("fusion"):
            grid = self.fusion.update(
                Silhouettes(silhouettes.stamp_ns, tuple(names), tuple(images))
            )
        with self.diagnostics.stage("publish"):
            # Serialized here: one copy of the grid instead of rclpy's three.
            self.grid_pub.publish(occupancy_to_cdr(grid, frame_id=self._frame_id))
            self.cloud_pub.publish(occupancy_to_cloud(grid, frame_id=self._frame_id))
        self.diagnostics.sent("occupancy")

    def _sync_counters(self) -> dict[str, int]:
        """The thin sets left out, and the input synchronizer's counters (several ingest inputs
        only), for /diagnostics."""
        if len(self.settings.inputs) == 1:
            return {"thin sets": self.thin_sets}
        stats = self._sync.stats
        out = {f"dropped {name}": s.dropped for name, s in sorted(stats.streams.items())}
        out["partial sets"] = stats.partial_sets
        out["queue sets"] = sum(s.queued for s in stats.streams.values())
        out["thin sets"] = self.thin_sets
        return out


def main(args=None) -> int:
    return run_node(OccupancyFusionNode, args)
