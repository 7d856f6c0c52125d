"""Benchmark of the Loose-Limbed model update on a real pipeline's frames, single-threaded.

Run: ``python bench/bench_loose_limbed.py [--data BAG] [--baseline REV]``. The dancer capture
(synthesized with the default settings, or ``--data``) goes through ingest, fusion and the
decomposition at the default 64³ grid once; the frames' ellipsoids, joints and labelled voxels are
kept in memory, and each model is timed on them (each frame's fastest of ``--repeats`` runs of
the whole sequence, median over frames):

* the model-driven tracker of this checkout (:class:`LooseLimbedModel`: predict, E/M on the
  voxels, detection, structure; its part voxels included);
* the association tracker it replaced, loaded from the repository's history at ``REV`` (default:
  the commit before ``motion_labels.py`` was removed), with its motion refinement of the voxel
  labels (``refine_part_voxels``), which together gave the same outputs;

and their ratio. Target: the new update <= 15 ms per frame at 64³ on one core.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from history import source_at  # noqa: E402

from vgd_ros.config import load_config  # noqa: E402
from vgd_ros.conversions.grid import occupancy_from_msg  # noqa: E402
from vgd_ros.core.decomposition.labels import ellipsoid_voxels  # noqa: E402
from vgd_ros.core.decomposition.vgd import decompose  # noqa: E402
from vgd_ros.core.model.loose_limbed import LooseLimbedModel  # noqa: E402
from vgd_ros.io.bag import BagReader  # noqa: E402
from vgd_ros.io.synth_bag import write_scene_bag  # noqa: E402
from vgd_ros.runner import run_bag  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OLD_MODULES = ("geometry", "loose_limbed", "motion_labels")


def pipeline_frames(bag: Path, work: Path) -> list[tuple]:
    """``(stamp, ellipsoids, joints, labelled voxels)`` of every non-empty frame of the bag:
    the pipeline's run, then its recorded grids decomposed again (as ``vgd eval`` does)."""
    config = load_config()
    run_bag(bag, work / "run", config, overwrite=True, progress=False)
    frames = []
    with BagReader(work / "run") as out:
        for _, msg in out.read(["occupancy"]):
            grid = occupancy_from_msg(msg)
            result = decompose(grid, config.decomposition.decomposition)
            if result.ellipsoids:
                voxels = ellipsoid_voxels(result, grid)
                frames.append((grid.stamp_ns, result.ellipsoids, result.joints, voxels))
    return frames


def baseline_revision() -> str:
    """The parent of the last commit that touched the old model's voxel labeller."""
    last = subprocess.run(
        ["git", "rev-list", "-n", "1", "HEAD", "--", "vgd_ros/core/model/motion_labels.py"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    return f"{last}^"


def load_old_model(revision: str, folder: Path):
    """The old model's modules at ``revision`` as a package ``old_model`` in ``folder``."""
    package = folder / "old_model"
    package.mkdir()
    (package / "__init__.py").write_text("")
    for name in OLD_MODULES:
        source = source_at(revision, f"vgd_ros/core/model/{name}.py")
        (package / f"{name}.py").write_text(source.replace("vgd_ros.core.model.", "old_model."))
    sys.path.insert(0, str(folder))
    return importlib.import_module("old_model.loose_limbed"), importlib.import_module(
        "old_model.motion_labels"
    )


def time_sequence(update, frames: list[tuple], repeats: int) -> np.ndarray:
    """Per-frame fastest of ``repeats`` runs of the whole sequence, ms; ``update()`` gives a
    fresh model's per-frame callable for each run."""
    best = np.full(len(frames), np.inf)
    for _ in range(repeats):
        step = update()
        for i, frame in enumerate(frames):
            start = time.perf_counter()
            step(frame)
            best[i] = min(best[i], (time.perf_counter() - start) * 1e3)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="a dancer bag (default: synthesize one)")
    parser.add_argument("--baseline", help="git revision of the old model (default: see above)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = args.data
        if bag is None:
            bag = Path(tmp) / "dancer"
            write_scene_bag("dancer", bag, frames=36, overwrite=True)
        frames = pipeline_frames(bag, Path(tmp))
        config = load_config()

        def new_model():
            model = LooseLimbedModel(config.model.model)
            return lambda f: model.update(f[0], f[1], f[3])

        revision = args.baseline or baseline_revision()
        old_ll, old_labels = load_old_model(revision, Path(tmp))

        def old_model():
            model = old_ll.LooseLimbedModel()
            labeller = old_labels.MotionLabeller()

            def step(f: tuple) -> None:
                state = model.update(f[0], f[1], f[2])
                old_labels.refine_part_voxels(labeller, f[3], [e.id for e in f[1]], state)

            return step

        new = time_sequence(new_model, frames, args.repeats)
        old = time_sequence(old_model, frames, args.repeats)
    voxels = np.median([len(f[3].points) for f in frames])
    print(f"{len(frames)} frames of the dancer at 64³, median {voxels:.0f} occupied voxels")
    print(f"model-driven tracker (this checkout): {np.median(new):6.2f} ms per frame")
    print(f"association tracker ({revision}):   {np.median(old):6.2f} ms per frame")
    print(f"ratio new / old: {np.median(new) / np.median(old):.2f}")


if __name__ == "__main__":
    main()
