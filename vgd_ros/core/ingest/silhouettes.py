"""Camera ingest: per-camera foreground probabilities, synchronized into multi-view sets.

This is the stage behind the ``camera_ingest`` node and the first step of ``vgd run``: raw images
of each camera go in one at a time, :class:`~vgd_ros.core.types.Silhouettes` come out whenever the
synchronizer completes a set. Their images are uint8 levels (P × 255, rounded), the mono8 form
that ``MultiViewSilhouettes`` carries: the node graph and the offline runner then fuse
bit-identical inputs, and the node publishes them without converting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vgd_ros.core.ingest.background import (
    BackgroundModel,
    BackgroundParams,
    silhouette_to_levels,
)
from vgd_ros.core.ingest.holes import fill_small_holes
from vgd_ros.core.ingest.sync import MultiViewSynchronizer, SyncedSet, SyncStats
from vgd_ros.core.types import Rig, Silhouettes
from vgd_ros.errors import ImageMismatchError

__all__ = [
    "IMAGE_KIND_ENCODINGS",
    "IMAGE_KIND_FRAMES",
    "IMAGE_KIND_SILHOUETTES",
    "IngestParams",
    "IngestStage",
]

#: Values of ``RigCalibration.image_kind``.
IMAGE_KIND_FRAMES = 0
IMAGE_KIND_SILHOUETTES = 1

#: What each image kind is called and the ``sensor_msgs/Image`` encodings it reads: camera frames
#: go to the background model, which learns uint8 grey levels; silhouettes are uint8 masks or
#: float probabilities of one channel.
IMAGE_KIND_ENCODINGS: dict[int, tuple[str, tuple[str, ...]]] = {
    IMAGE_KIND_FRAMES: ("camera frames", ("bgr8", "rgb8", "mono8")),
    IMAGE_KIND_SILHOUETTES: ("silhouettes", ("mono8", "32FC1")),
}


@dataclass(frozen=True)
class IngestParams:
    """Parameters of :class:`IngestStage`.

    Attributes:
        cameras: names of the cameras this stage serves; empty = every camera of the rig. Several
            stages (nodes) may each serve a subset; the fusion synchronizes their outputs.
        queue_size: messages kept per camera while waiting for a set (synchronizer queue).
        max_interval_s: largest stamp spread accepted within a set, seconds; 0 = half the
            cameras' frame period, estimated from their stamps, which tells one capture instant
            from the next (with ``silent_timeout_s`` 0: no limit).
        silent_timeout_s: how long (stamp time) the synchronizer waits for a camera: one whose
            stamps lag the newest stamp by more than this many seconds (stopped, or its clock
            that far behind) is left out of the sets until it speaks again; 0 = always wait for
            all cameras, and no partial sets.
        min_cameras: fewest cameras a set may have: a capture instant that lacks a camera's
            image (lost, late beyond the wait, refused) gives a set of the cameras present if
            they are at least this many. Below 1: that fraction of the served cameras, rounded
            up; from 1: a number of cameras. 0.75 (3 of 4, 6 of 8, 12 of 16, every camera of 3):
            a camera left out carves nothing, so the grid keeps the volume that only its view
            would have removed, and each missing camera costs some part quality (the dancer on 8
            cameras, 25 % of each camera's images lost: sets of at least 8 / 6 / 4 cameras gave
            2 / 28 / 40 of 40 instants, union IoU 0.69 / 0.69 / 0.69, ARI 0.75 / 0.72 / 0.70,
            over-segmentation 5.0 / 8.0 / 9.3): a camera or two missing an image costs no
            instant, while an instant that lacks more than a quarter of the rig, a rig-wide
            fault more likely than chance losses, gives no set.
        max_hole_fraction: background regions enclosed by a camera's foreground and smaller
            than this share of its image are filled (``vgd_ros.core.ingest.holes``: one hole
            would carve a tunnel through the volume); 0 = off. 0.0004 (30 pixels at 320×240,
            123 at 640×480).
        background: the per-camera background model.
    """

    cameras: tuple[str, ...] = ()
    queue_size: int = 10
    max_interval_s: float = 0.0
    silent_timeout_s: float = 1.0
    min_cameras: float = 0.75
    max_hole_fraction: float = 0.0004
    background: BackgroundParams = field(default_factory=BackgroundParams)

    def __post_init__(self) -> None:
        if self.queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {self.queue_size!r}")
        for name in ("max_interval_s", "silent_timeout_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 <= self.max_hole_fraction < 1:
            raise ValueError(
                f"max_hole_fraction must be in [0, 1), got {self.max_hole_fraction!r}"
            )
        m = self.min_cameras
        if not (0 < m < 1 or (m >= 1 and float(m).is_integer())):
            raise ValueError(
                "min_cameras must be a fraction in (0, 1) or a whole number >= 1, "
                f"got {self.min_cameras!r}"
            )

    def min_cameras_of(self, served: int) -> int:
        """The fewest cameras of a set when ``served`` cameras are served (at most all)."""
        if self.min_cameras < 1:
            return max(1, math.ceil(self.min_cameras * served - 1e-9))
        return min(int(self.min_cameras), served)


class IngestStage:
    """Background models of a rig's cameras and the synchronizer of their foreground images.

    Args:
        rig: the calibrated rig.
        params: stage parameters.
        image_kind: ``IMAGE_KIND_FRAMES`` (segment against a learned background) or
            ``IMAGE_KIND_SILHOUETTES`` (images already are masks / probabilities × 255).
        background_until_ns: frames stamped before this instant show only the background and
            are learned; 0 = learn the first ``background.learn_frames`` frames of each camera.
        previous: the stage of the calibration this one replaces. A camera it served keeps its
            background model when its image size, the image kind and the background parameters
            are unchanged: a re-sent calibration (a restarted publisher re-latching it) must not
            make the model learn the subject in the live frames as background. Its
            synchronizer (queued images, statistics) is kept too when every served camera is
            kept and the parameters are the same. The other cameras start afresh
            (:attr:`changed`).

    Raises:
        ValueError: a camera of ``params.cameras`` that the rig lacks.
    """

    def __init__(
        self,
        rig: Rig,
        params: IngestParams,
        *,
        image_kind: int = IMAGE_KIND_FRAMES,
        background_until_ns: int = 0,
        previous: IngestStage | None = None,
    ) -> None:
        names = params.cameras or rig.names
        missing = [n for n in names if n not in rig.names]
        if missing:
            raise ValueError(f"cameras {missing!r} are not in the rig calibration {rig.names!r}")
        self.rig = rig
        self.params = params
        self.names: tuple[str, ...] = tuple(names)
        self.image_kind = image_kind
        self.background_until_ns = background_until_ns
        self._sizes = {c.name: (c.height, c.width) for c in rig.cameras}
        self._frame_ids = {c.name: c.optical_frame_id for c in rig.cameras}
        self._models: dict[str, BackgroundModel] = {}
        changed = []
        for name in self.names:
            if previous is not None and previous._can_hand_over(name, self):
                self._models[name] = previous._models[name]
            else:
                self._models[name] = BackgroundModel(params.background)
                if previous is not None and name in previous._models:
                    changed.append(name)
        #: Cameras the previous stage served that start with a fresh background model.
        self.changed: tuple[str, ...] = tuple(changed)
        #: Images left out per camera for want of a background (see :meth:`add_image`).
        self.without_background: dict[str, int] = {}
        # Cameras whose background was learned from frames before background_until.
        self._learned_before_until = {
            name
            for name in self.names
            if previous is not None
            and self._models[name] is previous._models.get(name)
            and name in previous._learned_before_until
        }
        if (
            previous is not None
            and not changed
            and previous.names == self.names
            and previous.params == params
        ):
            self._sync = previous._sync
        else:
            self._sync = MultiViewSynchronizer(
                self.names,
                queue_size=params.queue_size,
                max_interval_ns=round(params.max_interval_s * 1e9) or None,
                silent_timeout_ns=round(params.silent_timeout_s * 1e9) or None,
                min_streams=params.min_cameras_of(len(self.names)),
            )

    def _can_hand_over(self, camera: str, successor: IngestStage) -> bool:
        """Whether ``successor`` may go on with this stage's background model of ``camera``."""
        return (
            camera in self._models
            and self._sizes[camera] == successor._sizes[camera]
            and self.image_kind == successor.image_kind
            and self.params.background == successor.params.background
        )

    @property
    def kind_encodings(self) -> tuple[str, tuple[str, ...]]:
        """The image kind's entry of :data:`IMAGE_KIND_ENCODINGS`."""
        # add_image segments every kind but silhouettes as camera frames: name them so too.
        return IMAGE_KIND_ENCODINGS.get(self.image_kind, IMAGE_KIND_ENCODINGS[IMAGE_KIND_FRAMES])

    def image_size(self, camera: str) -> tuple[int, int]:
        """Calibrated image width and height of a camera of the rig."""
        h, w = self._sizes[camera]
        return w, h

    def background_source(self, newest_stamp_ns: int) -> str:
        """Which frames a fresh background model learns from, as a log line says it.

        Args:
            newest_stamp_ns: the newest image stamp seen so far (-1 before any).
        """
        if self.image_kind == IMAGE_KIND_SILHOUETTES:
            return "its images are silhouettes: no background is learned"
        if newest_stamp_ns < self.background_until_ns:
            return (
                f"its background is learned from its frames stamped before background_until "
                f"({self.background_until_ns} ns)"
            )
        # add_image falls back to learning the first learn_frames frames when the learning
        # interval is over, or when there is none (background_until = 0).
        over = "background_until is past, so " if self.background_until_ns > 0 else ""
        return (
            f"{over}its background is learned from its next "
            f"{self.params.background.learn_frames} frames (ingest.background.learn_frames), "
            "which should show no subject"
        )

    @property
    def sync_stats(self) -> SyncStats:
        return self._sync.stats

    def add_image(self, camera: str, stamp_ns: int, pixels: np.ndarray) -> list[Silhouettes]:
        """Offer one camera image; return the silhouette sets it completes (oldest first), their
        images as uint8 levels (P × 255).

        Args:
            camera: camera name (must be served by this stage).
            stamp_ns: capture stamp, nanoseconds.
            pixels: (H, W, 3) uint8 colour or (H, W) uint8 grey / mask image of the calibrated
                size.

        Raises:
            ValueError: an unknown camera.
            ImageMismatchError: cause ``"encoding"``: pixels this image kind cannot read (float
                camera frames, colour silhouettes); ``"size"``: an image of the wrong size;
                ``"channels"``: another channel count than the background was learned from.
        """
        if camera not in self._models:
            raise ValueError(f"camera {camera!r} is not served here (serving {self.names!r})")
        self._check_pixel_type(camera, pixels)
        if pixels.shape[:2] != self._sizes[camera]:
            h, w = self._sizes[camera]
            raise ImageMismatchError(
                f"camera {camera!r}: image width x height {pixels.shape[1]}x{pixels.shape[0]} "
                f"differs from its CameraInfo's {w}x{h}",
                "size",
            )
        if self.image_kind == IMAGE_KIND_SILHOUETTES:
            levels = silhouette_to_levels(pixels)
        else:
            model = self._models[camera]
            if stamp_ns < self.background_until_ns:
                model.learn(pixels)
                self._learned_before_until.add(camera)
                return []
            if self.background_until_ns > 0 and model.n_learned > 0:
                levels = model.foreground_levels(pixels)
            elif self._lacks_background(camera):
                self.without_background[camera] = self.without_background.get(camera, 0) + 1
                return []
            else:
                levels = model.update(pixels)
                if levels is None:
                    return []
        h, w = self._sizes[camera]
        levels = fill_small_holes(levels, int(self.params.max_hole_fraction * h * w))
        return self._silhouettes(self._sync.add(camera, stamp_ns, levels))

    def _lacks_background(self, camera: str) -> bool:
        """Whether ``camera`` missed the background interval that other cameras learned from
        (its background frames dropped, or its first image came later).

        Its images are left out of the sets (the synchronizer forms them without it, as for a
        silent camera): the fallback of learning its next ``learn_frames`` frames would learn
        the subject in view as background, and its silhouettes would carve the subject away
        (one camera's miss outweighs the others' hits in the fusion; a hard capture whose one
        background frame two cameras dropped kept 0.71 of the grid's voxels in ellipsoids,
        4.5 ellipsoids for 12 parts, against 0.92 and 11.6 with them left out). Where no camera
        learned from the interval, or too few to form a set without the others
        (``min_cameras``), the fallback is all there is; a camera that a new calibration changed
        (:attr:`changed`) takes it too, as its warning says.
        """
        return (
            self.background_until_ns > 0
            and self._models[camera].n_learned == 0
            and camera not in self.changed
            and len(self._learned_before_until) >= self.params.min_cameras_of(len(self.names))
        )

    def flush(self) -> list[Silhouettes]:
        """End of input: the silhouette sets still queued that no later image could change.

        See :meth:`~vgd_ros.core.ingest.sync.MultiViewSynchronizer.flush`; ``vgd run`` calls it at
        the end of the bag so that the last capture instant is not lost.
        """
        return self._silhouettes(self._sync.flush())

    def _silhouettes(self, sets: list[SyncedSet]) -> list[Silhouettes]:
        return [
            Silhouettes(
                stamp_ns=s.stamp_ns,
                names=s.streams,
                probabilities=tuple(m.payload for m in s.messages),
                source_stamps_ns=tuple(m.stamp_ns for m in s.messages),
                frame_ids=tuple(self._frame_ids[m.stream] for m in s.messages),
            )
            for s in sets
        ]

    def _check_pixel_type(self, camera: str, pixels: np.ndarray) -> None:
        """Raise unless the pixels are of a type the image kind reads (see ``add_image``)."""
        channels = pixels.shape[2] if pixels.ndim == 3 else 1
        if self.image_kind == IMAGE_KIND_SILHOUETTES:
            usable = channels == 1 and (
                pixels.dtype == np.uint8 or np.issubdtype(pixels.dtype, np.floating)
            )
        else:
            usable = pixels.dtype == np.uint8 and channels in (1, 3)
        if not usable or pixels.ndim not in (2, 3):
            kind, encodings = self.kind_encodings
            raise ImageMismatchError(
                f"camera {camera!r}: {pixels.dtype} pixels of shape {pixels.shape!r} are not "
                f"usable for {kind}: supported encodings {', '.join(encodings)}",
                "encoding",
            )

    def reset(self) -> None:
        """Forget queued images (after time jumped backwards); the background stays learned."""
        self._sync.reset()
