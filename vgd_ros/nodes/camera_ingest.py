"""``camera_ingest``: camera images → synchronized foreground probabilities (``silhouettes``).

Subscribes to ``rig_calibration`` (latched) and, once it arrives, to ``<cam>/image_raw`` of each
served camera (sensor-data QoS); publishes ``silhouettes`` (MultiViewSilhouettes) with the capture
stamp. Several instances may each serve a subset of the cameras (parameter ``ingest.cameras``).
Runs :class:`vgd_ros.core.ingest.IngestStage`.
"""

from __future__ import annotations

import dataclasses

from rclpy.node import Node
from sensor_msgs.msg import Image
from vgd_msgs.msg import MultiViewSilhouettes, RigCalibration

from vgd_ros.config import IngestSettings
from vgd_ros.conversions.camera import (
    image_to_array,
    rig_from_msg,
    silhouettes_to_msg,
    time_to_ns,
)
from vgd_ros.core.ingest import IngestStage
from vgd_ros.errors import VgdError
from vgd_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    ProblemLog,
    declare_settings,
    run_node,
)

#: A stamp this much older than the newest one seen means the source restarted (a bag loop).
TIME_JUMP_NS = 1_000_000_000
#: Seconds between health checks (calibration missing, silent or dropping cameras).
HEALTH_PERIOD_S = 5.0
#: Fraction of a camera's frames dropped by the synchronizer that is worth a warning.
DROP_WARNING_FRACTION = 0.3


class CameraIngestNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("camera_ingest", **kwargs)
        self.settings = declare_settings(self, IngestSettings)
        self.problems = ProblemLog(self)
        self.stage: IngestStage | None = None
        self._calibration_key: bytes | None = None
        self._image_subs: list = []
        self._newest_ns = -1
        self._received: dict[str, int] = {}
        self._last_health: dict[str, int] = {}
        self.publisher = self.create_publisher(MultiViewSilhouettes, "silhouettes", RELIABLE_QOS)
        self.create_subscription(
            RigCalibration, "rig_calibration", self._on_calibration, LATCHED_QOS
        )
        self.create_timer(HEALTH_PERIOD_S, self._check_health)

    def _on_calibration(self, msg: RigCalibration) -> None:
        from rclpy.serialization import serialize_message

        key = serialize_message(msg)
        if key == self._calibration_key:
            return
        try:
            rig, image_kind, background_until = rig_from_msg(msg)
            wanted = self.settings.ingest.cameras or rig.names
            missing = [n for n in wanted if n not in rig.names]
            for name in missing:
                self.problems.report(
                    f"missing:{name}", f"camera {name!r} is not in the rig calibration {rig.names}"
                )
            served = tuple(n for n in wanted if n in rig.names)
            params = dataclasses.replace(self.settings.ingest, cameras=served)
            stage = IngestStage(
                rig, params, image_kind=image_kind, background_until_ns=background_until
            )
        except (VgdError, ValueError) as err:
            self.problems.report("calibration", f"rig_calibration rejected: {err}")
            return
        self._calibration_key = key
        self.stage = stage
        for sub in self._image_subs:
            self.destroy_subscription(sub)
        self._image_subs = [
            self.create_subscription(
                Image, f"{name}/image_raw", lambda m, n=name: self._on_image(n, m), SENSOR_QOS
            )
            for name in stage.names
        ]
        self.get_logger().info(f"serving cameras {list(stage.names)}")

    def _on_image(self, camera: str, msg: Image) -> None:
        stage = self.stage
        if stage is None:
            return
        stamp = time_to_ns(msg.header.stamp)
        if stamp + TIME_JUMP_NS < self._newest_ns:
            self.get_logger().info("time jumped backwards (source restarted): state reset")
            stage.reset()
            self._newest_ns = -1
        self._newest_ns = max(self._newest_ns, stamp)
        self._received[camera] = self._received.get(camera, 0) + 1
        try:
            pixels = image_to_array(msg, field=f"{camera}/image_raw")
            sets = stage.add_image(camera, stamp, pixels)
        except (VgdError, ValueError) as err:
            self.problems.report(f"image:{camera}:{type(err).__name__}", str(err))
            return
        frame_id = stage.rig.frame_id
        for silhouettes in sets:
            self.publisher.publish(silhouettes_to_msg(silhouettes, frame_id=frame_id))

    def _check_health(self) -> None:
        if self.stage is None:
            self.get_logger().warning(
                f"no rig calibration received yet on {self.resolve_topic_name('rig_calibration')}"
            )
            return
        stats = self.stage.sync_stats.streams
        for name in self.stage.names:
            received = self._received.get(name, 0)
            if received == self._last_health.get(name, 0) and any(self._received.values()):
                self.problems.report(f"silent:{name}", f"camera {name!r} is silent")
            self._last_health[name] = received
            s = stats.get(name)
            if (
                s is not None
                and s.received >= 10
                and s.dropped > DROP_WARNING_FRACTION * s.received
            ):
                self.problems.report(
                    f"dropping:{name}",
                    f"camera {name!r}: {s.dropped} of {s.received} frames could not be matched",
                )


def main(args=None) -> int:
    return run_node(CameraIngestNode, args)
