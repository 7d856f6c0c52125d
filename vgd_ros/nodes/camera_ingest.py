"""``camera_ingest``: camera images → synchronized foreground probabilities (``silhouettes``).

Subscribes to ``rig_calibration`` (latched) and, once it arrives, to ``<cam>/image_raw`` of each
served camera (sensor-data QoS); publishes ``silhouettes`` (MultiViewSilhouettes) with the capture
stamp. Several instances may each serve a subset of the cameras (parameter ``ingest.cameras``).
Runs :class:`vgd_ros.core.ingest.silhouettes.IngestStage`.

Bad input is logged once per cause (the field and its value), counted in ``problems.counts``, and
skipped: an image whose size, encoding or data length is wrong (an encoding the calibration's
image kind cannot read too: 32FC1 camera frames, bgr8 silhouettes), an image stamped no later
than the camera's previous one (held until the next image tells a bad stamp from a loop: see
:mod:`vgd_ros.core.stamps`), a calibration that is not valid or whose header.frame_id is not
the parameter ``frame_id`` (the whole message is rejected; the previous calibration, if any,
stays in use). A new calibration keeps each served camera's learned background (and the queued
images) unless that camera's image size or the image kind changed: then the camera starts
afresh, with a warning that says which frames it learns from. Every ``health_period_s`` the
node warns while no valid calibration has arrived, and reports silent cameras and cameras that
drop frames. After ``idle_flush_s`` without images the synchronizer is flushed, so the last
capture instant before a source stops comes out (``vgd run`` flushes at the end of the bag).
"""

from __future__ import annotations

import dataclasses
import time

from rclpy.clock import Clock, ClockType
from rclpy.subscription import MessageInfo
from sensor_msgs.msg import Image
from vgd_msgs.msg import MultiViewSilhouettes, RigCalibration

from vgd_ros.config import IngestSettings
from vgd_ros.conversions.camera import image_to_array, rig_from_msg
from vgd_ros.conversions.cdr import image_from_cdr, silhouettes_to_cdr
from vgd_ros.core.ingest.silhouettes import IngestStage
from vgd_ros.core.stamps import StampOrder, StampVerdict
from vgd_ros.errors import ImageMismatchError, VgdError
from vgd_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    GuardedNode,
    ProblemLog,
    check_stamp,
    declare_settings,
    received_stamp,
    run_node,
)
from vgd_ros.nodes.diagnostics import NodeDiagnostics
from vgd_ros.warmup import warm_up

#: Fewest images that make a drop rate meaningful: of the busiest camera in a health period, or
#: of a camera since the start (the synchronizer's unmatched count).
MIN_IMAGES_FOR_DROP_RATE = 10


class CameraIngestNode(GuardedNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("camera_ingest", **kwargs)
        self.settings = declare_settings(self, IngestSettings)
        self.problems = ProblemLog(self)
        self.stage: IngestStage | None = None
        #: Times the state was reset because time jumped backwards.
        self.resets = 0
        #: Health checks that found no valid calibration (each one logs a warning).
        self.calibration_warnings = 0
        self._calibration: RigCalibration | None = None
        self._image_subs: list = []
        #: Stamp order of the served cameras (duplicates, reordering, restarts); a jump of one
        #: camera waits for confirmation, so one wild stamp never resets the node.
        self.stamps = StampOrder(confirm_jumps=True)
        #: Per camera, the image whose stamp jump is held: (stamp, message).
        self._held: dict[str, tuple[int, Image]] = {}
        #: Images taken per camera, bad ones included (health checks; the test harness).
        self.received: dict[str, int] = {}
        #: Silhouette sets published so far (the test harness).
        self.sets_published = 0
        self._last_health: dict[str, int] = {}
        # Compiled before the first subscription: the first images must not wait for it.
        warm_s = warm_up(["ingest"])
        self.diagnostics = NodeDiagnostics(self)
        self.diagnostics.watch(self._sync_counters)
        self.publisher = self.create_publisher(MultiViewSilhouettes, "silhouettes", RELIABLE_QOS)
        self.create_subscription(
            RigCalibration, "rig_calibration", self._on_calibration, LATCHED_QOS
        )
        self.create_timer(self.settings.health_period_s, self._check_health)
        #: Wall-clock time of the last image taken, while the synchronizer may hold a set.
        self._idle_since: float | None = None
        if self.settings.idle_flush_s > 0:
            # A steady clock: under sim time the node's clock stops with the bag's /clock, and
            # the end of a bag is when the flush is needed.
            self.create_timer(
                self.settings.idle_flush_s / 4,
                self._flush_when_idle,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        self.diagnostics.ready(warm_s)

    def _on_calibration(self, msg: RigCalibration) -> None:
        # Field-wise equality: serialized bytes differ in their uninitialised CDR padding.
        if msg == self._calibration:
            return
        expected, frame = self.settings.frame_id, msg.header.frame_id
        if expected and frame != expected:
            self.problems.report(
                f"calibration:frame_id:{frame}",
                f"rig_calibration rejected: header.frame_id {frame!r} is not the world frame "
                f"{expected!r} of parameter frame_id (an empty frame_id accepts any frame)",
            )
            return
        try:
            rig, image_kind, background_until = rig_from_msg(msg)
        except (VgdError, ValueError) as err:
            # One cause per distinct error: its text names the camera, field and value.
            self.problems.report(f"calibration:{err}", f"rig_calibration rejected: {err}")
            return
        wanted = self.settings.ingest.cameras or rig.names
        for name in wanted:
            if name not in rig.names:
                self.problems.report(
                    f"missing:{name}",
                    f"ingest.cameras names {name!r}, which rig_calibration.camera_names "
                    f"{list(rig.names)} lacks: not served",
                )
        served = tuple(n for n in wanted if n in rig.names)
        if not served:
            return
        params = dataclasses.replace(self.settings.ingest, cameras=served)
        previous = self.stage
        # A re-sent calibration (even one differing only in header.stamp) keeps each unchanged
        # camera's learned background: a fresh model would learn the subject as background.
        stage = IngestStage(
            rig,
            params,
            image_kind=image_kind,
            background_until_ns=background_until,
            previous=previous,
        )
        self._calibration = msg
        self.stage = stage
        if previous is not None:
            for name in stage.changed:
                (w0, h0), (w, h) = previous.image_size(name), stage.image_size(name)
                self.get_logger().warning(
                    f"rig_calibration changed camera {name!r} (image {w0}x{h0} "
                    f"{previous.kind_encodings[0]} -> {w}x{h} {stage.kind_encodings[0]}): its "
                    "background model starts afresh; "
                    f"{stage.background_source(self.stamps.newest_ns)}"
                )
            if previous.names == stage.names:
                return  # the image subscriptions stay as they are
        for sub in self._image_subs:
            self.destroy_subscription(sub)
        # Raw: the pixels are read as a view of the received bytes (conversions.cdr), without
        # rclpy's conversion (0.18 ms of a 640x480 bgr8 image).
        self._image_subs = [
            self.create_subscription(
                Image,
                f"{name}/image_raw",
                lambda m, info, n=name: self._on_image(n, m, info),
                SENSOR_QOS,
                raw=True,
            )
            for name in stage.names
        ]
        self.get_logger().info(f"serving cameras {list(stage.names)}")

    def _on_image(self, camera: str, msg: Image | bytes, info: MessageInfo | None = None) -> None:
        stage = self.stage
        if stage is None:
            return
        self.diagnostics.received(camera, info)
        try:
            if isinstance(msg, bytes):
                try:
                    with self.diagnostics.stage("conversion"):
                        msg = image_from_cdr(msg)
                except VgdError as err:
                    self.problems.report(f"image:{camera}/image_raw.cdr", f"image dropped: {err}")
                    return
            self._handle(stage, camera, msg)
        finally:
            # Every image counts, bad ones too, once handled and its sets published: a reader
            # of `received` (the test harness) then sees them in `sets_published` too.
            self.received[camera] = self.received.get(camera, 0) + 1

    def _handle(self, stage: IngestStage, camera: str, msg: Image) -> None:
        stamp = received_stamp(self.problems, f"{camera}/image_raw", msg.header.stamp)
        if stamp is None:
            return
        previous = self.stamps.last_ns(camera)
        verdict = check_stamp(
            self, self.stamps, self.problems, camera, stamp,
            label=f"{camera}/image_raw", what="image", **self._skew_report(),
        )  # fmt: skip
        replay = [(c, *self._held.pop(c)) for c in self.stamps.confirmed if c in self._held]
        # A held image that this one neither confirmed nor replaced went nowhere: dropped.
        dropped = self._held.pop(camera, None)
        if dropped is not None and previous is not None:
            self._report_held_drop(camera, dropped[0], previous)
        if verdict is StampVerdict.HELD:
            self._held[camera] = (stamp, msg)
            return
        if self.stamps.rebased == camera and previous is not None:
            step = previous - min(t for c, t, _ in replay if c == camera)
            self.problems.report(
                f"stamp-stepped:{camera}",
                f"{camera}/image_raw: header.stamp went back {step / 1e9:.3f} s "
                "and the camera's next images follow, while the other cameras went on: its "
                "clock was stepped; not a restart, its images are judged by their new stamps",
            )
        if verdict is StampVerdict.RESTART:
            # The pass before ended: its last sets come out before the state is forgotten.
            self._publish(stage, stage.flush())
            stage.reset()
            self.resets += 1
        for held_camera, held_stamp, held_msg in replay:
            self._take(stage, held_camera, held_stamp, held_msg)
        if verdict is not StampVerdict.STALE:
            self._take(stage, camera, stamp, msg)

    def _skew_report(self) -> dict:
        """What check_stamp says of a camera behind the others: the synchronizer's wait decides
        whether its images are left out of the sets or waited for."""
        wait_s = self.settings.ingest.silent_timeout_s
        if wait_s == 0:
            return {"skew_effect": "images kept: the sets wait for them (silent_timeout_s 0)"}
        return {
            "skew_ns": round(wait_s * 1e9),
            "skew_effect": f"its images are left out of the sets while they are more than "
            f"ingest.silent_timeout_s ({wait_s:g} s) behind",
        }

    def _report_held_drop(self, camera: str, held_ns: int, previous_ns: int) -> None:
        """A held stamp that neither another camera nor this one's next image followed."""
        if abs(held_ns - previous_ns) > self.stamps.jump_ns:
            self.problems.report(
                f"stamp-wild:{camera}",
                f"{camera}/image_raw: header.stamp {held_ns} ns jumped more than "
                f"{self.stamps.jump_ns / 1e9:g} s from the camera's previous image and no "
                "other camera, nor its next image, followed: a wild stamp, image dropped",
            )
        else:
            self.problems.report(
                f"stamp:{camera}",
                f"{camera}/image_raw: header.stamp {held_ns} ns is not later than the previous "
                f"image's {previous_ns} ns and no other camera went back alike (duplicate or out "
                "of order): image dropped",
            )

    def _take(self, stage: IngestStage, camera: str, stamp: int, msg: Image) -> None:
        topic = f"{camera}/image_raw"
        try:
            with self.diagnostics.stage("conversion"):
                pixels = image_to_array(msg, field=topic)
        except VgdError as err:
            # Messages start with "<camera>/image_raw.<field>": one cause per camera and field.
            self.problems.report(f"image:{str(err).split()[0]}", f"image dropped: {err}")
            return
        try:
            with self.diagnostics.stage("foreground"):
                sets = stage.add_image(camera, stamp, pixels)
        except ImageMismatchError as err:
            # The stage sees pixels, not the message: name the encoding that gave them here.
            field = f"{topic}.encoding {msg.encoding!r}" if err.cause == "encoding" else topic
            self.problems.report(f"image:{topic}.{err.cause}", f"image dropped: {field}: {err}")
            return
        self._idle_since = time.monotonic()
        if camera in stage.without_background:
            self.problems.report(
                f"no-background:{camera}",
                f"camera {camera!r} has no background: none of its images came before "
                f"background_until ({stage.background_until_ns} ns), from which the other "
                "cameras learned theirs; its images are left out of the sets (learned from "
                "frames with the subject in view, its silhouettes would carve the subject away)",
            )
        self._check_frame_id(stage, camera, msg.header.frame_id)
        self._publish(stage, sets)

    def _check_frame_id(self, stage: IngestStage, camera: str, frame: str) -> None:
        """Say once per camera when its images carry another camera's optical frame: swapped
        topics, most likely. The image is kept (the topic it came on names its camera). Any
        other frame_id, empty included, is taken without a word: drivers name their frames
        freely, and the silhouettes carry the calibration's frame anyway."""
        frames = {cam.name: cam.optical_frame_id for cam in stage.rig.cameras}
        owner = next((name for name, f in frames.items() if f == frame), camera)
        if owner != camera:
            self.problems.report(
                f"frame_id:{camera}",
                f"{camera}/image_raw.header.frame_id {frame!r} is camera {owner!r}'s optical "
                f"frame in rig_calibration, not {camera!r}'s {frames[camera]!r}: are the "
                "topics swapped? Images kept (the topic names the camera)",
            )

    def _publish(self, stage: IngestStage, sets: list) -> None:
        frame_id = stage.rig.frame_id
        for silhouettes in sets:
            with self.diagnostics.stage("publish"):
                # Serialized here: rclpy's serialization of 8 images took 5 ms.
                self.publisher.publish(silhouettes_to_cdr(silhouettes, frame_id=frame_id))
            self.sets_published += 1
            self.diagnostics.sent("silhouettes")

    def _sync_counters(self) -> dict[str, int]:
        """The synchronizer's counters for /diagnostics: images no set took, per camera, the
        sets formed without some camera, the images waiting."""
        if self.stage is None:
            return {}
        stats = self.stage.sync_stats
        out = {f"dropped {name}": s.dropped for name, s in sorted(stats.streams.items())}
        out |= {f"left out {name}": s.left_out for name, s in sorted(stats.streams.items())}
        out |= {
            f"no background {name}": n for name, n in sorted(self.stage.without_background.items())
        }
        out["partial sets"] = stats.partial_sets
        out["queue images"] = sum(s.queued for s in stats.streams.values())
        return out

    @property
    def holds_images(self) -> bool:
        """Whether the synchronizer may still hold images that the idle flush will emit."""
        return self._idle_since is not None

    def _flush_when_idle(self) -> None:
        """No image for ``idle_flush_s``: emit the sets the policy forms if none comes any more."""
        idle = self._idle_since
        if self.stage is None or idle is None:
            return
        if time.monotonic() - idle >= self.settings.idle_flush_s:
            self._publish(self.stage, self.stage.flush())
            # After publishing: a reader of holds_images (the harness) then finds the flushed
            # sets counted in sets_published.
            self._idle_since = None

    def _check_health(self) -> None:
        if self.stage is None:
            self.calibration_warnings += 1
            self.get_logger().warning(
                "no valid rig calibration received yet on "
                f"{self.resolve_topic_name('rig_calibration')}: images are not processed "
                "(a calibration publisher must offer transient local durability)"
            )
            return
        period = self.settings.health_period_s
        fraction = self.settings.drop_warning_fraction
        counts = {
            n: self.received.get(n, 0) - self._last_health.get(n, 0) for n in self.stage.names
        }
        self._last_health.update({n: self.received.get(n, 0) for n in self.stage.names})
        busiest = max(counts.values())
        stats = self.stage.sync_stats.streams
        for name, count in counts.items():
            if count == 0 and busiest > 0:
                self.problems.report(
                    f"silent:{name}",
                    f"camera {name!r} is silent: no image on {name}/image_raw in {period} s, "
                    f"{busiest} from the busiest camera",
                )
            elif busiest >= MIN_IMAGES_FOR_DROP_RATE and count < (1 - fraction) * busiest:
                left_out = stats[name].left_out if name in stats else 0
                self.problems.report(
                    f"dropping:{name}",
                    f"camera {name!r} drops frames: {count} images on {name}/image_raw in "
                    f"{period} s, {busiest} from the busiest camera; {left_out} sets formed "
                    "without it so far",
                )
            s = stats.get(name)
            if (
                s is not None
                and s.received >= MIN_IMAGES_FOR_DROP_RATE
                and (s.dropped > fraction * s.received)
            ):
                self._report_unmatched(name, s.received, s.dropped)

    def _report_unmatched(self, name: str, received: int, dropped: int) -> None:
        """A camera's images that found no set: blame the cameras that sent fewer images (an
        instant one camera misses leaves every other camera's image of it unmatched), and
        this camera only when none did."""
        short = {
            other: self.received.get(other, 0)
            for other in self.stage.names
            if other != name and self.received.get(other, 0) < received - dropped // 2
        }
        for other, count in short.items():
            self.problems.report(
                f"dropping:{other}",
                f"camera {other!r} drops frames: {count} images on {other}/image_raw, "
                f"{received} on {name}/image_raw; the other cameras' images of the instants it "
                "misses find no set",
            )
        if not short:
            self.problems.report(
                f"unmatched:{name}",
                f"camera {name!r}: {dropped} of {received} images could not be matched into a "
                "synchronized set",
            )


def main(args=None) -> int:
    return run_node(CameraIngestNode, args)
