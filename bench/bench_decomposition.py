"""Benchmark of the Volume Geometric Decomposition against k-means and a Gaussian mixture.

Run: ``python bench/bench_decomposition.py [--repeats N] [--numpy-baseline REV]``. Two scenes
made of capsules (a standing human; a dog beside a man) are voxelised at 64³ and 128³ over the
same 2.6 m cube, with the capsule index of each voxel as its ground-truth part label (nearest
capsule axis where capsules overlap). For each grid, single-threaded, the minimum wall time over
the repeats is printed (and the minimum CPU time of the process) for:

* :func:`vgd_ros.core.decomposition.decompose` (default :class:`DecompositionParams`), with
  its numba kernels compiled and loaded before timing;
* the numpy-only implementation it replaced (``decomposition.py`` at git revision REV, loaded
  from the repository's history; default: the last commit before the kernels), on the same grid;
* k-means and a full-covariance Gaussian mixture (EM) with as many components as VGD found,
  timed on the same occupied voxels, seed 0;

with the ratio of each CPU time to the GMM's and the adjusted Rand index of each labelling against
the capsule labels (VGD's unassigned voxels count as one extra cluster). Then the compile time
of the kernels: the first ``decompose`` in a fresh process with an empty numba cache, and again
with the cache that run left (a temporary ``NUMBA_CACHE_DIR``; the package's own cache is not
touched).

Targets (one core): decompose <= 30 ms at 64³ and <= 100 ms at 128³ for a human.

References:
    Simas, de Bem, Botelho (2013), VISAPP, §5 (method), §7 (comparison with clustering as
    future work).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from history import module_at  # noqa: E402

from vgd_ros.core.decomposition.vgd import decompose  # noqa: E402
from vgd_ros.core.evaluation.metrics import (  # noqa: E402
    coverage,
    gmm_baseline,
    kmeans_baseline,
    segmentation_scores,
)
from vgd_ros.core.types import GridGeometry, OccupancyGrid  # noqa: E402

# The last revision whose decomposition was numpy-only (before the numba kernels).
NUMPY_REVISION = "8a90c22492415f857b06a4fcc3c184a5b38ba632"
REPO = Path(__file__).resolve().parents[1]

Capsule = tuple[tuple[float, float, float], tuple[float, float, float], float]
EXTENT = 2.6  # metres covered by every grid edge


def human(x0: float = 0.0, y0: float = 0.0, turn: float = 0.0) -> list[Capsule]:
    """A standing human (metres, z up, feet at z = 0): torso, head, two-segment limbs."""
    parts = [
        ((0, 0, 1.00), (0, 0, 1.38), 0.15),
        ((0, 0, 1.62), (0, 0, 1.64), 0.11),
        ((0.21, 0, 1.42), (0.45, 0.05, 1.22), 0.05),
        ((0.45, 0.05, 1.22), (0.62, 0.2, 1.12), 0.045),
        ((-0.21, 0, 1.42), (-0.48, 0, 1.5), 0.05),
        ((-0.48, 0, 1.5), (-0.72, 0.05, 1.62), 0.045),
        ((0.1, 0, 0.88), (0.15, 0.08, 0.48), 0.075),
        ((0.15, 0.08, 0.48), (0.16, 0, 0.07), 0.06),
        ((-0.1, 0, 0.88), (-0.18, -0.05, 0.48), 0.075),
        ((-0.18, -0.05, 0.48), (-0.2, 0, 0.07), 0.06),
    ]
    c, s = np.cos(turn), np.sin(turn)

    def place(p: tuple[float, float, float]) -> tuple[float, float, float]:
        return (x0 + c * p[0] - s * p[1], y0 + s * p[0] + c * p[1], p[2])

    return [(place(a), place(b), r) for a, b, r in parts]


def dog(x0: float, y0: float) -> list[Capsule]:
    """A dog (metres): body, neck, head, four two-segment legs, tail."""
    parts: list[Capsule] = [
        ((x0 - 0.3, y0, 0.55), (x0 + 0.3, y0, 0.58), 0.13),
        ((x0 + 0.35, y0, 0.62), (x0 + 0.48, y0, 0.78), 0.07),
        ((x0 + 0.52, y0, 0.84), (x0 + 0.66, y0, 0.82), 0.08),
        ((x0 - 0.35, y0, 0.6), (x0 - 0.62, y0, 0.75), 0.03),
    ]
    for dx in (-0.25, 0.25):
        for dy in (-0.08, 0.08):
            knee = (x0 + dx + 0.03, y0 + dy, 0.28)
            parts.append(((x0 + dx, y0 + dy, 0.5), knee, 0.045))
            parts.append((knee, (x0 + dx, y0 + dy, 0.04), 0.035))
    return parts


def voxelise(parts: list[Capsule], n: int) -> tuple[OccupancyGrid, np.ndarray]:
    """Occupancy (1 inside a capsule) and part labels (-1 outside) of an n³ grid."""
    res = EXTENT / n
    origin = np.array([-EXTENT / 2, -EXTENT / 2, 0.0]) + res / 2
    geometry = GridGeometry(origin=origin, resolution=res, shape=(n, n, n))
    pts = geometry.all_centers()
    best = np.full(len(pts), np.inf)
    labels = np.full(len(pts), -1)
    for k, (a, b, r) in enumerate(parts):
        a_, b_ = np.asarray(a, float), np.asarray(b, float)
        ab = b_ - a_
        t = np.clip(((pts - a_) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = np.linalg.norm(pts - (a_ + t[:, None] * ab), axis=1) / r
        take = (d <= 1.0) & (d < best)
        best[take] = d[take]
        labels[take] = k
    labels = labels.reshape(geometry.shape, order="F")  # all_centers() runs x fastest
    grid = OccupancyGrid(0, geometry, (labels >= 0).astype(np.float32), 0.5)
    return grid, labels


def min_ms(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Minimum wall and CPU (process) time of ``fn`` in ms over the repeats: on a shared machine
    the minimum is the run least disturbed by others."""
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return 1e3 * min(wall), 1e3 * min(cpu)


def numpy_decompose(revision: str) -> Callable[[OccupancyGrid], object] | None:
    """``decompose`` of ``vgd_ros/core/decomposition.py`` at a git revision (it imports only
    numpy, scipy and vgd_ros.core.types), or None when git cannot provide it."""
    module = module_at(revision, "vgd_ros/core/decomposition.py", "decomposition_numpy_baseline")
    return None if module is None else module.decompose


_COMPILE_PROBE = """
import time
import numpy as np
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.types import GridGeometry, OccupancyGrid
m = np.zeros((24, 24, 24), np.float32)
m[4:20, 6:14, 5:19] = 1
m[10:12, 14:22, 8:10] = 1
grid = OccupancyGrid(0, GridGeometry(np.zeros(3), 0.01, m.shape), m, 0.5)
t = time.perf_counter()
decompose(grid)
print(time.perf_counter() - t)
"""


def compile_seconds() -> tuple[float, float]:
    """Seconds of the first ``decompose`` in a fresh process: with an empty numba cache, then
    with the cache the first process wrote."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(REPO)}
        times = []
        for _ in range(2):
            run = subprocess.run(
                [sys.executable, "-c", _COMPILE_PROBE],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            times.append(float(run.stdout.split()[-1]))
    return times[0], times[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="repeats of decompose (minimum)")
    parser.add_argument(
        "--baseline-repeats",
        type=int,
        default=3,
        help="repeats of the numpy VGD, k-means and GMM (minimum)",
    )
    parser.add_argument(
        "--numpy-baseline",
        default=NUMPY_REVISION,
        metavar="REV",
        help="git revision of the numpy-only decomposition to time alongside ('' to skip)",
    )
    parser.add_argument("--no-compile", action="store_true", help="skip the compile-time probe")
    args = parser.parse_args()
    numpy_vgd = numpy_decompose(args.numpy_baseline) if args.numpy_baseline else None
    scenes = {
        "human": human(),
        "dog+man": dog(-0.55, 0.3) + human(0.6, -0.3, turn=0.4),
    }
    header = (
        f"{'scene':8} {'grid':>5} {'voxels':>7} {'method':9} {'k':>3} {'wall ms':>9} "
        f"{'cpu ms':>9} {'/GMM':>6} {'ARI':>6}  notes"
    )
    print(header)
    print("-" * len(header))
    for name, parts in scenes.items():
        for n in (64, 128):
            grid, truth = voxelise(parts, n)
            n_occ = int(grid.occupied.sum())
            decompose(grid)  # warm-up (kernels compiled or loaded from the cache)
            vgd_ms = min_ms(lambda g=grid: decompose(g), args.repeats)
            result = decompose(grid)
            k = len(result.ellipsoids)
            rows = [
                (
                    "VGD",
                    vgd_ms,
                    result.labels,
                    f"{len(result.joints)} joints, coverage {coverage(result, grid):.3f}",
                )
            ]
            if numpy_vgd is not None:
                old = numpy_vgd(grid)
                old_ms = min_ms(lambda g=grid: numpy_vgd(g), args.baseline_repeats)
                rows.append(
                    (
                        "VGD numpy",
                        old_ms,
                        old.labels,
                        f"{len(old.ellipsoids)} ellipsoids; compiled is "
                        f"{old_ms[1] / vgd_ms[1]:.1f}x faster (cpu)",
                    )
                )
            km = kmeans_baseline(grid, k, seed=0)
            km_ms = min_ms(
                lambda g=grid, k=k: kmeans_baseline(g, k, seed=0), args.baseline_repeats
            )
            gm = gmm_baseline(grid, k, seed=0)
            gm_ms = min_ms(lambda g=grid, k=k: gmm_baseline(g, k, seed=0), args.baseline_repeats)
            rows += [("k-means", km_ms, km.labels, ""), ("GMM", gm_ms, gm.labels, "")]
            for method, (wall, cpu), labels, notes in rows:
                ari = segmentation_scores(labels, truth).ari
                print(
                    f"{name:8} {n:>4}³ {n_occ:>7} {method:9} {k:>3} {wall:>9.1f} {cpu:>9.1f} "
                    f"{cpu / gm_ms[1]:>6.3f} {ari:>6.3f}  {notes}"
                )
    if not args.no_compile:
        cold, warm = compile_seconds()
        print(
            f"\nfirst decompose in a fresh process: {cold:.2f} s with an empty numba cache "
            f"(compiling the kernels), {warm:.2f} s with the cache it wrote"
        )


if __name__ == "__main__":
    main()
