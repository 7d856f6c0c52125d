"""Warm-up: the compiled kernels of the stages built (or loaded from numba's cache) before any
input arrives, so that no live frame waits for a compiler.

numba compiles a kernel for each combination of argument types it is called with, at its first
call. That took 6-17 s in the first callback of a cold graph (40 s for all stages), while the
image queues overflowed. :func:`warm_up` runs each stage once on a tiny synthetic capture,
through the same message conversions as the nodes and the offline runner, so that every type
combination of the live paths is compiled before a node subscribes. The kernels are declared
with ``cache=True``: numba keeps what it compiled in ``__pycache__`` next to each module, so
``make setup`` (``python -m vgd_ros.warmup``) compiles once and a node's later warm-up only loads
(about a second for all stages). Where that folder is not writable numba uses its user-wide
cache instead.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable, Sequence

import numpy as np
from rclpy.serialization import serialize_message

from vgd_ros.config import load_config
from vgd_ros.conversions.camera import (
    array_to_image,
    image_to_array,
    silhouettes_from_msg,
)
from vgd_ros.conversions.cdr import (
    image_from_cdr,
    occupancy_from_cdr,
    occupancy_to_cdr,
    silhouettes_from_cdr,
    silhouettes_to_cdr,
)
from vgd_ros.conversions.grid import (
    labelled_voxels_from_cloud,
    labelled_voxels_to_cloud,
    occupancy_from_msg,
)
from vgd_ros.core.decomposition.labels import ellipsoid_voxels
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.fusion.occupancy import OccupancyFusion
from vgd_ros.core.ingest.background import BackgroundParams, silhouette_to_levels
from vgd_ros.core.ingest.silhouettes import IngestParams, IngestStage
from vgd_ros.core.model.loose_limbed import LooseLimbedModel
from vgd_ros.core.synthetic import Realism, build_scene, camera_ring, capture, ground_truth_labels
from vgd_ros.core.types import OccupancyGrid, Rig, Silhouettes

__all__ = ["STAGES", "warm_up"]

#: The stages with compiled kernels, in pipeline order.
STAGES = ("ingest", "fusion", "decomposition", "model")

# The tiny capture: enough pixels and frames for every kernel to run, small enough to take
# milliseconds once compiled.
_CAMERAS = 2
_SIZE = (32, 24)
_SCENE = "balls"
# Stages warmed up in this process: their kernels stay compiled, a second warm-up is free (the
# one-process graph and the tests build several nodes).
_WARM: set[str] = set()


def warm_up(stages: Iterable[str] = STAGES) -> float:
    """Run ``stages`` (names of :data:`STAGES`) on a tiny synthetic capture; return the seconds
    it took (compiling, or loading the compiled kernels from the cache; 0 for stages this
    process warmed up before).

    Raises:
        ValueError: an unknown stage.
    """
    wanted = set(stages)
    unknown = wanted - set(STAGES)
    if unknown:
        raise ValueError(f"unknown stage {sorted(unknown)[0]!r} (stages: {', '.join(STAGES)})")
    wanted -= _WARM
    start = time.perf_counter()
    if not wanted:
        return 0.0
    rig, silhouettes = _ingest()  # the later stages need its output either way
    if wanted & {"fusion", "decomposition", "model"}:
        grid = _fusion(rig, silhouettes)
        if "decomposition" in wanted:
            _decomposition(grid)
        if "model" in wanted:
            _model()
    _WARM.update(wanted)
    return time.perf_counter() - start


def _ingest() -> tuple[Rig, Silhouettes]:
    """Background learning and segmentation of bgr8 frames read from image messages, and the
    levels of float silhouettes."""
    scene = build_scene(_SCENE)
    rig = camera_ring(_CAMERAS, size=_SIZE, center=scene.center, radius=scene.radius)
    stage = IngestStage(rig, IngestParams(background=BackgroundParams(learn_frames=1)))
    frames = capture(
        scene, rig, frames=1, background_frames=1, fps=30.0, realism=Realism(),
        rng=np.random.default_rng(0),
    )  # fmt: skip
    sets: list[Silhouettes] = []
    for frame in frames:
        for shot in frame.images:
            msg = array_to_image(shot.image, encoding="bgr8", stamp_ns=shot.stamp_ns, frame_id="")
            # Read from its bytes, as camera_ingest and vgd run read an image.
            pixels = image_to_array(image_from_cdr(serialize_message(msg)))
            sets += stage.add_image(shot.camera, shot.stamp_ns, pixels)
    sets += stage.flush()
    silhouette_to_levels(np.zeros(_SIZE[::-1], np.float32))  # 32FC1 silhouettes' levels
    return rig, sets[-1]


def _fusion(rig: Rig, silhouettes: Silhouettes) -> OccupancyGrid:
    """Fusion of the probabilities as ``vgd run`` hands them over and as the node reads them
    (mono8 levels)."""
    settings = load_config().fusion
    fusion = OccupancyFusion(rig, settings.geometry(), settings.fusion)
    fusion.update(silhouettes)
    sent = silhouettes_to_cdr(silhouettes, frame_id="world")
    received = silhouettes_from_msg(silhouettes_from_cdr(sent), levels=True)
    return fusion.update(received)


def _decomposition(grid: OccupancyGrid) -> None:
    """Decomposition of the fused grid and of a dancer's true shape at the config's grid (its
    limbs and joints take the kernels the blob of two cameras does not), as the runner hands a
    grid over and as the node reads it."""
    config = load_config()
    geometry = config.fusion.geometry()
    for time_s in (0.0, 0.5):
        truth = build_scene("dancer").ground_truth(time_s, stamp_ns=grid.stamp_ns)
        body = (ground_truth_labels(truth, geometry) >= 0).astype(np.float32)
        settings = config.decomposition.decomposition
        for each in (grid, OccupancyGrid(grid.stamp_ns, geometry, body, grid.threshold)):
            decompose(each, settings)
            received = occupancy_from_cdr(occupancy_to_cdr(each, frame_id="world"))
            decompose(occupancy_from_msg(received), settings)


def _model() -> None:
    """Two frames of the model on a dancer's true shape (parts born, then fitted and touching),
    from the labelled voxels as the node reads them."""
    config = load_config()
    geometry = config.fusion.geometry()
    model = LooseLimbedModel(config.model.model)
    for frame, time_s in enumerate((0.0, 1.0 / 30.0)):
        truth = build_scene("dancer").ground_truth(time_s, stamp_ns=frame + 1)
        body = (ground_truth_labels(truth, geometry) >= 0).astype(np.float32)
        grid = OccupancyGrid(frame + 1, geometry, body, 0.5)
        result = decompose(grid, config.decomposition.decomposition)
        cloud = labelled_voxels_to_cloud(
            ellipsoid_voxels(result, grid), frame_id="world", field="ellipsoid"
        )
        voxels = labelled_voxels_from_cloud(
            cloud, field="ellipsoid", voxel_size=geometry.resolution
        )
        model.update(result.stamp_ns, result.ellipsoids, voxels)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m vgd_ros.warmup",
        description="Compile the stages' kernels into numba's cache (make setup runs this).",
    )
    parser.add_argument(
        "stages", nargs="*", metavar="STAGE", help=f"of {', '.join(STAGES)} (default: all)"
    )
    stages = parser.parse_args(argv).stages or list(STAGES)
    try:
        seconds = warm_up(stages)
    except ValueError as err:
        parser.error(str(err))
    print(f"kernels of {', '.join(stages)} ready in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
