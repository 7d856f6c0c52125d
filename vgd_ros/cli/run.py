"""``vgd run BAG --out OUT``: the offline runner (same stages and config as the nodes, no DDS)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.errors import ConfigError
from vgd_ros.io.bag import COMPRESSIONS
from vgd_ros.runner import run_bag


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="input bag (images, camera infos, rig calibration)")
    parser.add_argument("--out", type=Path, required=True, help="output bag folder to create")
    parser.add_argument(
        "--config", type=Path, default=DEFAULT_CONFIG,
        help="params file in the nodes' `node: ros__parameters:` form (default: config/vgd.yaml)",
    )  # fmt: skip
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output")
    parser.add_argument(
        "--silhouettes", action="store_true", help="also write the silhouettes (large)"
    )
    parser.add_argument(
        "--max-frames", type=int, default=None, help="stop after N frames (default: every frame)"
    )
    parser.add_argument(
        "--compression", choices=list(COMPRESSIONS), default="zstd",
        help="of the output bag's chunks (default zstd: 12x smaller, ~3 ms a frame)",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.max_frames is not None and args.max_frames < 1:
        raise ConfigError(f"--max-frames must be >= 1, got {args.max_frames}")
    config = load_config(args.config)
    # A service manager's SIGTERM, a closed terminal's SIGHUP or Ctrl-C stop the run: the frame
    # in hand is finished and the output bag closed, summary and metadata written. The handler
    # only asks the run to stop after the image in hand: an exception raised by a handler while
    # a compiled kernel returns comes out as a SystemError of numba's dispatcher, not as
    # KeyboardInterrupt. A second signal interrupts at once.
    received: list[int] = []

    def interrupt(signum: int, frame: object) -> None:
        received.append(signum)
        if len(received) > 1:
            raise KeyboardInterrupt

    signals = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
    previous = {s: signal.signal(s, interrupt) for s in signals}
    try:
        summary = run_bag(
            args.bag,
            args.out,
            config,
            overwrite=args.overwrite,
            write_silhouettes=args.silhouettes,
            progress=not args.quiet,
            max_frames=args.max_frames,
            compression=args.compression,
            stop=lambda: bool(received),
        )
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    per_frame = {
        stage: round(1000 * s / max(summary.frames, 1), 2) for stage, s in summary.stage_s.items()
    }
    report = {
        "output": str(args.out),
        "frames": summary.frames,
        "empty_frames": summary.empty_frames,
        "images": summary.images,
        "wall_s": round(summary.wall_s, 3),
        "frames_per_second": round(summary.frames_per_second, 2),
        "ms_per_frame": per_frame,
        # The counters a live graph publishes on /diagnostics, for the same input.
        "counters": {
            "sets": summary.sync.sets_emitted,
            "partial_sets": summary.sync.partial_sets,
            "thin_sets": summary.thin_sets,
            "dropped_images": {n: s.dropped for n, s in sorted(summary.sync.streams.items())},
            "left_out": {n: s.left_out for n, s in sorted(summary.sync.streams.items())},
            "no_background": dict(sorted(summary.without_background.items())),
        },
        "interrupted": summary.interrupted,
    }
    if summary.images and not summary.frames and not summary.interrupted:
        learn = config.ingest.ingest.background.learn_frames
        print(
            f"vgd run: warning: {summary.images} images read but no frame came out: without "
            f"background images the first {learn} frames of each camera only teach the "
            "background (ingest.background.learn_frames); is the capture that long?",
            file=sys.stderr,
        )
    if summary.without_background:
        print(
            f"vgd run: warning: cameras {sorted(summary.without_background)} have no background "
            "image (none before the rig's background_until, from which the other cameras "
            "learned theirs: dropped?): their images were left out of the sets",
            file=sys.stderr,
        )
    if summary.thin_sets:
        print(
            f"vgd run: warning: {summary.thin_sets} of {summary.sync.sets_emitted} sets lacked "
            "so many cameras that the fusion could fill no voxel (it needs "
            f"{summary.carve_cameras} at fusion.threshold {config.fusion.fusion.threshold:g}): "
            f"left out; an ingest.min_cameras of {summary.carve_cameras} forms no such set",
            file=sys.stderr,
        )
    if summary.frames and summary.too_few_cameras:
        print(f"vgd run: warning: {summary.too_few_cameras}", file=sys.stderr)
    elif summary.frames and summary.empty_frames == summary.frames:
        print(
            f"vgd run: warning: no ellipsoid in any of the {summary.frames} frames: the occupancy "
            "grid is empty: do the grid bounds miss the objects (`vgd bounds "
            f"{args.bag} --voxel {config.fusion.resolution:g}` finds them), or do too few "
            "cameras see the volume for fusion.threshold?",
            file=sys.stderr,
        )
    print(json.dumps(report, indent=2))
    if not summary.interrupted:
        return 0
    return 128 + (received[0] if received else signal.SIGINT)
