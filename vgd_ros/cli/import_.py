"""``vgd import DIR --out BAG``: a folder of calibrated multi-view images → a bag."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "import a folder of calibrated multi-view images (frames or silhouettes) into a bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "directory",
        type=Path,
        help="dataset folder: <camera>/<frame>.png|jpg|pbm, calibration.txt or "
        "calibration/<camera>.yaml, optional <camera>/background/",
    )
    parser.add_argument("--out", type=Path, required=True, help="bag folder to write")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    parser.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="calibration list file or YAML folder (default: in DIR)",
    )
    parser.add_argument(
        "--silhouettes",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the images are silhouettes / frames (default: detect binary masks)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from vgd_ros.cli.synth import text_progress
    from vgd_ros.io.importer import import_dataset

    path = import_dataset(
        args.directory,
        args.out,
        fps=args.fps,
        silhouettes=args.silhouettes,
        calibration=args.calibration,
        overwrite=args.overwrite,
        progress=None if args.quiet else text_progress("import"),
    )
    print(f"wrote {path}")
    return 0
