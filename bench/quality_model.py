"""Quality of the Loose-Limbed model over the moving synthetic scenes (docs/quality.md).

Run: ``python bench/quality_model.py [--data DIR] [--config FILE]``. For each scene (dancer,
protocol, dog_man, balls) it synthesizes the capture with the default settings and seed
(or reuses ``DIR/<scene>`` when ``--data`` names a folder that holds it), runs the pipeline
(``vgd run``), and evaluates every frame (``vgd eval --every 1``, no clustering baselines).
Printed per scene, as a Markdown table:

* identity switches of the true parts over the sequence: of the model part holding most of each
  true part's ellipsoids (weighted by their voxels), and of the one holding most of its voxels
  in the model's own labels (``part_voxels``, what a tracker follows);
* ARI of the model's voxel labels (``part_voxels``) and of the per-frame decomposition, both
  averaged over every frame; and both against the articulated truth (the true parts joined
  across every joint that moves less than 5°: what no motion can tell apart);
* at the last frame: parts, published connections, edge precision / recall against the true
  kinematic tree, joint-centre error (voxels, joints matched within 4 voxels), the
  tree-edit distance to the true skeleton, and to its articulated tree (the true parts joined
  across every joint that moves less than 5° over the sequence; number of rigid bodies in
  brackets). Each distance comes with its floor in brackets: the least any model could score
  whose every part, in each frame it is seen, is one of the decomposition's ellipsoids (a true
  part, or body, that was the majority of no ellipsoid so far is missing, with its edges);
* the articulated distance averaged over the frames from 2 s on (over the second half of a
  shorter sequence; the column says from when), and how many frames changed the published
  tree. The structure metrics count the confirmed parts (a tracker's view).

Everything is deterministic: the same code and config give the same table.
"""

from __future__ import annotations

import argparse
import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from vgd_ros.config import DEFAULT_CONFIG, load_config  # noqa: E402
from vgd_ros.evaluation import evaluate  # noqa: E402
from vgd_ros.io.synth_bag import write_scene_bag  # noqa: E402
from vgd_ros.runner import run_bag  # noqa: E402

# Frames with the objects in view: the demo's 36 for the dancer, the scenes' defaults otherwise
# (protocol: 150, one time slot per movement of the MovB protocol).
SCENE_FRAMES = {"dancer": 36, "protocol": 150, "dog_man": 36, "balls": 30}


def _number(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def scene_row(scene: str, data: Path | None, work: Path, config_path: Path) -> str:
    """One Markdown table row of the model metrics of ``scene``."""
    config = load_config(config_path)
    bag = data / scene if data is not None else None
    if bag is None or not (bag / "metadata.yaml").is_file():
        bag = work / scene
        write_scene_bag(scene, bag, frames=SCENE_FRAMES[scene], overwrite=True)
    run_bag(bag, work / f"{scene}_run", config, overwrite=True, progress=False)
    start = time.perf_counter()
    summary = evaluate(work / f"{scene}_run", config, baselines=False, every=1).summary
    elapsed = time.perf_counter() - start
    model = summary["model"]
    cells = [
        scene,
        str(summary["frames"]),
        str(model["identity_switches"]),
        str(model["identity_switches_voxels"]),
        _number(model["ari_refined"], 3),
        _number(model["ari_per_frame"], 3),
        f"{_number(model['ari_refined_articulated'], 3)} "
        f"({_number(model['ari_per_frame_articulated'], 3)})",
        str(model["parts"]),
        str(model["connections"]),
        _number(model["edge_precision"], 2),
        _number(model["edge_recall"], 2),
        _number(model["joint_centre_error_voxels"], 2),
        f"{model['tree_edit_distance']} ({model['tree_edit_distance_floor']})",
        f"{model['tree_edit_distance_articulated']} "
        f"({model['tree_edit_distance_articulated_floor']}; {model['articulated_bodies']})",
        f"{_number(model['tree_edit_distance_articulated_mean'], 1)} "
        f"(from {model['tree_edit_distance_articulated_mean_from_s']} s)",
        str(model["tree_changes"]),
    ]
    print(f"  {scene}: evaluated in {elapsed:.0f} s", flush=True)
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="folder of <scene>/ input bags")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="params file")
    args = parser.parse_args()
    header = (
        "| scene | frames | id switches | id switches (voxels) | ARI model | ARI per frame "
        "| ARI model, bodies (per frame) | parts | connections "
        "| edge precision | edge recall | joint error (vox) | tree-edit distance (floor) "
        "| articulated (floor; bodies) | articulated, mean | tree changes |"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene in SCENE_FRAMES:
            rows.append(scene_row(scene, args.data, Path(tmp), args.config))
    print()
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    print("\n".join(rows))


if __name__ == "__main__":
    main()
