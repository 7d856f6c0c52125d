"""Benchmark of the synthetic capture generator.

Run: ``python bench/bench_synth.py [--frames N] [--skip-bag]``. Single-threaded, it prints:

* images rendered per second at 640×480 (scene ``dancer``, 8 cameras, default realism: textured
  room, noise, gain drift), rendering only, and rendering + gain + noise + uint8 conversion;
* the wall time to write the default demo bag (``write_scene_bag("dancer", ...)``: 8 cameras,
  36 frames + 5 background frames, 640×480) and its size.

Target (one core): the demo bag in under a minute.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from vgd_ros.core.synthetic import (  # noqa: E402
    Realism,
    Renderer,
    build_scene,
    camera_ring,
    capture,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=6, help="frames to time rendering over")
    parser.add_argument("--skip-bag", action="store_true", help="do not time the demo bag")
    args = parser.parse_args()

    scene = build_scene("dancer")
    rig = camera_ring(8, size=(640, 480), center=scene.center, radius=scene.radius)
    t0 = time.perf_counter()
    renderer = Renderer(rig)
    setup = time.perf_counter() - t0
    truths = [scene.ground_truth(i / 30.0, stamp_ns=0) for i in range(args.frames)]
    t0 = time.perf_counter()
    for gt in truths:
        for index in range(len(rig.cameras)):
            renderer.render(index, gt)
    render_s = time.perf_counter() - t0
    n = args.frames * len(rig.cameras)
    print(f"renderer setup (rays + room, 8 cameras): {setup:.2f} s")
    print(f"render only:            {n / render_s:6.1f} images/s  ({1e3 * render_s / n:.1f} ms)")

    t0 = time.perf_counter()
    frames = capture(
        scene,
        rig,
        frames=args.frames,
        background_frames=0,
        fps=30.0,
        realism=Realism(),
        rng=np.random.default_rng(0),
    )
    count = sum(len(f.images) for f in frames)
    full_s = time.perf_counter() - t0
    print(
        f"capture (incl. setup):  {count / full_s:6.1f} images/s  ({1e3 * full_s / count:.1f} ms)"
    )

    if not args.skip_bag:
        from vgd_ros.io.synth_bag import write_scene_bag

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            path = write_scene_bag("dancer", Path(tmp) / "demo")
            bag_s = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
        print(
            f"default demo bag (dancer, 8 cameras, 36 + 5 frames, 640x480): {bag_s:.1f} s, "
            f"{size / 2**20:.0f} MiB (target < 60 s)"
        )


if __name__ == "__main__":
    main()
