"""vgd calibration publish: a calibration file as the latched rig_calibration of live cameras."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from vgd_ros.cli import calibration as command
from vgd_ros.conversions.camera import rig_from_msg

# Two cameras of a dome file: camera 0 is the world, lengths in millimetres.
DOME = """2
0
500 0 320
0 500 240
0 0 1
-0.1 0.01
1 0 0 0
0 1 0 0
0 0 1 0
1
500 0 320
0 500 240
0 0 1
0 0
0 0 1 -1000
0 1 0 0
-1 0 0 1000
"""


def _args(path: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(["publish", str(path), *extra])


def test_the_message_is_the_file_in_metres_z_up(tmp_path: Path) -> None:
    path = tmp_path / "dome.txt"
    path.write_text(DOME)
    args = _args(path, "--size", "640x480", "--scale", "0.001", "--up-axis=-y")
    msg, notes = command.calibration_message(args, stamp_ns=5)
    rig, kind, _ = rig_from_msg(msg)
    assert rig.names == ("cam00", "cam01")
    assert kind == msg.IMAGE_KIND_FRAMES
    assert (rig.cameras[0].width, rig.cameras[0].height) == (640, 480)
    np.testing.assert_allclose(rig.cameras[0].D[:2], [-0.1, 0.01])
    # Camera 1 stands 1 m (1000 mm) from camera 0 along its optical axis, looking back along x.
    np.testing.assert_allclose(rig.cameras[1].center, [1.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(rig.cameras[0].center, [0.0, 0.0, 0.0], atol=1e-9)
    assert "world: lengths x 0.001 (to metres), the file's -y axis turned to +z" in notes


def test_a_file_without_image_sizes_asks_for_size(tmp_path: Path, capsys) -> None:
    from vgd_ros.cli.main import main

    path = tmp_path / "dome.txt"
    path.write_text(DOME)
    # `--up-axis -y` as a user types it (argparse alone would take -y for an option).
    assert main(["calibration", "publish", str(path), "--up-axis", "-y"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("camera 'cam00' has no image size: give --size WIDTHxHEIGHT")
    assert "\n" not in err


@pytest.mark.ros
def test_a_late_subscriber_gets_the_latched_calibration(ros_context, spin_until, tmp_path):
    import rclpy
    from vgd_msgs.msg import RigCalibration

    from vgd_ros.nodes.common import LATCHED_QOS

    path = tmp_path / "dome.txt"
    path.write_text(DOME)
    msg, _ = command.calibration_message(_args(path, "--size", "640x480"), stamp_ns=7)
    publisher = command.calibration_publisher(msg, context=ros_context)
    listener = rclpy.create_node("listener", context=ros_context)
    received: list[RigCalibration] = []
    try:
        # Created after the publication: only a latched (transient local) topic reaches it.
        listener.create_subscription(
            RigCalibration, "rig_calibration", received.append, LATCHED_QOS
        )
        assert spin_until([publisher, listener], lambda: bool(received), timeout_s=10.0)
        assert received[0] == msg
    finally:
        listener.destroy_node()
        publisher.destroy_node()
