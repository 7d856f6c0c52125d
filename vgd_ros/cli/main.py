"""Entry point of the ``vgd`` command.

Each subcommand lives in its own module of this package exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Errors that vgd_ros raises on purpose end the
command with one clear line on stderr and exit code 2 — never a traceback.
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
ROS_COMMANDS = ("calibration", "graph", "play", "record")
ROS_ARGS_HELP = (
    "Arguments after --ros-args go to ROS, as with ros2 run: -r FROM:=TO remaps a topic, "
    "-r __ns:=/NS moves every topic into a namespace, -p NAME:=VALUE overrides a parameter "
    "(graph), --log-level LEVEL."
)

#: Subcommand name → module under vgd_ros.cli, in the order ``--help`` lists them.
COMMANDS: dict[str, str] = {
    "synth": "synth",
    "import": "import_",
    "bounds": "bounds",
    "info": "info",
    "run": "run",
    "eval": "eval",
    "render": "render",
    "demo": "demo",
    "graph": "graph",
    "play": "play",
    "record": "record",
    "calibration": "calibration",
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vgd",
        description=(
            "Volume Geometric Decomposition of synchronized multi-camera captures: images → "
            "voxel occupancy → ellipsoids and joints → a Loose-Limbed model refined over time."
        ),
    )
    parser.add_argument("--version", action="version", version=f"vgd_ros {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"vgd_ros.cli.{module_name}")
        epilog = ROS_ARGS_HELP if name in ROS_COMMANDS else None
        command = sub.add_parser(name, help=module.HELP, description=module.HELP, epilog=epilog)
        module.add_arguments(command)
        command.set_defaults(handler=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Everything from --ros-args on is rcl's, not ours (argparse would refuse `-r a:=b`).
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    argv[:split] = _join_dash_values(argv[:split])
    try:
        parser = build_parser()  # imports every command's module: rclpy, numba, OpenCV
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
