"""The rig calibration assembler: camera_info + /tf_static in, latched rig_calibration out."""

from __future__ import annotations

import numpy as np
import pytest
from tf_samples import rig_tree

from vgd_ros.conversions.camera import rig_from_msg
from vgd_ros.core.synthetic.rig import camera_ring

pytestmark = pytest.mark.ros


def test_live_cameras_get_their_rig_calibration(ros_context, spin_until) -> None:
    import rclpy
    from sensor_msgs.msg import CameraInfo
    from tf2_msgs.msg import TFMessage
    from vgd_msgs.msg import RigCalibration

    from vgd_ros.nodes.common import LATCHED_QOS, SENSOR_QOS
    from vgd_ros.nodes.rig_calibration import TF_STATIC_QOS, RigCalibrationAssembler

    rig = camera_ring(3, size=(64, 48), center=np.array([0.0, 0.0, 1.0]), radius=0.8)
    infos, tf_messages = rig_tree(rig)
    drivers = rclpy.create_node("drivers", context=ros_context)
    assembler = RigCalibrationAssembler(rig.names, context=ros_context)
    received: list[RigCalibration] = []
    try:
        # Two static broadcasters, as a robot_state_publisher and a calibration tool would be.
        for msg in tf_messages:
            drivers.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS).publish(msg)
        info_pubs = {
            n: drivers.create_publisher(CameraInfo, f"{n}/camera_info", SENSOR_QOS)
            for n in rig.names
        }
        drivers.create_subscription(
            RigCalibration, "rig_calibration", received.append, LATCHED_QOS
        )

        def drive() -> bool:
            for name, pub in info_pubs.items():
                pub.publish(infos[name])
            return bool(received)

        assert spin_until([drivers, assembler], drive, timeout_s=15.0)
        assembled, _, _ = rig_from_msg(received[0])
        for a, b in zip(rig.cameras, assembled.cameras):
            np.testing.assert_allclose(b.R, a.R, atol=1e-9)
            np.testing.assert_allclose(b.t, a.t, atol=1e-9)
        # The same camera_infos again change nothing: one publication.
        spin_until([drivers, assembler], lambda: drive() and False, timeout_s=0.5)
        assert len(received) == 1
    finally:
        assembler.destroy_node()
        drivers.destroy_node()
