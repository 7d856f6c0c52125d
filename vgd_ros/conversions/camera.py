"""Stamps, images, camera calibrations and silhouettes: rclpy messages ↔ core types."""

from __future__ import annotations

import array
import re

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose
from sensor_msgs.msg import CameraInfo, Image
from vgd_msgs.msg import MultiViewSilhouettes, RigCalibration

from vgd_ros.core.rotations import matrix_to_quaternion, quaternion_to_matrix
from vgd_ros.core.types import CameraModel, Rig, Silhouettes
from vgd_ros.errors import CalibrationError, MessageError

__all__ = [
    "IMAGE_ENCODINGS",
    "MAX_COORDINATE_M",
    "array_to_image",
    "camera_info_to_model",
    "check_camera_name",
    "check_coordinates",
    "check_distortion",
    "image_to_array",
    "ns_to_time",
    "rig_from_msg",
    "rig_to_msg",
    "silhouette_images",
    "silhouettes_from_msg",
    "silhouettes_to_msg",
    "time_to_ns",
]

#: Image encodings vgd_ros reads: name → (channels, numpy dtype).
IMAGE_ENCODINGS: dict[str, tuple[int, np.dtype]] = {
    "bgr8": (3, np.dtype(np.uint8)),
    "rgb8": (3, np.dtype(np.uint8)),
    "mono8": (1, np.dtype(np.uint8)),
    "32FC1": (1, np.dtype(np.float32)),
}

#: A camera's images come on the relative topic ``<name>/image_raw``: its name is one or more
#: ROS name tokens (a letter or underscore, then letters, digits, underscores) joined by single
#: slashes, the rule rclpy applies to a topic name, without its substitutions (``~``, ``{}``).
_CAMERA_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def check_camera_name(name: str) -> None:
    """Refuse a camera name that cannot prefix a topic name (rclpy would raise on subscribing).

    Raises:
        CalibrationError: naming the camera, e.g. ``"cam 01"`` (a space) or ``"1cam"`` (a
            leading digit).
    """
    if not _CAMERA_NAME.fullmatch(name):
        raise CalibrationError(
            f"camera {name!r}: camera_names entry is not a valid ROS topic name (letters, "
            "digits and underscores, not starting with a digit, '/' between parts): its images "
            f"would come on {name + '/image_raw'!r}"
        )


#: Largest coordinate or length a message of the pipeline may carry, metres (a thousand
#: kilometres): beyond it squares and norms overflow float64 in the fits (1e300 m did) and
#: float32 clouds lose every digit of a voxel.
MAX_COORDINATE_M = 1e6


def check_coordinates(field: str, values: np.ndarray) -> None:
    """Refuse a position or vector that is not finite or beyond :data:`MAX_COORDINATE_M`.

    Raises:
        MessageError: naming ``field`` and quoting its values.
    """
    if not np.all(np.abs(values) <= MAX_COORDINATE_M):  # NaN fails too
        raise MessageError(
            f"{field} {np.asarray(values).tolist()} is not finite or beyond {MAX_COORDINATE_M:g} m"
        )


def time_to_ns(stamp: Time) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` of a non-negative nanosecond count."""
    if ns < 0:
        raise MessageError(f"stamp must be >= 0 ns, got {ns!r}")
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def image_to_array(msg: Image, *, field: str = "image") -> np.ndarray:
    """Pixels of an image message as an (H, W) or (H, W, 3) array (a view, not a copy).

    Raises:
        MessageError: unsupported encoding, or data length that does not match height × step.
    """
    if msg.encoding not in IMAGE_ENCODINGS:
        supported = ", ".join(IMAGE_ENCODINGS)
        raise MessageError(
            f"{field}.encoding {msg.encoding!r} is not supported (supported: {supported})"
        )
    channels, dtype = IMAGE_ENCODINGS[msg.encoding]
    row = msg.width * channels * dtype.itemsize
    if msg.step < row:
        raise MessageError(f"{field}.step {msg.step} < width × pixel size {row}")
    if len(msg.data) != msg.height * msg.step:
        raise MessageError(
            f"{field}.data has {len(msg.data)} bytes, expected height × step = "
            f"{msg.height} × {msg.step} = {msg.height * msg.step}"
        )
    raw = np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)[:, :row]
    pixels = raw.view(dtype).reshape(msg.height, msg.width, channels)
    if dtype.byteorder == ">" or (msg.is_bigendian and dtype.itemsize > 1):
        pixels = pixels.byteswap()
    return pixels[:, :, 0] if channels == 1 else pixels


def array_to_image(pixels: np.ndarray, *, encoding: str, stamp_ns: int, frame_id: str) -> Image:
    """An image message of an (H, W) or (H, W, 3) array in ``encoding``."""
    if encoding not in IMAGE_ENCODINGS:
        raise MessageError(f"encoding {encoding!r} is not supported")
    channels, dtype = IMAGE_ENCODINGS[encoding]
    pixels = np.ascontiguousarray(pixels, dtype=dtype)
    if pixels.ndim != (2 if channels == 1 else 3) or (channels == 3 and pixels.shape[2] != 3):
        raise MessageError(f"array of shape {pixels.shape} does not fit encoding {encoding!r}")
    msg = Image()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = msg.width * channels * dtype.itemsize
    # One copy into the field's own array (assigning bytes copies twice).
    data = array.array("B")
    data.frombytes(pixels.reshape(-1).view(np.uint8))
    msg.data = data
    return msg


def camera_info_to_model(info: CameraInfo, pose: Pose, name: str) -> CameraModel:
    """A camera model from its CameraInfo and the pose of its optical frame in the world.

    The model's ``frame_id`` is the CameraInfo's ``header.frame_id``: the optical frame.

    Raises:
        CalibrationError: zero, NaN or infinite intrinsics, a principal point outside the
            image, a zero image size, an ``r`` that is neither a rotation nor unset, a
            non-finite ``p``, or a pose with a non-unit quaternion.
    """
    K = np.array(info.k, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1:
        raise CalibrationError(
            f"camera {name!r}: k {K.ravel().tolist()} is not a calibrated camera"
        )
    if info.width == 0 or info.height == 0:
        raise CalibrationError(f"camera {name!r}: image size {info.width}x{info.height}")
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx <= info.width and 0 <= cy <= info.height):
        # A lens shifted off its sensor is possible in principle, a typing error far likelier.
        raise CalibrationError(
            f"camera {name!r}: k's principal point ({cx:g}, {cy:g}) lies outside the "
            f"{info.width}x{info.height} image"
        )
    _check_rectification(name, info)
    # The images are taken as the full, unbinned sensor that K describes.
    if info.binning_x > 1 or info.binning_y > 1:
        raise CalibrationError(
            f"camera {name!r}: binning {info.binning_x}x{info.binning_y} is not supported "
            "(give the binned image's own K and size, binning 0)"
        )
    roi = info.roi
    if roi.width or roi.height:
        full = (roi.x_offset, roi.y_offset, roi.width, roi.height) == (
            0, 0, info.width, info.height
        )  # fmt: skip
        if not full:
            raise CalibrationError(
                f"camera {name!r}: roi {roi.width}x{roi.height}+{roi.x_offset}+{roi.y_offset} "
                "is not supported (give the cropped image's own K and size)"
            )
    D = np.array(info.d, dtype=float)
    if not np.all(np.isfinite(D)):
        raise CalibrationError(f"camera {name!r}: d {D.tolist()} is not finite")
    model = info.distortion_model
    if model == "plumb_bob" and 5 < len(D) <= 8:
        # Bags imported before the lens models were checked label 6-8 OpenCV coefficients
        # plumb_bob; they were always projected as the rational model they are.
        model = "rational_polynomial"
    check_distortion(name, model, D)
    q = pose.orientation
    quat = np.array([q.x, q.y, q.z, q.w])
    position = np.array([pose.position.x, pose.position.y, pose.position.z])
    # Bounded before the norm: a component of 1e300 would overflow it.
    if not np.all(np.abs(quat) <= 1 + 1e-3) or abs(np.linalg.norm(quat) - 1) > 1e-3:
        raise CalibrationError(
            f"camera {name!r}: orientation {quat.tolist()} is not a unit quaternion"
        )
    if not np.all(np.isfinite(position)):
        raise CalibrationError(f"camera {name!r}: position {position.tolist()} is not finite")
    R_world_from_cam = quaternion_to_matrix(quat)
    R = R_world_from_cam.T
    return CameraModel(
        name=name,
        width=int(info.width),
        height=int(info.height),
        K=K,
        D=D,
        distortion_model=model if D.size else "",
        R=R,
        t=-R @ position,
        frame_id=info.header.frame_id,
    )


# The lens models the projection implements, and how many coefficients each has (k1, k2, p1, p2,
# k3[, k4, k5, k6]); fewer are the leading ones, the rest zero.
_DISTORTION_COEFFICIENTS = {"plumb_bob": 5, "rational_polynomial": 8}


def _check_rectification(name: str, info: CameraInfo) -> None:
    """``r`` and ``p`` describe the rectified image, which vgd_ros does not use (it projects
    with ``k`` and ``d``). All zeros (unset, as many drivers leave them) is taken; anything
    else must be what it claims: ``r`` a rotation, ``p`` finite."""
    R = np.array(info.r, dtype=float).reshape(3, 3)
    P = np.array(info.p, dtype=float)
    if np.any(R) and not (
        np.all(np.isfinite(R))
        and np.allclose(R @ R.T, np.eye(3), atol=1e-6)
        and np.linalg.det(R) > 0
    ):
        raise CalibrationError(
            f"camera {name!r}: r {R.ravel().tolist()} is not a rotation (identity for a "
            "monocular camera, all zeros if unknown)"
        )
    if not np.all(np.isfinite(P)):
        raise CalibrationError(f"camera {name!r}: p {P.tolist()} is not finite")


def check_distortion(name: str, model: str, D: np.ndarray) -> None:
    """Refuse (CalibrationError) a lens model the projection does not implement (an equidistant
    or fisheye lens projected with the plumb_bob formula lands tens of pixels off), or
    coefficients it has not. A lens without distortion is a pinhole whatever its model's name."""
    if not np.any(D):
        return
    if not model:
        if np.any(D):
            raise CalibrationError(
                f"camera {name!r}: distortion_model is empty but d {D.tolist()} is not zero "
                f"(use one of {sorted(_DISTORTION_COEFFICIENTS)})"
            )
        return
    known = _DISTORTION_COEFFICIENTS.get(model)
    if known is None:
        raise CalibrationError(
            f"camera {name!r}: distortion_model {model!r} is not supported "
            f"(supported: {sorted(_DISTORTION_COEFFICIENTS)}, or empty for none)"
        )
    if np.any(D[known:]):
        raise CalibrationError(
            f"camera {name!r}: distortion_model {model!r} has {known} coefficients, d has "
            f"{len(D)}: {D.tolist()}"
        )


def rig_from_msg(msg: RigCalibration) -> tuple[Rig, int, int]:
    """The rig of a calibration message, with its ``image_kind`` and ``background_until`` (ns).

    Raises:
        CalibrationError: no camera, array lengths that differ, duplicate names, a name that
            is not a valid topic name or an invalid camera.
    """
    n = len(msg.camera_names)
    if n == 0:
        raise CalibrationError("rig calibration lists no camera (camera_names is empty)")
    if len(msg.camera_infos) != n or len(msg.camera_poses) != n:
        raise CalibrationError(
            f"rig calibration lists {n} camera_names, {len(msg.camera_infos)} camera_infos and "
            f"{len(msg.camera_poses)} camera_poses"
        )
    if len(set(msg.camera_names)) != n:
        raise CalibrationError(f"rig calibration repeats a camera name: {list(msg.camera_names)}")
    for name in msg.camera_names:
        check_camera_name(name)
    cameras = tuple(
        camera_info_to_model(info, pose, name)
        for name, info, pose in zip(msg.camera_names, msg.camera_infos, msg.camera_poses)
    )
    rig = Rig(frame_id=msg.header.frame_id, cameras=cameras)
    return rig, int(msg.image_kind), time_to_ns(msg.background_until)


def rig_to_msg(
    rig: Rig,
    *,
    stamp_ns: int,
    image_kind: int = RigCalibration.IMAGE_KIND_FRAMES,
    background_until_ns: int = 0,
) -> RigCalibration:
    """The calibration message of a rig (optical frames: each camera's ``optical_frame_id``)."""
    msg = RigCalibration()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = rig.frame_id
    msg.camera_names = list(rig.names)
    msg.camera_infos = [camera_info(cam, stamp_ns=stamp_ns) for cam in rig.cameras]
    msg.camera_poses = [camera_pose(cam) for cam in rig.cameras]
    msg.image_kind = int(image_kind)
    msg.background_until = ns_to_time(background_until_ns)
    return msg


def camera_info(cam: CameraModel, *, stamp_ns: int) -> CameraInfo:
    """The CameraInfo of a camera model (``p`` = [K | 0], as for a monocular camera)."""
    info = CameraInfo()
    info.header.stamp = ns_to_time(stamp_ns)
    info.header.frame_id = cam.optical_frame_id
    info.width, info.height = int(cam.width), int(cam.height)
    info.distortion_model = cam.distortion_model or "plumb_bob"
    info.d = [float(v) for v in cam.D] if len(cam.D) else [0.0] * 5
    info.k = [float(v) for v in cam.K.ravel()]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.p = [float(v) for v in np.hstack([cam.K, np.zeros((3, 1))]).ravel()]
    return info


def camera_pose(cam: CameraModel) -> Pose:
    """Pose of a camera's optical frame in the world frame."""
    pose = Pose()
    c = cam.center
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in c)
    qx, qy, qz, qw = matrix_to_quaternion(cam.R.T)
    pose.orientation.x, pose.orientation.y = float(qx), float(qy)
    pose.orientation.z, pose.orientation.w = float(qz), float(qw)
    return pose


def silhouettes_to_msg(silhouettes: Silhouettes, *, frame_id: str) -> MultiViewSilhouettes:
    """A silhouette set as mono8 images (see :func:`silhouette_images`).

    The header carries the set stamp and ``frame_id`` (the world frame); each image carries its
    camera's source stamp and optical frame id, which ``silhouettes`` must therefore know.

    Raises:
        MessageError: ``silhouettes`` without source stamps or optical frame ids.
    """
    images = silhouette_images(silhouettes)
    msg = MultiViewSilhouettes()
    msg.header.stamp = ns_to_time(silhouettes.stamp_ns)
    msg.header.frame_id = frame_id
    msg.camera_names = list(silhouettes.names)
    msg.source_stamps = [ns_to_time(s) for s in silhouettes.source_stamps_ns]
    msg.silhouettes = [
        array_to_image(image, encoding="mono8", stamp_ns=stamp, frame_id=optical)
        for image, stamp, optical in zip(
            images, silhouettes.source_stamps_ns, silhouettes.frame_ids
        )
    ]
    return msg


def silhouette_images(silhouettes: Silhouettes) -> list[np.ndarray]:
    """The mono8 images of a set: uint8 images as they are (levels, P × 255, as the ingest stage
    gives them), float ones as P × 255, rounded.

    Raises:
        MessageError: ``silhouettes`` without source stamps or optical frame ids, which each
            camera's image carries.
    """
    for name in ("source_stamps_ns", "frame_ids"):
        if not getattr(silhouettes, name):
            raise MessageError(
                f"silhouettes.{name} is empty: each camera's image needs its own value"
            )
    return [
        p if p.dtype == np.uint8 else np.rint(np.clip(p, 0.0, 1.0) * 255.0).astype(np.uint8)
        for p in silhouettes.probabilities
    ]


def silhouettes_from_msg(msg: MultiViewSilhouettes, *, levels: bool = False) -> Silhouettes:
    """Foreground probabilities (float32 in [0, 1]) of a silhouette message.

    Args:
        msg: the message.
        levels: keep mono8 images as their uint8 levels (P × 255) instead of dividing them by
            255: :class:`~vgd_ros.core.fusion.occupancy.OccupancyFusion` reads both to the same
            grid (bit for bit), the levels without a float32 round trip (about 0.2 ms per 640×480
            image). 32FC1 images are float32 either way.
    """
    if len(msg.silhouettes) != len(msg.camera_names):
        raise MessageError(
            f"silhouettes has {len(msg.silhouettes)} images for {len(msg.camera_names)} cameras"
        )
    # Empty source_stamps: a producer that does not know them (the fusion does not need them).
    if msg.source_stamps and len(msg.source_stamps) != len(msg.camera_names):
        raise MessageError(
            f"source_stamps has {len(msg.source_stamps)} stamps for "
            f"{len(msg.camera_names)} cameras"
        )
    probabilities = []
    for name, image in zip(msg.camera_names, msg.silhouettes):
        pixels = image_to_array(image, field=f"silhouettes[{name!r}]")
        if image.encoding == "mono8" and levels:
            probabilities.append(pixels)
        elif image.encoding == "mono8":
            probabilities.append(pixels.astype(np.float32) / np.float32(255.0))
        elif image.encoding == "32FC1":
            probabilities.append(np.clip(pixels, 0.0, 1.0).astype(np.float32))
        else:
            raise MessageError(
                f"silhouettes[{name!r}].encoding {image.encoding!r}: expected mono8 or 32FC1"
            )
    return Silhouettes(
        stamp_ns=time_to_ns(msg.header.stamp),
        names=tuple(msg.camera_names),
        probabilities=tuple(probabilities),
        source_stamps_ns=tuple(time_to_ns(t) for t in msg.source_stamps),
        frame_ids=tuple(image.header.frame_id for image in msg.silhouettes),
    )
