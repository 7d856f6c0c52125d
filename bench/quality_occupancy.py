"""Quality of the occupancy grid against the true volume, for 4, 8 and 16 cameras.

Run: ``python bench/quality_occupancy.py [--size 640x480] [--frames 3]``. Renders each synthetic
scene (``dancer``, ``child_ball``, ``dog_man``, ``balls``; default realism: sensor noise, a 3 %
lighting drift, textured room) seen by rings of 4, 8 and 16 cameras, runs the ingest stage
(background model learned on empty-room frames, foreground probability, 8-bit silhouettes) and
the fusion exactly as ``vgd run`` does, and compares the thresholded grid with the true volume
(voxel centres inside a part, :func:`~vgd_ros.core.synthetic.ground_truth_labels`):

* IoU = |occupied ∩ true| / |occupied ∪ true|;
* recall = |occupied ∩ true| / |true| (the share of the object the decomposition gets to see).

It prints one table per (P_D, P_FA) pair: IoU / recall per threshold and camera count, averaged
over the scenes and frames, then the per-scene numbers at the default parameters. The grid of a
scene is its capture volume (centre ± radius, above the floor) at the default resolution
(3.125 cm). Deterministic: same arguments, same table; about 8 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from vgd_ros.core.fusion.occupancy import FusionParams, OccupancyFusion, grid_from_bounds
from vgd_ros.core.ingest.silhouettes import IngestParams, IngestStage
from vgd_ros.core.synthetic import (
    Realism,
    build_scene,
    camera_ring,
    capture,
    frame_stamp_ns,
    ground_truth_labels,
)
from vgd_ros.core.types import GridGeometry

SCENE_NAMES = ("dancer", "child_ball", "dog_man", "balls")
CAMERAS = (4, 8, 16)
THRESHOLDS = (0.5, 0.9, 0.99, 0.999)
RATES = ((0.9, 0.1), (0.9, 0.3), (0.95, 0.5), (0.99, 0.5), (0.99, 0.3))
RESOLUTION = 0.03125
BACKGROUND_FRAMES = 3
FPS = 2.0  # frames half a second apart: different poses


@dataclasses.dataclass
class Sample:
    """One scene frame seen by one rig: (IoU, recall) per (P_D, P_FA) and threshold."""

    scene: str
    cameras: int
    scores: dict[tuple[float, float], dict[float, tuple[float, float]]]


def scene_grid(name: str) -> GridGeometry:
    scene = build_scene(name)
    lo = scene.center - scene.radius
    lo[2] = max(lo[2], 0.0)
    return grid_from_bounds(lo, scene.center + scene.radius, RESOLUTION)


def samples(name: str, n_cameras: int, size: tuple[int, int], frames: int) -> list[Sample]:
    scene = build_scene(name, duration=frames / FPS)
    rig = camera_ring(n_cameras, size=size, center=scene.center, radius=scene.radius)
    geometry = scene_grid(name)
    fusions = {
        rates: OccupancyFusion(rig, geometry, FusionParams(p_detection=rates[0],
                                                           p_false_alarm=rates[1]))
        for rates in RATES
    }  # fmt: skip
    ingest = IngestStage(
        rig, IngestParams(), background_until_ns=frame_stamp_ns(BACKGROUND_FRAMES, FPS)
    )
    out = []
    rng = np.random.default_rng([SCENE_NAMES.index(name), n_cameras])
    shots = capture(scene, rig, frames=frames, background_frames=BACKGROUND_FRAMES, fps=FPS,
                    realism=Realism(), rng=rng)  # fmt: skip
    for frame in shots:
        sets = [s for shot in frame.images for s in ingest.add_image(shot.camera, shot.stamp_ns,
                                                                     shot.image)]  # fmt: skip
        if frame.ground_truth.background_only:
            continue
        (silhouettes,) = sets
        truth = ground_truth_labels(frame.ground_truth, geometry) >= 0
        table = {}
        for rates, fusion in fusions.items():
            probability = fusion.update(silhouettes).probability
            table[rates] = {t: scores(probability >= t, truth) for t in THRESHOLDS}
        out.append(Sample(name, n_cameras, table))
    return out


def scores(occupied: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """IoU and recall of the occupied voxels."""
    both = np.sum(occupied & truth)
    return float(both / np.sum(occupied | truth)), float(both / np.sum(truth))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x480", help="image size WxH (default 640x480)")
    parser.add_argument("--frames", type=int, default=3, help="frames per scene (default 3)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    everything = [
        s
        for n in CAMERAS
        for name in SCENE_NAMES
        for s in samples(name, n, (width, height), args.frames)
    ]
    print(f"{len(SCENE_NAMES)} scenes x {args.frames} frames, {width}x{height} images, "
          f"{RESOLUTION * 100:.3g} cm voxels; IoU / recall with the true volume")  # fmt: skip
    header = f"{'threshold':>9} " + " ".join(f"{f'{n} cameras':>13}" for n in CAMERAS)
    for rates in RATES:
        print(f"\nP_D {rates[0]}, P_FA {rates[1]}")
        print(header)
        for t in THRESHOLDS:
            cells = []
            for n in CAMERAS:
                got = np.array([s.scores[rates][t] for s in everything if s.cameras == n])
                iou, recall = got.mean(axis=0)
                cells.append(f"{iou:.2f} / {recall:.2f}")
            print(f"{t:>9} " + " ".join(f"{c:>13}" for c in cells))
    default = FusionParams()
    rates = (default.p_detection, default.p_false_alarm)
    print(f"\nper scene at the defaults (P_D {rates[0]}, P_FA {rates[1]}, "
          f"threshold {default.threshold})")  # fmt: skip
    print(f"{'scene':>10} " + " ".join(f"{f'{n} cameras':>13}" for n in CAMERAS))
    for name in SCENE_NAMES:
        cells = []
        for n in CAMERAS:
            got = np.array([s.scores[rates][default.threshold] for s in everything
                            if s.cameras == n and s.scene == name])  # fmt: skip
            iou, recall = got.mean(axis=0)
            cells.append(f"{iou:.2f} / {recall:.2f}")
        print(f"{name:>10} " + " ".join(f"{c:>13}" for c in cells))


if __name__ == "__main__":
    main()
