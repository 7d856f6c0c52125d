"""TF conversions: a rig placed by /tf_static round-trips; part poses become part_<id> frames."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tf2_msgs.msg import TFMessage
from tf_samples import rig_tree, transform

from vgd_ros.conversions.camera import rig_from_msg
from vgd_ros.conversions.tf import (
    frame_pose,
    parts_to_tf,
    rig_from_camera_infos,
    static_transforms,
)
from vgd_ros.core.rotations import quaternion_to_matrix
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.errors import CalibrationError


def test_camera_infos_and_tf_static_give_the_rig() -> None:
    rig = camera_ring(4, size=(64, 48), center=np.array([0.0, 0.0, 1.0]), radius=0.8)
    infos, messages = rig_tree(rig)
    msg = rig_from_camera_infos(infos, static_transforms(messages), world="world", stamp_ns=3)
    assembled, kind, _ = rig_from_msg(msg)
    assert assembled.frame_id == "world"
    assert assembled.names == rig.names
    assert kind == msg.IMAGE_KIND_FRAMES
    for a, b in zip(rig.cameras, assembled.cameras):
        np.testing.assert_allclose(b.K, a.K)
        np.testing.assert_allclose(b.R, a.R, atol=1e-9)
        np.testing.assert_allclose(b.t, a.t, atol=1e-9)
        assert b.frame_id == f"{a.name}_optical"


def test_a_camera_frame_without_a_path_to_the_world_is_named() -> None:
    rig = camera_ring(3, size=(64, 48), center=np.array([0.0, 0.0, 1.0]), radius=0.8)
    infos, messages = rig_tree(rig)
    with pytest.raises(
        CalibrationError,
        match=r"camera 'cam00': no transform to 'world' from frame 'rig_base' \(reached from "
        r"'cam00_optical'\) on /tf_static",
    ):
        rig_from_camera_infos(infos, static_transforms(messages[1:]), world="world", stamp_ns=0)


def test_a_later_static_transform_replaces_an_earlier_one() -> None:
    first = TFMessage(transforms=[transform("world", "a", np.eye(3), np.array([1.0, 0, 0]))])
    second = TFMessage(transforms=[transform("world", "a", np.eye(3), np.array([2.0, 0, 0]))])
    pose = frame_pose(static_transforms([first, second]), "world", "a")
    assert pose.position.x == 2.0


def test_parts_become_part_frames() -> None:
    R = Rotation.from_rotvec([0.2, -0.1, 0.4]).as_matrix()
    parts = [
        SimpleNamespace(id=3, position=np.array([0.1, 0.2, 0.9]), rotation=R),
        SimpleNamespace(id=7, position=np.zeros(3), rotation=np.eye(3)),
    ]
    msg = parts_to_tf(parts, frame_id="world", stamp_ns=2_000_000_001)
    assert [tf.child_frame_id for tf in msg.transforms] == ["part_3", "part_7"]
    tf = msg.transforms[0]
    assert tf.header.frame_id == "world"
    assert (tf.header.stamp.sec, tf.header.stamp.nanosec) == (2, 1)
    q = tf.transform.rotation
    np.testing.assert_allclose(quaternion_to_matrix(np.array([q.x, q.y, q.z, q.w])), R, atol=1e-12)
    assert tf.transform.translation.z == 0.9
