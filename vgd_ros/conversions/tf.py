"""TF: camera poses from ``/tf_static`` into a rig calibration, part poses out on ``/tf``.

A ``geometry_msgs/TransformStamped`` with ``header.frame_id`` P and ``child_frame_id`` C is the
pose of frame C in frame P: a point x in C is ``R x + t`` in P (REP 105, as tf2 reads it).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from geometry_msgs.msg import Pose, TransformStamped
from sensor_msgs.msg import CameraInfo
from tf2_msgs.msg import TFMessage
from vgd_msgs.msg import RigCalibration

from vgd_ros.conversions.camera import camera_info_to_model, ns_to_time, rig_to_msg
from vgd_ros.core.rotations import matrix_to_quaternion, quaternion_to_matrix
from vgd_ros.core.types import Rig
from vgd_ros.errors import CalibrationError

__all__ = [
    "frame_pose",
    "part_frame_id",
    "parts_to_tf",
    "rig_from_camera_infos",
    "static_transforms",
]


def part_frame_id(part_id: int) -> str:
    """The TF frame of a model part: ``part_<id>``."""
    return f"part_{int(part_id)}"


def parts_to_tf(parts: Sequence, *, frame_id: str, stamp_ns: int) -> TFMessage:
    """One transform per confirmed part of ``ModelState.parts``: ``frame_id`` → ``part_<id>``,
    the part's body frame (origin ``position``, axes the columns of ``rotation``). A tentative
    part gets no frame until it is confirmed (TF cannot say that a frame is tentative)."""
    msg = TFMessage()
    confirmed = [part for part in parts if not getattr(part, "tentative", False)]
    # One conversion for the whole stack: scipy's per-call overhead was most of the cost.
    quaternions = matrix_to_quaternion(np.reshape([p.rotation for p in confirmed], (-1, 3, 3)))
    stamp = ns_to_time(stamp_ns)
    for part, quaternion in zip(confirmed, quaternions.tolist()):
        tf = TransformStamped()
        tf.header.stamp = stamp
        tf.header.frame_id = frame_id
        tf.child_frame_id = part_frame_id(part.id)
        x, y, z = (float(v) for v in part.position)
        tf.transform.translation.x, tf.transform.translation.y = x, y
        tf.transform.translation.z = z
        r = tf.transform.rotation
        r.x, r.y, r.z, r.w = quaternion
        msg.transforms.append(tf)
    return msg


def static_transforms(messages: Iterable[TFMessage]) -> dict[str, TransformStamped]:
    """Child frame → its latest transform, over ``/tf_static`` messages in arrival order (each
    latched publisher sends its own message; a later one for the same child replaces it)."""
    tree: dict[str, TransformStamped] = {}
    for msg in messages:
        for tf in msg.transforms:
            tree[tf.child_frame_id.lstrip("/")] = tf
    return tree


def frame_pose(tree: Mapping[str, TransformStamped], world: str, frame: str) -> Pose:
    """The pose of ``frame`` in ``world`` by chaining the tree's transforms up from ``frame``.

    Raises:
        CalibrationError: no chain of transforms leads from ``frame`` to ``world`` (naming the
            frame where it stops), a loop, or a transform with a non-unit quaternion.
    """
    R, t = np.eye(3), np.zeros(3)
    current = frame.lstrip("/")
    world = world.lstrip("/")
    for _ in range(len(tree) + 1):
        if current == world:
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in t)
            qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(R))
            o = pose.orientation
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
            return pose
        tf = tree.get(current)
        if tf is None:
            path = "" if current == frame.lstrip("/") else f" (reached from {frame!r})"
            raise CalibrationError(
                f"no transform to {world!r} from frame {current!r}{path} on /tf_static"
            )
        q = tf.transform.rotation
        quat = np.array([q.x, q.y, q.z, q.w])
        if not np.all(np.isfinite(quat)) or abs(np.linalg.norm(quat) - 1) > 1e-3:
            raise CalibrationError(
                f"/tf_static {tf.header.frame_id!r} -> {current!r}: rotation {quat.tolist()} "
                "is not a unit quaternion"
            )
        v = tf.transform.translation
        R_step = quaternion_to_matrix(quat)
        # Pose of the frame in the parent: x_parent = R_step x + t_step; compose upwards.
        R, t = R_step @ R, R_step @ t + np.array([v.x, v.y, v.z])
        current = tf.header.frame_id.lstrip("/")
    raise CalibrationError(f"/tf_static has a loop above frame {frame!r}")


def rig_from_camera_infos(
    infos: Mapping[str, CameraInfo],
    tree: Mapping[str, TransformStamped],
    *,
    world: str,
    stamp_ns: int,
    image_kind: int = RigCalibration.IMAGE_KIND_FRAMES,
) -> RigCalibration:
    """The rig calibration of cameras whose intrinsics come from their ``camera_info`` and whose
    optical frames (``camera_info.header.frame_id``) are placed in ``world`` by ``/tf_static``.

    Raises:
        CalibrationError: a camera_info without frame_id or not calibrated, or an optical frame
            that the transforms do not place in the world — naming the camera.
    """
    cameras = []
    for name, info in infos.items():
        if not info.header.frame_id:
            raise CalibrationError(
                f"camera {name!r}: camera_info.header.frame_id is empty (it names the optical "
                "frame that /tf_static places in the world)"
            )
        try:
            pose = frame_pose(tree, world, info.header.frame_id)
        except CalibrationError as err:
            raise CalibrationError(f"camera {name!r}: {err}") from None
        cameras.append(camera_info_to_model(info, pose, name))
    return rig_to_msg(Rig(world, tuple(cameras)), stamp_ns=stamp_ns, image_kind=image_kind)
