"""Per-scene quality and time of VGD against k-means and a Gaussian mixture (docs/quality.md).

Run: ``python bench/bench_scene_table.py [--frames N] [--every K] [--config FILE] [--work DIR]
[--reuse-bags] [--scenes NAME ...] [--captures clean hard]``.
For every synthetic scene (dancer, protocol, standing, child_ball, dog_man, balls) it renders
the capture (its default cameras, 640×480, seed 0; ``--frames`` frames with the objects in
view), and for every scene with a person also the hard capture of ``vgd synth --hard``
(320×240, 10 frames/s, one background frame, noise and a strongly textured room) over the same
seconds (a third of the frames, every third of ``--every``: with the default 6 the same
instants are evaluated, so the two rows differ by the capture only), runs the
whole pipeline on it with the given config (``vgd run``: fusion, decomposition, model) and
evaluates every ``--every``-th frame against the ground truth (``vgd eval``), the baselines
with as many clusters as VGD found, on the same occupied voxels. It prints the parameters and a
Markdown table: ARI, coverage, ellipsoids per frame against the true parts, ellipsoids per frame
bridging two unjoined true parts (and those bridging two on different branches of the tree).
With ``--reuse-bags``, a scene bag already in ``--work`` is used as it is instead of being
rendered again (rendering is most of the time; a decomposition retune does not change it).
Everything is deterministic except the times; these are CPU-bound single calls on this
machine, measured in the same run for the three methods.

The adjusted Rand index is computed on the occupied voxels that lie inside a true part (the
visual hull's surplus voxels have no true label); coverage is over all occupied voxels.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from vgd_ros.config import DEFAULT_CONFIG, load_config  # noqa: E402
from vgd_ros.core.synthetic import build_scene  # noqa: E402
from vgd_ros.core.synthetic.scenes import SCENES  # noqa: E402
from vgd_ros.evaluation import evaluate  # noqa: E402
from vgd_ros.io.synth_bag import HARD_CAPTURE, write_scene_bag  # noqa: E402
from vgd_ros.runner import run_bag  # noqa: E402

ORDER = ("dancer", "protocol", "standing", "child_ball", "dog_man", "balls")
#: Scenes with a person, measured on the hard capture too.
HUMAN = ("dancer", "protocol", "standing", "child_ball", "dog_man")
CAPTURES = ("clean", "hard")
#: Frame rate of the clean captures (vgd synth's default).
CLEAN_FPS = 30.0


def scene_row(
    name: str, capture: str, work: Path, frames: int, every: int, config, reuse_bag: bool
) -> str:
    """One Markdown table row: render (unless ``reuse_bag`` and the bag exists), run and
    evaluate scene ``name`` of ``capture`` ("clean" or "hard") in ``work``."""
    label = name if capture == "clean" else f"{name}-hard"
    options = HARD_CAPTURE if capture == "hard" else {}
    if capture == "hard":
        # The same seconds of motion at the hard capture's frame rate.
        ratio = HARD_CAPTURE["fps"] / CLEAN_FPS
        frames, every = max(1, round(frames * ratio)), max(1, round(every * ratio))
    bag = work / label
    if not (reuse_bag and bag.exists()):
        write_scene_bag(name, bag, frames=frames, overwrite=True, **options)
    run_bag(bag, work / f"{label}.run", config, overwrite=True, progress=False)
    s = evaluate(work / f"{label}.run", config, every=every).summary
    scene = build_scene(name)
    km, gm = s["baselines"]["kmeans"], s["baselines"]["gmm"]
    size = HARD_CAPTURE["size"] if capture == "hard" else (640, 480)
    cells = [
        name,
        f"{capture} {size[0]}×{size[1]}",
        scene.cameras,
        len(scene.part_names()),
        s["frames"],
        f"**{_fmt(s['ari'], '.2f')}**",
        _fmt(s["coverage"], ".2f"),
        _fmt(s["ellipsoids"], ".1f"),
        _fmt(s["count_ratio"], ".2f"),
        _fmt(s["bridging_per_frame"], ".2f"),
        _fmt(s["bridging_branches_per_frame"], ".2f"),
        _fmt(s["joint_recall"], ".2f"),  # none for scenes without joints (balls)
        _fmt(s["ms_per_frame"], ".0f"),
        _fmt(km["ari"], ".2f"),
        _fmt(km["ms_per_frame"], ".0f"),
        _fmt(gm["ari"], ".2f"),
        _fmt(gm["ms_per_frame"], ".0f"),
    ]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _fmt(value: float | None, spec: str) -> str:
    return "–" if value is None else format(value, spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=36, help="frames per scene (>= 30)")
    parser.add_argument("--every", type=int, default=6, help="evaluate every K-th frame")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="params file")
    parser.add_argument("--work", type=Path, help="keep bags and runs here (default: a temp dir)")
    parser.add_argument(
        "--reuse-bags",
        action="store_true",
        help="use the bags already in --work (rendered with the same --frames)",
    )
    parser.add_argument("--scenes", nargs="+", default=ORDER, choices=SCENES, help="scenes")
    parser.add_argument(
        "--captures",
        nargs="+",
        default=CAPTURES,
        choices=CAPTURES,
        help="clean (640×480, the synth defaults) and/or hard (vgd synth --hard; scenes with a "
        "person only)",
    )
    args = parser.parse_args()
    config = load_config(args.config)
    decomposition = dataclasses.asdict(config.decomposition.decomposition)
    geometry = config.fusion.geometry()
    print(
        f"Parameters: decomposition {decomposition}; grid {'×'.join(map(str, geometry.shape))} "
        f"of {100 * geometry.resolution:.2f} cm voxels; occupancy threshold "
        f"{config.fusion.fusion.threshold}; {args.frames} frames per scene, every "
        f"{args.every}th evaluated.\n"
    )
    print(
        "| scene | capture | cameras | true parts | frames | VGD ARI | coverage | ellipsoids "
        "| count / parts | bridging | across branches | joint recall | VGD ms | k-means ARI "
        "| k-means ms | GMM ARI | GMM ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for capture in args.captures:
            for name in args.scenes:
                if capture == "hard" and name not in HUMAN:
                    continue
                row = scene_row(
                    name, capture, work, args.frames, args.every, config, args.reuse_bags
                )
                print(row, flush=True)


if __name__ == "__main__":
    main()
