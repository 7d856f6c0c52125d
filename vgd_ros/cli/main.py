"""Entry point of the ``vgd`` command.

Each subcommand lives in its own module of this package exposing ``add_arguments(parser)`` and
``run(args) -> int``; its help line is in :data:`COMMANDS`. Errors that vgd_ros raises on
purpose end the command with one clear line on stderr and exit code 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from vgd_ros import __version__
from vgd_ros.errors import VgdError

#: Subcommands that start ROS: they take ``--ros-args ...`` (remaps, a namespace, parameters,
#: log levels) at the end of their command line, as ``ros2 run`` does.
ROS_COMMANDS = ("calibration", "graph", "play", "record", "top")
ROS_ARGS_HELP = (
    "Arguments after --ros-args go to ROS, as with ros2 run: -r FROM:=TO remaps a topic, "
    "-r __ns:=/NS moves every topic into a namespace, -p NAME:=VALUE overrides a parameter "
    "(graph), --log-level LEVEL."
)

#: Subcommand name → (module under vgd_ros.cli, one-line help), in the order ``--help`` lists
#: them. The help lives here so that ``vgd --help`` imports no command's module (rclpy, numba
#: and OpenCV take seconds to load); only the command that runs is imported.
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("synth", "render a synthetic scene (cameras, images, ground truth) into a bag"),
    "import": (
        "import_",
        "import a folder of calibrated multi-view images (frames or silhouettes) into a bag",
    ),
    "bounds": (
        "bounds",
        "find the grid bounds of a bag's subject (coarse hull) and write a params file for "
        "vgd run",
    ),
    "info": (
        "info",
        "summarize a bag: duration, topics with types, counts and QoS, the rig calibration",
    ),
    "run": ("run", "run the whole pipeline over a bag, as fast as possible, into an output bag"),
    "eval": (
        "eval",
        "quality metrics of a run (or of a bag, run first) against the synthetic ground truth",
    ),
    "render": (
        "render",
        "draw ellipsoids and joints over the camera images, 3D views of the decomposition and "
        "the Loose-Limbed model, and a contact sheet",
    ),
    "demo": (
        "demo",
        "synthesize the default capture (once), run the pipeline, evaluate, draw pictures",
    ),
    "graph": ("graph", "start the node graph (all nodes in one process, or each in its own)"),
    "play": (
        "play",
        "publish a bag live with its recorded QoS and timing (raw CDR), optionally /clock",
    ),
    "record": (
        "record",
        "record live topics into a rosbag2 MCAP bag (raw CDR, the publishers' QoS)",
    ),
    "calibration": (
        "calibration",
        "publish the latched rig_calibration of live cameras: from a calibration file, or from "
        "their camera_info and /tf_static",
    ),
    "top": ("top", "show the running graph's /diagnostics live: rates, losses, ms per stage"),
}


#: Options whose values start with a dash (``--up-axis -y``), which argparse takes for an option.
DASH_VALUE_OPTIONS = ("--up-axis",)


def _join_dash_values(argv: list[str]) -> list[str]:
    out: list[str] = []
    for arg in argv:
        if out and out[-1] in DASH_VALUE_OPTIONS and arg.startswith("-") and len(arg) == 2:
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``vgd`` parser; only ``command``'s module is imported and its arguments added (the
    other subcommands are listed with their help line)."""
    parser = argparse.ArgumentParser(
        prog="vgd",
        description=(
            "Volume Geometric Decomposition of synchronized multi-camera captures: images → "
            "voxel occupancy → ellipsoids and joints → a Loose-Limbed model refined over time."
        ),
    )
    parser.add_argument("--version", action="version", version=f"vgd_ros {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_line) in COMMANDS.items():
        epilog = ROS_ARGS_HELP if name in ROS_COMMANDS else None
        parser_of = sub.add_parser(name, help=help_line, description=help_line, epilog=epilog)
        if name == command:
            module = importlib.import_module(f"vgd_ros.cli.{module_name}")
            module.add_arguments(parser_of)
            parser_of.set_defaults(handler=module.run)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv``: its first word that is not an option (vgd's own options,
    --help and --version, take no value)."""
    return next((word for word in argv if not word.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Everything from --ros-args on is rcl's, not ours (argparse would refuse `-r a:=b`).
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    argv[:split] = _join_dash_values(argv[:split])
    try:
        parser = build_parser(_command_of(argv[:split]))  # imports that command's module
    except KeyboardInterrupt:
        print("vgd: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv[:split])
    args.ros_args = argv[split:]
    if args.ros_args and args.command not in ROS_COMMANDS:
        parser.error(
            f"--ros-args is for the commands that start ROS ({', '.join(ROS_COMMANDS)}), "
            f"not {args.command}"
        )
    try:
        code = int(args.handler(args) or 0)
        sys.stdout.flush()  # a reader that went away shows up here, not at interpreter exit
        return code
    except BrokenPipeError:
        # `vgd run ... | head`: the reader of our output closed it. Stop quietly, and point
        # stdout at /dev/null so the interpreter's last flush does not complain either.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE: what a process killed by the broken pipe would return
    except VgdError as err:
        print(f"vgd {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vgd {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
