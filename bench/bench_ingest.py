"""Benchmark of camera_ingest's work per image, without DDS, single-threaded.

Run: ``python bench/bench_ingest.py [--cameras N] [--frames N] [--baseline REV]``.

It renders the dancer (``--cameras`` cameras, 640×480 bgr8, 5 background frames + ``--frames``
frames), learns the background from the first, and then times, per image of the others, what the
node does with it: read the image message from its serialized bytes, view its pixels, segment
them, and for every completed set serialize the ``MultiViewSilhouettes`` message (what rclpy's
publish takes). The images go round the cameras as they
arrive live, so each camera's background model (7.4 MB of float32 planes) is as cold as in the
node. Three paths are timed, interleaved in rounds, minimum over the rounds:

* ``levels``: the node as it runs: the image read as a view of its bytes (``image_from_cdr``, a
  raw subscription), mono8 levels straight out of the model, the set serialized by
  ``silhouettes_to_cdr``;
* ``float32``: the image deserialized by rclpy, this checkout's probability image rounded to 8
  bits as float32, converted to mono8 when the message is built and serialized by rclpy (the
  path before these changes);
* ``baseline``: the same with the background model of git revision REV (default: the commit
  before these changes; ``''`` skips it), loaded from the repository's history.

All give the same messages (checked field by field). Columns are CPU ms per image (every step
runs on this one thread; on a machine shared with other jobs, wall time would count the time
they took the core away); the ratios are each path's total over the levels path's. Last, the
time each path's model took to learn a background frame.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from history import module_at  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from vgd_msgs.msg import MultiViewSilhouettes  # noqa: E402

from vgd_ros.conversions.camera import (  # noqa: E402
    array_to_image,
    image_to_array,
    silhouettes_to_msg,
)
from vgd_ros.conversions.cdr import image_from_cdr, silhouettes_to_cdr  # noqa: E402
from vgd_ros.core.ingest.background import BackgroundModel, probability_levels  # noqa: E402
from vgd_ros.core.ingest.sync import MultiViewSynchronizer  # noqa: E402
from vgd_ros.core.synthetic import Realism, build_scene, camera_ring, capture  # noqa: E402
from vgd_ros.core.types import Silhouettes  # noqa: E402

BACKGROUND_FRAMES = 5
CLOCK = time.process_time
#: main's commit before the levels and the faster median.
DEFAULT_BASELINE = "dfb319c"


def baseline_model_class(revision: str) -> type | None:
    """``BackgroundModel`` of ``vgd_ros/core/ingest/background.py`` at a git revision (its
    kernels compiled afresh, not cached), or None when git cannot provide it."""
    module = module_at(
        revision, "vgd_ros/core/ingest/background.py", "background_baseline", numba_cache=False
    )
    return None if module is None else module.BackgroundModel


def render(cameras: int, frames: int) -> tuple[list[tuple[str, bytes]], list[list[np.ndarray]]]:
    """The serialized image messages of the frames with the dancer, in arrival order, and each
    camera's background frames."""
    scene = build_scene("dancer")
    rig = camera_ring(cameras, size=(640, 480), center=scene.center, radius=scene.radius)
    background: list[list[np.ndarray]] = [[] for _ in range(cameras)]
    live = []
    shots = capture(
        scene, rig, frames=frames, background_frames=BACKGROUND_FRAMES, fps=10.0,
        realism=Realism(), rng=np.random.default_rng(0),
    )  # fmt: skip
    for k, frame in enumerate(shots):
        for index, shot in enumerate(frame.images):
            if k < BACKGROUND_FRAMES:
                background[index].append(shot.image)
                continue
            msg = array_to_image(shot.image, encoding="bgr8", stamp_ns=shot.stamp_ns, frame_id="")
            live.append((shot.camera, serialize_message(msg)))
    return live, background


class IngestPath:
    """The node's work on one image: read the message, view, segment, and publish the sets it
    completes (message built and serialized); seconds spent per step."""

    def __init__(
        self,
        models: dict[str, BackgroundModel],
        receive: Callable,
        segment: Callable,
        send: Callable,
    ) -> None:
        self.models = models
        self.receive = receive
        self.segment = segment
        self.send = send
        self.sync = MultiViewSynchronizer(tuple(models), queue_size=10)
        self.seconds = dict.fromkeys(("receive", "segment", "send"), 0.0)
        self.published: list[bytes] = []

    def take(self, camera: str, raw: bytes) -> None:
        t0 = CLOCK()
        msg = self.receive(raw)
        t1 = CLOCK()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        sets = self.sync.add(camera, stamp, self.segment(self.models[camera], image_to_array(msg)))
        t2 = CLOCK()
        self.seconds["receive"] += t1 - t0
        self.seconds["segment"] += t2 - t1
        for s in sets:
            silhouettes = Silhouettes(
                stamp_ns=s.stamp_ns,
                names=s.streams,
                probabilities=tuple(m.payload for m in s.messages),
                source_stamps_ns=tuple(m.stamp_ns for m in s.messages),
                frame_ids=tuple(f"{m.stream}_optical" for m in s.messages),
            )
            t3 = CLOCK()
            self.published.append(self.send(silhouettes))
            self.seconds["send"] += CLOCK() - t3


def rclpy_image(raw: bytes) -> Image:
    return deserialize_message(raw, Image)


def rclpy_set(silhouettes: Silhouettes) -> bytes:
    return serialize_message(silhouettes_to_msg(silhouettes, frame_id="world"))


def cdr_set(silhouettes: Silhouettes) -> bytes:
    return silhouettes_to_cdr(silhouettes, frame_id="world")


def levels_path(model: BackgroundModel, pixels: np.ndarray) -> np.ndarray:
    return model.foreground_levels(pixels)


def float32_path(model: BackgroundModel, pixels: np.ndarray) -> np.ndarray:
    # The 8-bit rounding the stage applied to the float32 image before the levels.
    return probability_levels(model.foreground_probability(pixels)) / np.float32(255.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", type=int, default=8)
    parser.add_argument("--frames", type=int, default=10, help="frames with the dancer")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument(
        "--baseline",
        default=DEFAULT_BASELINE,
        help=f"git revision of the background model to time too (default {DEFAULT_BASELINE})",
    )
    args = parser.parse_args()
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    live, background = render(args.cameras, args.frames)
    print(f"rendered {args.cameras} cameras x {BACKGROUND_FRAMES} + {args.frames} frames, "
          f"640x480 bgr8, in {time.perf_counter() - t0:.1f} s")  # fmt: skip
    paths = {
        "levels": (BackgroundModel, image_from_cdr, levels_path, cdr_set),
        "float32": (BackgroundModel, rclpy_image, float32_path, rclpy_set),
    }
    old = baseline_model_class(args.baseline) if args.baseline else None
    if old is not None:
        paths[f"baseline {args.baseline}"] = (old, rclpy_image, float32_path, rclpy_set)
    models = {}
    learning = {}
    for name, (model_class, *_) in paths.items():
        models[name] = {}
        start = CLOCK()
        for index, frames in enumerate(background):
            models[name][f"cam{index:02d}"] = model = model_class()
            for image in frames:
                model.learn(image)
        learning[name] = (CLOCK() - start) / sum(len(frames) for frames in background)
    best: dict[str, dict[str, float]] = {}
    outputs = {}
    for _ in range(args.rounds + 1):  # the first round compiles and is not counted
        for name, (_, *steps) in paths.items():
            path = IngestPath(models[name], *steps)
            start = CLOCK()
            for camera, raw in live:
                path.take(camera, raw)
            seconds = {"total": CLOCK() - start, **path.seconds}
            if name in outputs:
                best[name] = {k: min(v, best.get(name, seconds)[k]) for k, v in seconds.items()}
            outputs[name] = [deserialize_message(m, MultiViewSilhouettes) for m in path.published]
    # Field by field: serialized bytes differ in their uninitialised CDR padding.
    if any(out != outputs["levels"] for out in outputs.values()):
        raise SystemExit("the paths published different messages")
    images = len(live)
    steps = ["total", "receive", "segment", "send"]
    print(f"CPU ms per image, {images} images, minimum over {args.rounds} rounds; "
          f"{len(outputs['levels'])} sets, the same messages on every path")  # fmt: skip
    print(f"{'path':>16} " + " ".join(f"{s:>11}" for s in steps) + f" {'/ levels':>8}")
    for name in paths:
        cells = " ".join(f"{1e3 * best[name][s] / images:>11.3f}" for s in steps)
        ratio = best[name]["total"] / best["levels"]["total"]
        print(f"{name:>16} {cells} {ratio:>8.2f}")
    learned = ", ".join(f"{name} {1e3 * seconds:.2f}" for name, seconds in learning.items())
    print(f"CPU ms per background frame learned (once, not a minimum): {learned}")


if __name__ == "__main__":
    main()
