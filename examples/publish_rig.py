#!/usr/bin/env python3
"""Publish your own rig's calibration as the latched ``rig_calibration`` the graph waits for.

The calibration is read as ``vgd import`` reads it (see :mod:`vgd_ros.io.calibration_files`): a
``calibration.txt`` list (a P matrix, or K, R, t, per camera) or a folder of OpenCV / ROS camera
YAML files, one per camera. Each camera's name is the prefix of its topics
(``<name>/image_raw``), so it must match your camera drivers' namespaces::

    .venv/bin/python examples/publish_rig.py my_rig/calibration.txt --size 1280x720
    .venv/bin/python examples/publish_rig.py my_rig/calibration/ --ros-args -r __ns:=/lab

``--size`` gives the image size of the cameras whose file does not; ``--silhouettes`` says that
the cameras publish silhouettes (mono8, 255 = foreground) instead of frames. The message is
published once, latched (reliable, transient local), and the script keeps running so that nodes
started later still receive it; stop it with Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from vgd_msgs.msg import RigCalibration

from vgd_ros.conversions.camera import rig_from_msg, rig_to_msg
from vgd_ros.core.types import CameraModel, Rig
from vgd_ros.errors import DatasetError, VgdError
from vgd_ros.io.calibration_files import read_calibration
from vgd_ros.nodes.common import LATCHED_QOS


def calibration_message(
    calibration: Path,
    *,
    size: tuple[int, int] | None = None,
    silhouettes: bool = False,
    frame_id: str = "world",
    stamp_ns: int = 0,
) -> RigCalibration:
    """The ``rig_calibration`` message of a calibration file or folder.

    Raises:
        DatasetError: an unreadable calibration file, or a camera without an image size.
        CalibrationError: a matrix that is not a camera.
    """
    cameras = []
    for name, cam in sorted(read_calibration(calibration).cameras.items()):
        width, height = cam.size or size or (0, 0)
        if width <= 0 or height <= 0:
            raise DatasetError(
                f"camera {name!r} ({cam.source}) has no image size: pass --size WxH"
            )
        cameras.append(
            CameraModel(name, width, height, cam.K, cam.D, cam.distortion_model, cam.R, cam.t)
        )
    kind = (
        RigCalibration.IMAGE_KIND_SILHOUETTES if silhouettes else RigCalibration.IMAGE_KIND_FRAMES
    )
    msg = rig_to_msg(Rig(frame_id, tuple(cameras)), stamp_ns=stamp_ns, image_kind=kind)
    rig_from_msg(msg)  # the nodes' own check of the message, here rather than in their logs
    return msg


class RigPublisher(Node):
    """Publishes one calibration message, latched."""

    def __init__(self, msg: RigCalibration, *, context: Context | None = None) -> None:
        super().__init__("rig_publisher", context=context)
        self.publisher = self.create_publisher(RigCalibration, "rig_calibration", LATCHED_QOS)
        self.publisher.publish(msg)


def _size(text: str) -> tuple[int, int]:
    width, _, height = text.partition("x")
    try:
        return int(width), int(height)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} is not WIDTHxHEIGHT") from None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    ros_args = remove_ros_args(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("calibration", type=Path, help="calibration.txt or a folder of YAML files")
    parser.add_argument("--size", type=_size, help="image size WxH of cameras without one")
    parser.add_argument("--silhouettes", action="store_true", help="cameras send silhouettes")
    parser.add_argument("--frame-id", default="world", help="the world frame (nodes' frame_id)")
    args = parser.parse_args(ros_args[1:])
    try:
        msg = calibration_message(
            args.calibration,
            size=args.size,
            silhouettes=args.silhouettes,
            frame_id=args.frame_id,
            stamp_ns=time.time_ns(),
        )
    except VgdError as err:
        print(f"publish_rig: {err}", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    node = RigPublisher(msg)
    print(f"publishing rig_calibration: {', '.join(msg.camera_names)} (Ctrl-C to stop)")
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
