"""``vgd demo``: the main job on the bundled default data, start to finish.

The default data is a synthetic capture (the ``dancer`` scene, 8 cameras, 640×480, 36 frames),
generated deterministically on first use into ``data/`` and reused afterwards.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from vgd_ros.cli.eval import write_ellipsoid_report
from vgd_ros.cli.render import render
from vgd_ros.cli.synth import text_progress
from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.evaluation import evaluate
from vgd_ros.io.synth_bag import write_scene_bag
from vgd_ros.runner import run_bag

DEMO_SCENE = "dancer"
DEMO_FRAMES = 36


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("results/demo"), help="results folder")
    parser.add_argument("--data", type=Path, default=Path("data/demo_dancer"), help="input bag")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="params file")


def synthesize_capture(data: Path, **options: Any) -> Path:
    """The default capture written as the bag ``data``, which must not hold a complete bag.

    The bag is written into a hidden folder beside ``data`` and moved into place once complete,
    so an interrupted synthesis never leaves a folder that reads as the capture; it is written
    under ``data``'s own name there, as the bag writer names its ``.mcap`` file after the
    folder. ``options``: keywords of :func:`~vgd_ros.io.synth_bag.write_scene_bag` (``frames``
    defaults to :data:`DEMO_FRAMES`).
    """
    staging = data.parent / f".{data.name}.partial"
    shutil.rmtree(staging, ignore_errors=True)
    options.setdefault("frames", DEMO_FRAMES)
    bag = write_scene_bag(DEMO_SCENE, staging / data.name, **options)
    bag.rename(data)
    staging.rmdir()
    return data


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if not (args.data / "metadata.yaml").is_file():
        print(f"[1/4] synthesizing the default capture into {args.data}", file=sys.stderr)
        synthesize_capture(args.data, progress=text_progress("vgd synth"))
    else:
        print(f"[1/4] reusing the default capture {args.data}", file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    output = args.out / "run"
    print(f"[2/4] vgd run → {output}", file=sys.stderr)
    summary = run_bag(args.data, output, config, overwrite=True)
    print(f"[3/4] vgd eval → {args.out / 'eval.json'}", file=sys.stderr)
    result = evaluate(output, config, every=6)
    summary_json = {
        **result.summary,
        "run": {"frames": summary.frames, "frames_per_second": summary.frames_per_second},
    }
    (args.out / "eval.json").write_text(json.dumps(summary_json, indent=2) + "\n")
    write_ellipsoid_report(args.out / "ellipsoids.json", result.ellipsoid_reports)
    print(f"[4/4] vgd render → {args.out / 'pictures'}", file=sys.stderr)
    pictures = render(output, args.data, args.out / "pictures", overwrite=True)
    print(
        f"\nDone. {summary.frames} frames at {summary.frames_per_second:.1f} frames/s.\n"
        f"  output bag (open in Foxglove): {output}\n"
        f"  metrics:                       {args.out / 'eval.json'} "
        f"(coverage {result.summary['coverage']:.3f}, ARI {result.summary['ari']:.3f}, "
        f"bridging ellipsoids {result.summary['bridging_per_frame']:.1f} a frame; "
        f"per ellipsoid: {args.out / 'ellipsoids.json'})\n"
        f"  pictures:                      {args.out / 'pictures'} (overview: {pictures[-1]})"
    )
    return 0
