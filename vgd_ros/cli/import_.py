"""``vgd import DIR --out BAG``: a folder of calibrated multi-view images → a bag."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vgd_ros.io.calibration_files import UP_AXES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "directory",
        type=Path,
        help="dataset folder: <camera>/<frame>.png|jpg|pbm or images named in a projection "
        "list, with calibration.txt, calibration/<camera>.yaml or one .txt (docs/import.md)",
    )
    parser.add_argument("--out", type=Path, required=True, help="bag folder to write")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    parser.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="calibration list, dome file or YAML folder (default: found in DIR)",
    )
    parser.add_argument(
        "--silhouettes",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the images are silhouettes / frames (default: detect masks)",
    )
    add_world_arguments(parser)
    parser.add_argument(
        "--no-check-cameras", dest="check_cameras", action="store_false",
        help="do not judge the cameras by the others' hull",
    )  # fmt: skip
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def add_world_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that put a calibration file's world in metres and z up, and leave cameras
    out: shared by ``vgd import`` and ``vgd calibration publish``."""
    parser.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="metres per length unit of the calibration: 0.1 for decimetres, 0.001 for mm",
    )
    world = parser.add_mutually_exclusive_group()
    world.add_argument(
        "--up-axis", choices=UP_AXES, default=None,
        help="the calibration world's axis that points up; turned to +z (REP 103)",
    )  # fmt: skip
    world.add_argument(
        "--world-transform", type=float, nargs=12, default=None, metavar="V",
        help="X' = R X + t applied after --scale: R row-major (9), t in metres (3)",
    )  # fmt: skip
    parser.add_argument(
        "--exclude-camera", action="append", default=[], metavar="NAME",
        help="leave this camera out (repeatable)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from vgd_ros.cli.synth import text_progress
    from vgd_ros.io.importer import import_dataset

    result = import_dataset(
        args.directory,
        args.out,
        fps=args.fps,
        silhouettes=args.silhouettes,
        calibration=args.calibration,
        scale=args.scale,
        up_axis=args.up_axis,
        world_transform=args.world_transform,
        exclude_cameras=args.exclude_camera,
        check_cameras=args.check_cameras,
        overwrite=args.overwrite,
        progress=None if args.quiet else text_progress("import"),
    )
    for note in result.notes:
        print(f"vgd import: {note}", file=sys.stderr)
    print(f"wrote {result.path}")
    if result.outside_default_grid:
        where = ""
        if result.subject_box is not None:
            lo, hi = (", ".join(f"{v:.2f}" for v in corner) for corner in result.subject_box)
            where = f" (subject within [{lo}] .. [{hi}] m)"
        print(
            f"the subject lies outside the default grid{where}: vgd bounds {result.path} "
            f"--voxel 0.03 finds its bounds (writes {result.path}-bounds.yaml for vgd run "
            "--config)"
        )
    return 0
