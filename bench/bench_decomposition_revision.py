"""Decomposition time and quality of the working tree against a git revision, in the same run.

Run: ``python bench/bench_decomposition_revision.py [--revision REV] [--repeats N]
[--rounds N] [--noise-sizes N ...] [--timeout S]``.
The targets of issue 17 are ratios against today's decomposition measured in the same run
(≤ 10 ms a frame at 64³; linear time on a large sparse component of noise). This bench builds
the grids once and times ``decompose`` on them in two fresh processes: one importing the working
tree's ``vgd_ros``, one importing ``vgd_ros`` and ``config/`` of ``REV`` (``git archive``, default
``main``), each with its own bundled ``config/vgd.yaml`` decomposition parameters and its numba
kernels compiled before timing. The grids:

* the fused 64³ grid (the bundled config's, 3.1 cm) of dancer, protocol, standing and dog_man
  at three instants each, from exact silhouettes of 8 cameras at 320×240 (the pipeline's own
  ingest and fusion), scored against the true parts (ARI over the occupied voxels in a part);
* a random 20 % fill of an n³ cube for each ``--noise-sizes`` n: one large sparse component in
  which no ellipsoid is valid, timed once (ms per occupied voxel shows whether it stays linear).

Per grid it prints the minimum wall time over the repeats of each side, their ratio, the
ellipsoid counts and, for the scenes, the ARIs. Times are single-threaded and noisy on a shared
machine: compare the ratio, and say the load. On a loaded machine one process can run a third
slower than the next throughout, so the two sides' processes alternate for ``--rounds`` rounds
and each time is the minimum over all of them.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from vgd_ros.config import load_config  # noqa: E402
from vgd_ros.core.evaluation.metrics import adjusted_rand_index  # noqa: E402
from vgd_ros.core.fusion.occupancy import OccupancyFusion  # noqa: E402
from vgd_ros.core.ingest.silhouettes import IMAGE_KIND_SILHOUETTES, IngestStage  # noqa: E402
from vgd_ros.core.synthetic.labels import ground_truth_labels  # noqa: E402
from vgd_ros.core.synthetic.render import Renderer  # noqa: E402
from vgd_ros.core.synthetic.rig import camera_ring  # noqa: E402
from vgd_ros.core.synthetic.scenes import build_scene  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENES = ("dancer", "protocol", "standing", "dog_man")
INSTANTS_S = (0.2, 0.6, 1.0)
NOISE_FILL = 0.2

# Run in each side's process: time decompose on every grid of the archive, write the labels.
_CHILD = """
import json, sys, time
import numpy as np
import vgd_ros
from vgd_ros.config import load_config
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.types import GridGeometry, OccupancyGrid

grids, out, repeats = np.load(sys.argv[1]), sys.argv[2], int(sys.argv[3])
params = load_config().decomposition.decomposition
names = json.loads(str(grids["names"]))
report, labels = {"package": vgd_ros.__file__, "ms": {}, "ellipsoids": {}}, {}
for name in names:
    occupancy = grids[name + "/occupancy"]
    geometry = GridGeometry(grids[name + "/origin"], float(grids[name + "/resolution"]),
                            occupancy.shape)
    grid = OccupancyGrid(0, geometry, occupancy, 0.5)
    runs = 1 if name.startswith("noise") else repeats
    if not name.startswith("noise"):
        decompose(grid, params)  # compiled and warm before timing
    best = float("inf")
    for _ in range(runs):
        start = time.perf_counter()
        result = decompose(grid, params)
        best = min(best, time.perf_counter() - start)
    report["ms"][name] = 1e3 * best
    report["ellipsoids"][name] = len(result.ellipsoids)
    labels[name] = result.labels
np.savez_compressed(out + ".npz", **labels)
with open(out + ".json", "w") as f:
    json.dump(report, f)
"""


def scene_grids(config) -> dict[str, tuple[np.ndarray, np.ndarray, float, np.ndarray]]:
    """``name → (occupancy, origin, resolution, true labels)`` of the fused scene grids."""
    grids = {}
    for name in SCENES:
        scene = build_scene(name)
        rig = camera_ring(8, size=(320, 240), center=scene.center, radius=scene.radius)
        renderer = Renderer(rig, textured_background=False)
        for k, time_s in enumerate(INSTANTS_S):
            ingest = IngestStage(rig, config.ingest.ingest, image_kind=IMAGE_KIND_SILHOUETTES)
            truth = scene.ground_truth(time_s, stamp_ns=k + 1)
            sets = []
            for index, camera in enumerate(rig.cameras):
                _, part_ids = renderer.render(index, truth)
                mask = ((part_ids >= 0) * 255).astype(np.uint8)
                sets += ingest.add_image(camera.name, k + 1, mask)
            fusion = OccupancyFusion(rig, config.fusion.geometry(), config.fusion.fusion)
            grid = fusion.update(sets[0])
            geometry = grid.geometry
            occupancy = grid.occupied.astype(np.float32)
            labels = ground_truth_labels(truth, geometry)
            grids[f"{name}@{time_s:g}s"] = (
                occupancy,
                np.asarray(geometry.origin, float),
                float(geometry.resolution),
                labels,
            )
    return grids


def noise_grids(sizes: list[int]) -> dict[str, tuple[np.ndarray, np.ndarray, float, None]]:
    rng = np.random.default_rng(0)
    return {
        f"noise {n}³": (
            (rng.random((n, n, n)) < NOISE_FILL).astype(np.float32),
            np.zeros(3),
            0.03,
            None,
        )
        for n in sizes
    }


def export_revision(revision: str, into: Path) -> Path:
    """``vgd_ros/`` and ``config/`` of ``revision`` extracted under ``into`` (created)."""
    into.mkdir()
    archive = subprocess.run(
        ["git", "archive", "--format=tar", revision, "vgd_ros", "config"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def run_side(root: Path, archive: Path, out: Path, repeats: int, timeout: float) -> dict:
    """Time every grid in a fresh process importing ``vgd_ros`` from ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(out.parent / "numba")}
    subprocess.run(
        [sys.executable, "-c", _CHILD, str(archive), str(out), str(repeats)],
        env=env,
        check=True,
        timeout=timeout,
        cwd=out.parent,
    )
    report = json.loads(out.with_suffix(".json").read_text())
    if not report["package"].startswith(str(root)):
        raise RuntimeError(f"{root}: imported {report['package']} instead")
    labels = np.load(out.with_suffix(".npz"))
    return {**report, "labels": {name: labels[name] for name in labels.files}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revision", default="main", help="git revision to compare with")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per scene grid (min)")
    parser.add_argument(
        "--rounds", type=int, default=3, help="alternating processes per side (min over them)"
    )
    parser.add_argument(
        "--noise-sizes", type=int, nargs="*", default=[32, 48, 64], help="noise cube edges"
    )
    parser.add_argument(
        "--timeout", type=float, default=600.0, help="seconds each process may take"
    )
    args = parser.parse_args()
    grids = {**scene_grids(load_config()), **noise_grids(args.noise_sizes)}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        archive = work / "grids.npz"
        arrays = {"names": json.dumps(list(grids))}
        for name, (occupancy, origin, resolution, _) in grids.items():
            arrays |= {
                f"{name}/occupancy": occupancy,
                f"{name}/origin": origin,
                f"{name}/resolution": np.float64(resolution),
            }
        np.savez(archive, **arrays)
        revision_root = export_revision(args.revision, (work / "revision").resolve())
        sides: dict[str, dict] = {}
        for _ in range(args.rounds):
            for side, root in (("tree", REPO), ("rev", revision_root)):
                run = run_side(root, archive, work / side, args.repeats, args.timeout)
                if side in sides:
                    best = sides[side]["ms"]
                    run["ms"] = {name: min(ms, best[name]) for name, ms in run["ms"].items()}
                sides[side] = run
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    print(
        f"working tree (HEAD {head}) against {args.revision}; min of {args.repeats} runs in "
        f"each of {args.rounds} alternating processes a side.\n"
    )
    print(
        "| grid | voxels | tree ms | rev ms | tree / rev | ellipsoids tree / rev "
        "| ARI tree / rev |"
    )
    print("|---|---|---|---|---|---|---|")
    ratios = []
    for name, (occupancy, _, _, truth) in grids.items():
        tree, rev = sides["tree"], sides["rev"]
        n = int(np.count_nonzero(occupancy))
        ratio = tree["ms"][name] / rev["ms"][name]
        ari = "–"
        if truth is not None:
            inside = (occupancy > 0) & (truth >= 0)
            ratios.append(ratio)
            ari = " / ".join(
                f"{adjusted_rand_index(truth[inside], s['labels'][name][inside]):.2f}"
                for s in (tree, rev)
            )
        ms = f"{tree['ms'][name]:.1f} | {rev['ms'][name]:.1f}"
        if name.startswith("noise"):
            ms += (
                f" ({1e3 * tree['ms'][name] / n:.2f} / {1e3 * rev['ms'][name] / n:.2f} µs a voxel)"
            )
        counts = f"{tree['ellipsoids'][name]} / {rev['ellipsoids'][name]}"
        print(f"| {name} | {n} | {ms} | {ratio:.2f} | {counts} | {ari} |")
    print(
        f"\nscene grids: geometric mean of tree / rev {float(np.exp(np.mean(np.log(ratios)))):.2f}"
    )


if __name__ == "__main__":
    main()
