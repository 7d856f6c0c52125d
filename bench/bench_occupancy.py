"""Benchmark of occupancy fusion and foreground extraction, single-threaded.

Run: ``python bench/bench_occupancy.py``. Prints, per grid size and camera count, the fusion time
per frame of the numpy reference path and of the compiled kernel next to the memory-bandwidth
bound measured in the same run, then the foreground extraction time per 640x480 image for each
background method (the gaussian one next to its numpy formulation, measured in the same run).
The quality of the grid (behind the defaults of ``FusionParams``) is
``bench/quality_occupancy.py``.

The bound is the bytes a frame must touch — the uint32 look-up tables (4 B per voxel and camera),
the float32 output (4 B per voxel), the float32 probability images read and their uint8 level
images written and read back (4 + 1 + 1 B per pixel and camera) — divided by the copy bandwidth
of ``np.copyto`` on a 256 MiB array, counted as bytes read + bytes written. The mono8 columns
time the same images as uint8 levels, what ``occupancy_fusion`` passes on (the messages are
mono8), against their own bound (1 + 1 + 1 B per pixel and camera).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from vgd_ros.core.fusion.occupancy import FusionParams, OccupancyFusion, grid_from_bounds  # noqa: E402
from vgd_ros.core.ingest.background import BackgroundModel, BackgroundParams  # noqa: E402
from vgd_ros.core.types import CameraModel, Rig, Silhouettes  # noqa: E402

W, H = 640, 480


def best_of(fn: Callable[[], object], repeat: int = 5) -> float:
    """Fastest of ``repeat`` runs after one warm-up, CPU seconds of this thread.

    CPU time, not wall time: on a shared machine the time other processes hold the core is not
    counted (the code is single-threaded, so the two agree on an idle machine).
    """
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.thread_time()
        fn()
        times.append(time.thread_time() - t0)
    return min(times)


def copy_bandwidth(nbytes: int) -> float:
    """np.copyto speed on float32 arrays of ``nbytes``, bytes read + written per second."""
    src = np.ones(nbytes // 4, dtype=np.float32)
    dst = np.empty_like(src)
    return 2 * src.nbytes / best_of(lambda: np.copyto(dst, src))


def ring(n: int, radius: float = 3.0) -> Rig:
    """n cameras on a circle around the origin, 1 m up, aiming at it (world z up)."""
    K = np.array([[500.0, 0.0, W / 2 - 0.5], [0.0, 500.0, H / 2 - 0.5], [0.0, 0.0, 1.0]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        c = np.array([radius * np.cos(a), radius * np.sin(a), 1.0])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        cams.append(CameraModel(f"cam{i}", W, H, K, np.zeros(0), "", R, -R @ c))
    return Rig("world", tuple(cams))


def bench_fusion(bandwidth: float) -> None:
    print(f"copy bandwidth (np.copyto, 256 MiB, read + write): {bandwidth / 1e9:.1f} GB/s")
    print("ms/frame of the numpy path and of the compiled kernel; ratios to the bound")
    print(
        f"{'grid':>6} {'cams':>5} {'numpy':>7} {'compiled':>9} {'bound':>6} "
        f"{'numpy/b':>8} {'comp/b':>7} {'MB':>6} {'mono8':>6} {'bound':>6} {'mono8/b':>8}"
    )
    rng = np.random.default_rng(0)
    for n in (64, 128):
        geometry = grid_from_bounds([-1.0] * 3, [1.0] * 3, 2.0 / n)
        for n_cams in (8, 16):
            rig = ring(n_cams)
            numpy_path = OccupancyFusion(rig, geometry, FusionParams(compiled=False))
            compiled = OccupancyFusion(rig, geometry)
            # Smooth images, so the gathers see the locality of real silhouettes.
            images = tuple(
                cv2.GaussianBlur(rng.random((H, W), dtype=np.float32), (0, 0), 8)
                for _ in range(n_cams)
            )
            sil = Silhouettes(0, rig.names, images)
            if not np.array_equal(
                numpy_path.update(sil).probability, compiled.update(sil).probability
            ):
                raise SystemExit("the compiled kernel and the numpy path disagree")
            levels = Silhouettes(
                0, rig.names, tuple(np.rint(i * 255).astype(np.uint8) for i in images)
            )
            slow = best_of(lambda f=numpy_path, s=sil: f.update(s))
            fast = best_of(lambda f=compiled, s=sil: f.update(s), repeat=15)
            mono8 = best_of(lambda f=compiled, s=levels: f.update(s), repeat=15)
            voxels = n**3
            tables_and_output = 4 * voxels * n_cams + 4 * voxels
            nbytes = tables_and_output + (4 + 1 + 1) * H * W * n_cams
            bound = nbytes / bandwidth
            bound8 = (tables_and_output + 3 * H * W * n_cams) / bandwidth
            print(
                f"{n:>5}^3 {n_cams:>5} {slow * 1e3:>7.2f} {fast * 1e3:>9.2f} {bound * 1e3:>6.2f} "
                f"{slow / bound:>8.1f} {fast / bound:>7.1f} {nbytes / 1e6:>6.1f} "
                f"{mono8 * 1e3:>6.2f} {bound8 * 1e3:>6.2f} {mono8 / bound8:>8.1f}"
            )


def _numpy_gaussian(model: BackgroundModel, image: np.ndarray) -> np.ndarray:
    """The gaussian foreground probability in plain numpy (the formulation the kernel keeps)."""
    p = model.params
    mean, var = model._stats()
    g = model.gain(image)
    floor = model.noise_floor(image, g)  # min_sigma², raised to the frame's unexplained noise
    x = image.astype(np.float32)
    d2 = np.zeros(image.shape[:2], np.float32)
    for c in range(image.shape[2]):
        diff = x[:, :, c] - np.minimum(g[c] * mean[c], np.float32(255))
        d2 += diff * diff / ((g[c] * g[c]) * var[c] + floor[c])
    z = (np.sqrt(d2) - np.float32(p.d_half)) * np.float32(0.5 * p.slope)
    return np.tanh(z) * np.float32(0.5) + np.float32(0.5)


def bench_background() -> None:
    """Foreground extraction per image; for the gaussian model next to its numpy formulation
    (same result, bit for bit) and the per-frame gain estimate inside it, in the same run."""
    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(rng.random((H, W, 3), dtype=np.float32), (0, 0), 4) * 255
    frames = [
        np.clip(base + rng.normal(0, 3, base.shape), 0, 255).astype(np.uint8) for _ in range(21)
    ]
    header = f"{'method':>9} {'ms/image (640x480 bgr8)':>24} {'numpy ms':>9} {'ratio':>6}"
    print(f"{header} {'gain ms':>8}")
    for method in ("gaussian", "mog2", "knn"):
        model = BackgroundModel(BackgroundParams(method=method))
        for f in frames[:20]:
            model.learn(f)
        seconds = best_of(lambda m=model: m.foreground_probability(frames[20]), repeat=10)
        extra = ""
        if method == "gaussian":
            reference = best_of(lambda m=model: _numpy_gaussian(m, frames[20]), repeat=5)
            gain = best_of(lambda m=model: m.gain(frames[20]), repeat=10)
            extra = f" {reference * 1e3:>9.2f} {seconds / reference:>6.2f} {gain * 1e3:>8.2f}"
        print(f"{method:>9} {seconds * 1e3:>24.2f}{extra}")


def main() -> None:
    cv2.setNumThreads(1)
    bench_fusion(copy_bandwidth(256 << 20))
    bench_background()


if __name__ == "__main__":
    main()
