"""Writing a synthetic capture to a rosbag2 MCAP bag (``vgd synth``, ``vgd demo``).

Bag content (all stamps and log times are capture stamps; the first frame is at
:data:`~vgd_ros.core.synthetic.EPOCH_NS` = 1 700 000 000 s, so the same arguments give the same
bytes):

* ``rig_calibration`` (``vgd_msgs/RigCalibration``, latched QoS), written once at the first
  stamp: the published calibration — the true one unless a calibration error is requested.
  ``image_kind`` = frames. ``background_until`` = half a frame period before the nominal stamp
  of the first frame showing the objects (between the jittered stamps of the two kinds).
* ``<cam>/image_raw`` (``sensor_msgs/Image``, bgr8, sensor QoS) and ``<cam>/camera_info``
  (``sensor_msgs/CameraInfo``, sensor QoS) for every camera ``cam00``, ``cam01``, ... and frame
  (a camera's dropped frames have neither). Header frame_id ``<cam>_optical``.
* ``ground_truth`` (``vgd_msgs/GroundTruth``, reliable QoS), one per frame at the nominal frame
  stamp. The first ``background_frames`` frames show the empty room only: their ground truth
  has ``background_only = true`` and no parts, and their stamps are before
  ``background_until``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
from vgd_msgs.msg import RigCalibration

from vgd_ros.conversions.camera import array_to_image, camera_info, rig_to_msg
from vgd_ros.conversions.ground_truth import ground_truth_to_msg
from vgd_ros.core.synthetic import (
    Realism,
    build_scene,
    camera_ring,
    capture,
    frame_stamp_ns,
    perturb_rig,
)
from vgd_ros.core.synthetic.scenes import SCENES
from vgd_ros.errors import ConfigError
from vgd_ros.io.bag import QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR, BagWriter

__all__ = ["DEFAULT_BACKGROUND_FRAMES", "HARD_CAPTURE", "write_scene_bag"]

#: Background-only frames written before the objects enter, by default.
DEFAULT_BACKGROUND_FRAMES = 5

#: The hard-capture conditions (``vgd synth --hard``) as keywords of :func:`write_scene_bag`,
#: shaped like a capture the decomposition failed on: a strongly textured room learnt from one
#: background frame, the sensor noise of a cheap camera (sigma 5 grey levels), a quarter of the
#: default pixels and a third of its frame rate.
HARD_CAPTURE: dict[str, Any] = {
    "size": (320, 240),
    "fps": 10.0,
    "background_frames": 1,
    "noise_sigma": 5.0,
    "textured_background": True,
    "texture_contrast": 0.6,
}

#: ``progress(done, total)``, called after each frame.
Progress = Callable[[int, int], None]


def write_scene_bag(
    scene: str,
    out: Path | str,
    *,
    cameras: int | None = None,
    frames: int | None = None,
    fps: float = 30.0,
    size: tuple[int, int] = (640, 480),
    seed: int = 0,
    overwrite: bool = False,
    background_frames: int = DEFAULT_BACKGROUND_FRAMES,
    progress: Progress | None = None,
    **realism: Any,
) -> Path:
    """Render ``scene`` and write it as a bag (see the module docstring for the content).

    Args:
        scene: one of :data:`~vgd_ros.core.synthetic.SCENES`.
        out: the bag folder to create.
        cameras: number of cameras (default: the scene's, 8 or 16).
        frames: frames with the objects in view (default: the scene's, >= 30).
        fps: frame rate, frames per second.
        size: image (width, height), pixels.
        seed: seed of every random draw (noise, drops, jitter, calibration error, texture).
        overwrite: replace an existing ``out``.
        background_frames: empty-room frames before the objects enter.
        progress: called as ``progress(done, total)`` after each frame.
        **realism: fields of :class:`~vgd_ros.core.synthetic.Realism` (``noise_sigma``,
            ``textured_background``, ``texture_contrast``, ``gain_drift``, ``distortion_k1``,
            ``calib_rotation_deg``, ``calib_translation_m``, ``drop_rate``, ``jitter_ms``).

    Returns:
        ``out`` as a Path.

    Raises:
        ConfigError: unknown scene or realism option, or an invalid value.
        BagError: ``out`` exists and ``overwrite`` is false.
    """
    if scene not in SCENES:
        raise ConfigError(f"unknown scene {scene!r} (scenes: {', '.join(SCENES)})")
    known = {f.name for f in fields(Realism)}
    for key in realism:
        if key not in known:
            raise ConfigError(f"unknown realism option {key!r} (options: {', '.join(known)})")
    width, height = size
    if width < 16 or height < 16:
        raise ConfigError(f"image size {width}x{height} is too small (at least 16x16)")
    if fps <= 0 or not np.isfinite(fps):
        raise ConfigError(f"fps must be positive, got {fps!r}")
    if background_frames < 0:
        raise ConfigError(f"background_frames must be >= 0, got {background_frames!r}")
    try:
        options = Realism(**realism)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    default = build_scene(scene)
    frames = default.frames if frames is None else frames
    if frames < 1:
        raise ConfigError(f"frames must be >= 1, got {frames!r}")
    cameras = default.cameras if cameras is None else cameras
    if cameras < 1:
        raise ConfigError(f"cameras must be >= 1, got {cameras!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    the_scene = build_scene(scene, duration=frames / fps)
    rng = np.random.default_rng(seed)
    true_rig = camera_ring(
        cameras,
        size=(width, height),
        center=the_scene.center,
        radius=the_scene.radius,
        distortion_k1=options.distortion_k1,
    )
    published = true_rig
    if options.calib_rotation_deg > 0 or options.calib_translation_m > 0:
        published = perturb_rig(
            true_rig,
            rotation_deg=options.calib_rotation_deg,
            translation_m=options.calib_translation_m,
            rng=np.random.default_rng([seed, 1]),
        )
    # Jitter may stamp a first image up to a quarter period early: the calibration, written
    # first, must not come after it.
    start_ns = frame_stamp_ns(0, fps) - (round(1e9 / fps / 4) if options.jitter_ms > 0 else 0)
    # Half a period before the first object frame: jitter moves a camera's image by at most a
    # quarter period, so every background image is before it and every object image after it
    # (at the nominal stamp itself, some cameras' object frames would be learned as background).
    background_until = (
        frame_stamp_ns(background_frames, fps) - round(1e9 / fps / 2) if background_frames else 0
    )
    total = frames + background_frames
    path = Path(out)
    with BagWriter(path, overwrite=overwrite) as bag:
        bag.add_topic("rig_calibration", "vgd_msgs/msg/RigCalibration", QOS_LATCHED)
        for cam in true_rig.cameras:
            bag.add_topic(f"{cam.name}/image_raw", "sensor_msgs/msg/Image", QOS_SENSOR)
            bag.add_topic(f"{cam.name}/camera_info", "sensor_msgs/msg/CameraInfo", QOS_SENSOR)
        bag.add_topic("ground_truth", "vgd_msgs/msg/GroundTruth", QOS_RELIABLE)
        bag.write(
            "rig_calibration",
            start_ns,
            rig_to_msg(
                published,
                stamp_ns=start_ns,
                image_kind=RigCalibration.IMAGE_KIND_FRAMES,
                background_until_ns=background_until,
            ),
        )
        by_name = {cam.name: cam for cam in published.cameras}
        for frame in capture(
            the_scene,
            true_rig,
            frames=frames,
            background_frames=background_frames,
            fps=fps,
            realism=options,
            rng=rng,
        ):
            for shot in frame.images:
                frame_id = f"{shot.camera}_optical"
                bag.write(
                    f"{shot.camera}/image_raw",
                    shot.stamp_ns,
                    array_to_image(
                        shot.image, encoding="bgr8", stamp_ns=shot.stamp_ns, frame_id=frame_id
                    ),
                )
                bag.write(
                    f"{shot.camera}/camera_info",
                    shot.stamp_ns,
                    camera_info(by_name[shot.camera], stamp_ns=shot.stamp_ns),
                )
            bag.write("ground_truth", frame.stamp_ns, ground_truth_to_msg(frame.ground_truth))
            if progress is not None:
                progress(frame.index + 1, total)
    return path
