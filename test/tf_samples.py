"""TF samples for the tests: a rig's camera optical frames placed in the world by /tf_static."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TransformStamped
from scipy.spatial.transform import Rotation
from tf2_msgs.msg import TFMessage

from vgd_ros.conversions.camera import camera_info
from vgd_ros.core.rotations import matrix_to_quaternion


def transform(parent: str, child: str, R: np.ndarray, t: np.ndarray) -> TransformStamped:
    tf = TransformStamped()
    tf.header.frame_id, tf.child_frame_id = parent, child
    tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = (
        float(v) for v in t
    )
    q = tf.transform.rotation
    q.x, q.y, q.z, q.w = (float(v) for v in matrix_to_quaternion(R))
    return tf


def rig_tree(rig) -> tuple[dict, list[TFMessage]]:
    """A rig base frame in the world, each camera's optical frame under it (as a URDF gives)."""
    R_base = Rotation.from_euler("zyx", [30, 5, -3], degrees=True).as_matrix()
    t_base = np.array([1.5, -0.4, 0.2])
    base = TFMessage(transforms=[transform("world", "rig_base", R_base, t_base)])
    cameras = TFMessage()
    infos = {}
    for cam in rig.cameras:
        R_world_cam, c = cam.R.T, cam.center
        # Pose of the optical frame in rig_base: T_base⁻¹ T_world_cam.
        R = R_base.T @ R_world_cam
        t = R_base.T @ (c - t_base)
        cameras.transforms.append(transform("rig_base", f"{cam.name}_optical", R, t))
        infos[cam.name] = camera_info(cam, stamp_ns=0)
    return infos, [base, cameras]
