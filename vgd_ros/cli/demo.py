"""``vgd demo``: the main job on the bundled default data, start to finish.

The default data is a synthetic capture (the ``dancer`` scene, 8 cameras, 640×480, 36 frames),
generated deterministically on first use into ``data/`` and reused afterwards.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vgd_ros.cli.render import render
from vgd_ros.cli.synth import text_progress
from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.evaluation import evaluate
from vgd_ros.io.synth_bag import write_scene_bag
from vgd_ros.runner import run_bag

HELP = "synthesize the default capture (once), run the pipeline, evaluate, draw pictures"

DEMO_SCENE = "dancer"
DEMO_FRAMES = 36


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("results/demo"), help="results folder")
    parser.add_argument("--data", type=Path, default=Path("data/demo_dancer"), help="input bag")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="params file")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if not (args.data / "metadata.yaml").is_file():
        print(f"[1/4] synthesizing the default capture into {args.data}", file=sys.stderr)
        partial = args.data.with_name(args.data.name + ".partial")
        write_scene_bag(
            DEMO_SCENE, partial, frames=DEMO_FRAMES, overwrite=True,
            progress=text_progress("vgd synth"),
        )  # fmt: skip
        partial.rename(args.data)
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
    print(f"[4/4] vgd render → {args.out / 'pictures'}", file=sys.stderr)
    pictures = render(output, args.data, args.out / "pictures", overwrite=True)
    print(
        f"\nDone. {summary.frames} frames at {summary.frames_per_second:.1f} frames/s.\n"
        f"  output bag (open in Foxglove): {output}\n"
        f"  metrics:                       {args.out / 'eval.json'} "
        f"(coverage {result.summary['coverage']:.3f}, ARI {result.summary['ari']:.3f})\n"
        f"  pictures:                      {args.out / 'pictures'} (overview: {pictures[-1]})"
    )
    return 0
