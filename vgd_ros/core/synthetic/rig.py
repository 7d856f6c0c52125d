"""A calibrated ring of cameras around the capture volume, and perturbed calibrations.

Cameras ``cam00``, ``cam01``, ... stand on a circle around the scene centre, alternately at
1.6 m and 2.4 m height, each looking at the centre of the capture volume. Camera frames are
optical frames (REP 103: z forward, x right, y down); the world is z-up.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from vgd_ros.core.types import CameraModel, Rig

__all__ = ["camera_name", "camera_ring", "look_at", "perturb_rig"]


def camera_name(index: int) -> str:
    """Name of the ``index``-th camera: ``cam00``, ``cam01``, ..."""
    return f"cam{index:02d}"


def look_at(center: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(3, 3) world → optical-frame rotation of a camera at ``center`` looking at ``target``
    with the image's y axis pointing down (world z up)."""
    z = np.asarray(target, dtype=float) - np.asarray(center, dtype=float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def camera_ring(
    n: int,
    *,
    size: tuple[int, int],
    center: np.ndarray,
    radius: float,
    distortion_k1: float = 0.0,
    frame_id: str = "world",
) -> Rig:
    """``n`` cameras in a ring seeing the whole sphere (``center``, ``radius``, metres).

    Args:
        n: number of cameras (>= 1).
        size: image (width, height), pixels.
        center: (3,) centre of the capture volume, world frame, metres.
        radius: radius of the capture volume, metres; the focal length is chosen so that this
            sphere fills ~90 % of the shorter image side.
        distortion_k1: plumb_bob radial coefficient k1 of every camera (0: no distortion; k2 is
            set to ``-k1 / 4`` so the lens stays monotonic over the image).

    Returns:
        The true rig, cameras in name order.
    """
    if n < 1:
        raise ValueError(f"number of cameras must be >= 1, got {n!r}")
    width, height = size
    distance = max(3.5, 2.4 * radius)
    center = np.asarray(center, dtype=float)
    half_angle = math.asin(min(radius / distance, 0.95))
    f = 0.9 * (min(width, height) / 2.0) / math.tan(half_angle)
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    if distortion_k1:
        D = np.array([distortion_k1, -distortion_k1 / 4.0, 0.0, 0.0, 0.0])
        model = "plumb_bob"
    else:
        D, model = np.zeros(0), ""
    cameras = []
    for i in range(n):
        azimuth = 2 * math.pi * i / n
        position = np.array(
            [
                center[0] + distance * math.cos(azimuth),
                center[1] + distance * math.sin(azimuth),
                2.0 + (0.4 if i % 2 else -0.4),
            ]
        )
        R = look_at(position, center)
        cameras.append(
            CameraModel(camera_name(i), width, height, K.copy(), D.copy(), model, R, -R @ position)
        )
    return Rig(frame_id, tuple(cameras))


def perturb_rig(
    rig: Rig, *, rotation_deg: float, translation_m: float, rng: np.random.Generator
) -> Rig:
    """A calibration error: each camera's orientation turned by a random rotation whose angle
    is normal with σ = ``rotation_deg`` degrees, and its position moved by normal noise of σ =
    ``translation_m`` metres per axis. Intrinsics are unchanged."""
    cameras = []
    for cam in rig.cameras:
        delta = Rotation.from_rotvec(rng.normal(0.0, math.radians(rotation_deg), 3)).as_matrix()
        R = delta @ cam.R
        position = cam.center + rng.normal(0.0, translation_m, 3)
        cameras.append(
            CameraModel(
                cam.name,
                cam.width,
                cam.height,
                cam.K,
                cam.D,
                cam.distortion_model,
                R,
                -R @ position,
            )
        )
    return Rig(rig.frame_id, tuple(cameras))
