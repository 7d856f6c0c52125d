"""``vgd calibration publish FILE`` / ``assemble``: the latched rig_calibration of live cameras.

The drivers publish ``<cam>/image_raw``; camera_ingest and occupancy_fusion wait for the rig
calibration (reliable, transient local, depth 1, as tf_static). ``publish`` sends it from any
calibration file ``vgd import`` reads, until Ctrl-C or ``--duration``; ``assemble`` builds it from
the drivers' ``<cam>/camera_info`` and the extrinsics on ``/tf_static``, and keeps it current.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from vgd_ros.cli.import_ import add_world_arguments
from vgd_ros.errors import ConfigError


def _size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"(\d+)x(\d+)", text)
    if not match or not int(match[1]) or not int(match[2]):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, got {text!r}")
    return int(match[1]), int(match[2])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    publish_help = "publish FILE latched on rig_calibration until Ctrl-C"
    publish = sub.add_parser("publish", help=publish_help, description=publish_help)
    publish.add_argument(
        "file", type=Path, help="calibration list, dome file, camera YAML or folder of them"
    )
    publish.add_argument(
        "--size", type=_size, default=None, metavar="WxH",
        help="image size of the cameras whose file gives none (e.g. 1024x768)",
    )  # fmt: skip
    add_world_arguments(publish)
    publish.add_argument(
        "--silhouettes", action="store_true",
        help="the cameras publish silhouettes, not frames (image_kind)",
    )  # fmt: skip
    publish.add_argument(
        "--duration", type=float, default=None, metavar="S",
        help="stop after S seconds (default: until Ctrl-C)",
    )  # fmt: skip

    assemble_help = "build rig_calibration from <cam>/camera_info and /tf_static, until Ctrl-C"
    assemble = sub.add_parser("assemble", help=assemble_help, description=assemble_help)
    assemble.add_argument(
        "--cameras", nargs="+", required=True, metavar="NAME",
        help="the cameras: their topics are NAME/camera_info (and NAME/image_raw)",
    )  # fmt: skip
    assemble.add_argument(
        "--world", default="world", help="world frame of the camera poses (default world)"
    )
    assemble.add_argument(
        "--silhouettes", action="store_true",
        help="the cameras publish silhouettes, not frames (image_kind)",
    )  # fmt: skip


def calibration_message(args: argparse.Namespace, stamp_ns: int):
    """The RigCalibration of the command's file and options, and the notes on its world."""
    from vgd_msgs.msg import RigCalibration

    from vgd_ros.conversions.camera import rig_to_msg
    from vgd_ros.io.calibration_files import read_calibration, rig_of, to_world

    cal = read_calibration(args.file)
    unknown = [n for n in args.exclude_camera if n not in cal.cameras]
    if unknown:
        raise ConfigError(f"--exclude-camera {unknown[0]}: no such camera in {str(args.file)!r}")
    cameras = {n: c for n, c in cal.cameras.items() if n not in args.exclude_camera}
    cameras, notes = to_world(
        cameras, scale=args.scale, up_axis=args.up_axis, world_transform=args.world_transform
    )
    kind = (
        RigCalibration.IMAGE_KIND_SILHOUETTES if args.silhouettes
        else RigCalibration.IMAGE_KIND_FRAMES
    )  # fmt: skip
    msg = rig_to_msg(rig_of(cameras, size=args.size), stamp_ns=stamp_ns, image_kind=kind)
    return msg, [*cal.notes, *notes]


def calibration_publisher(msg, *, context=None):
    """A node ``vgd_calibration`` that has published ``msg`` latched on ``rig_calibration``."""
    import rclpy
    from vgd_msgs.msg import RigCalibration

    from vgd_ros.nodes.common import LATCHED_QOS

    node = rclpy.create_node("vgd_calibration", context=context, start_parameter_services=False)
    node.create_publisher(RigCalibration, "rig_calibration", LATCHED_QOS).publish(msg)
    return node


def run(args: argparse.Namespace) -> int:
    if args.action == "assemble":
        return _assemble(args)
    return _publish(args)


def _assemble(args: argparse.Namespace) -> int:
    from vgd_msgs.msg import RigCalibration

    from vgd_ros.nodes.common import run_nodes
    from vgd_ros.nodes.rig_calibration import RigCalibrationAssembler

    kind = (
        RigCalibration.IMAGE_KIND_SILHOUETTES if args.silhouettes
        else RigCalibration.IMAGE_KIND_FRAMES
    )  # fmt: skip
    return run_nodes(
        lambda context: [
            RigCalibrationAssembler(
                args.cameras, world=args.world, image_kind=kind, context=context
            )
        ],
        ["vgd", *args.ros_args],
    )


def _publish(args: argparse.Namespace) -> int:
    import time

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from vgd_ros.nodes.common import stop_on_signals

    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration must be > 0 seconds, got {args.duration!r}")
    msg, notes = calibration_message(args, time.time_ns())
    for note in notes:
        print(f"vgd calibration: {note}", file=sys.stderr)
    stop = stop_on_signals()
    rclpy.init(args=args.ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = calibration_publisher(msg)
    try:
        topic = node.resolve_topic_name("rig_calibration")
        print(
            f"publishing {len(msg.camera_names)} cameras on {topic} (latched): "
            f"{', '.join(msg.camera_names[:6])}{', ...' if len(msg.camera_names) > 6 else ''}"
        )
        sys.stdout.flush()
        # Latched: the middleware answers late subscribers; nothing to spin for.
        stop.wait(args.duration)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
