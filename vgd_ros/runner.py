"""The offline runner behind ``vgd run``: a bag in, every stage's output in a bag out, no DDS.

It chains exactly the stages the nodes run (same core code, same settings from the same config
file) and writes each output with the capture stamp of its source images as both the header stamp
and the bag's log time, so a Foxglove or ``ros2 bag play`` of the output lines up with the input.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgd_ros.config import PipelineConfig
from vgd_ros.conversions.camera import image_to_array, rig_from_msg
from vgd_ros.conversions.cdr import image_from_cdr, occupancy_to_cdr, silhouettes_to_cdr
from vgd_ros.conversions.grid import (
    labelled_voxels_to_cloud,
    occupancy_to_cloud,
)
from vgd_ros.conversions.model import model_markers, model_to_msg
from vgd_ros.conversions.parts import decomposition_markers, ellipsoids_to_msg, joints_to_msg
from vgd_ros.conversions.tf import parts_to_tf
from vgd_ros.core.decomposition.labels import ellipsoid_voxels
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.fusion.occupancy import OccupancyFusion
from vgd_ros.core.ingest.silhouettes import IngestStage
from vgd_ros.core.ingest.sync import SyncStats
from vgd_ros.core.model.loose_limbed import LooseLimbedModel
from vgd_ros.core.model.state import ModelState
from vgd_ros.core.types import DecompositionResult, LabelledVoxels, OccupancyGrid, Rig, Silhouettes
from vgd_ros.errors import BagError, CalibrationError, VgdError
from vgd_ros.forked import run_ahead
from vgd_ros.io.bag import QOS_LATCHED, QOS_RELIABLE, BagReader, BagWriter

__all__ = ["OUTPUT_TOPICS", "FrameResult", "Pipeline", "RunSummary", "run_bag"]

#: Output topic → message type, as the nodes publish them.
OUTPUT_TOPICS: dict[str, str] = {
    "rig_calibration": "vgd_msgs/msg/RigCalibration",
    "occupancy": "vgd_msgs/msg/OccupancyGrid3D",
    "occupied_voxels": "sensor_msgs/msg/PointCloud2",
    "ellipsoids": "vgd_msgs/msg/EllipsoidArray",
    "joints": "vgd_msgs/msg/JointArray",
    "markers": "visualization_msgs/msg/MarkerArray",
    "labelled_voxels": "sensor_msgs/msg/PointCloud2",
    "loose_limbed_model": "vgd_msgs/msg/LooseLimbedModel",
    "model_markers": "visualization_msgs/msg/MarkerArray",
    "part_voxels": "sensor_msgs/msg/PointCloud2",
    "/tf": "tf2_msgs/msg/TFMessage",
}
_LATCHED = {"rig_calibration", "loose_limbed_model"}
STAGES = ("ingest", "fusion", "decomposition", "model")


@dataclass(frozen=True)
class FrameResult:
    """Every stage's output for one synchronized capture instant."""

    silhouettes: Silhouettes
    grid: OccupancyGrid
    decomposition: DecompositionResult
    #: The occupied voxels labelled with their ellipsoid (the decomposition's labels).
    ellipsoid_voxels: LabelledVoxels
    model: ModelState
    #: The occupied voxels labelled with the model's part (-1: explained by none).
    part_voxels: LabelledVoxels


class Pipeline:
    """The four stages chained in memory: images in, one :class:`FrameResult` per set out."""

    def __init__(
        self, rig: Rig, config: PipelineConfig, *, image_kind: int, background_until_ns: int
    ) -> None:
        self.rig = rig
        self.config = config
        self.ingest = IngestStage(
            rig,
            config.ingest.ingest,
            image_kind=image_kind,
            background_until_ns=background_until_ns,
        )
        self.fusion = OccupancyFusion(rig, config.fusion.geometry(), config.fusion.fusion)
        self.model = LooseLimbedModel(config.model.model)
        self.seconds = dict.fromkeys(STAGES, 0.0)
        #: Sets of fewer cameras than the fusion needs to make a voxel occupied: left out.
        self.thin_sets = 0

    def ingest_image(self, camera: str, stamp_ns: int, pixels) -> list[Silhouettes]:
        """Segment one camera image; return the silhouette sets it completes."""
        t0 = time.perf_counter()
        sets = self.ingest.add_image(camera, stamp_ns, pixels)
        self.seconds["ingest"] += time.perf_counter() - t0
        return sets

    def flush_ingest(self) -> list[Silhouettes]:
        """End of input: the sets the synchronizer still holds."""
        t0 = time.perf_counter()
        sets = self.ingest.flush()
        self.seconds["ingest"] += time.perf_counter() - t0
        return sets

    def carvable(self, sets: list[Silhouettes]) -> list[Silhouettes]:
        """The sets with enough cameras for the fusion to carve; the partial sets with fewer
        are counted (``thin_sets``), as occupancy_fusion counts them. (A rig too small for the
        fusion gives empty grids, which the run's summary warns of.)"""
        carvable = [s for s in sets if self.fusion.can_fill(len(s.names))]
        self.thin_sets += len(sets) - len(carvable)
        return carvable

    def process(self, silhouettes: Silhouettes) -> FrameResult:
        t0 = time.perf_counter()
        grid = self.fusion.update(silhouettes)
        t1 = time.perf_counter()
        result = decompose(grid, self.config.decomposition.decomposition)
        voxels = ellipsoid_voxels(result, grid)
        t3 = time.perf_counter()
        state = self.model.update(result.stamp_ns, result.ellipsoids, voxels)
        t4 = time.perf_counter()
        self.seconds["fusion"] += t1 - t0
        self.seconds["decomposition"] += t3 - t1
        self.seconds["model"] += t4 - t3
        return FrameResult(silhouettes, grid, result, voxels, state, state.part_voxels)


@dataclass
class RunSummary:
    """What a run did: frames written, wall time, per-stage seconds, sync statistics."""

    frames: int = 0
    #: Frames in which the decomposition found no ellipsoid (an empty grid, mostly).
    empty_frames: int = 0
    images: int = 0
    wall_s: float = 0.0
    stage_s: dict[str, float] = field(default_factory=dict)
    #: Sets left out for having fewer cameras than the fusion needs (OccupancyFusion.min_cameras).
    thin_sets: int = 0
    #: That need: the fewest cameras whose views can fill a voxel.
    carve_cameras: int = 0
    #: Why the rig can fill no voxel at all (too few cameras for the threshold), or None.
    too_few_cameras: str | None = None
    #: The ingest synchronizer's counters at the end (images no set took, partial sets).
    sync: SyncStats = field(default_factory=SyncStats)
    #: Images left out per camera that missed the background interval (IngestStage).
    without_background: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0


def _progress_printer(total: int) -> Callable[[int, int], None]:
    start = time.monotonic()

    def show(done: int, frames: int) -> None:
        if not sys.stderr.isatty() and done not in (total,) and done % max(1, total // 10):
            return
        width = 30
        filled = int(width * done / max(total, 1))
        elapsed = time.monotonic() - start
        bar = "#" * filled + "-" * (width - filled)
        end = "\n" if done >= total else "\r"
        print(
            f"\rvgd run [{bar}] {done}/{total} images, {frames} frames, {elapsed:5.1f} s",
            end=end,
            file=sys.stderr,
            flush=True,
        )

    return show


def _check_not_the_input(bag_path: Path, out_path: Path) -> None:
    """Refuse an output that is the input bag, holds it or lies inside it (``--overwrite``
    would delete the recording)."""
    source, target = bag_path.resolve(), out_path.resolve()
    if target == source or target in source.parents or source in target.parents:
        raise BagError(
            f"output {str(out_path)!r} would overwrite the input bag {str(bag_path)!r}: "
            "choose another --out"
        )


def run_bag(
    bag_path: str | Path,
    out_path: str | Path,
    config: PipelineConfig,
    *,
    overwrite: bool = False,
    write_silhouettes: bool = False,
    progress: bool = True,
    max_frames: int | None = None,
    compression: str = "zstd",
    stop: Callable[[], bool] | None = None,
    ingest_process: bool | None = None,
) -> RunSummary:
    """Run the whole pipeline over a bag and write every output into a new bag, its chunks
    compressed with ``compression`` (see :data:`~vgd_ros.io.bag.COMPRESSIONS`). ``stop`` is
    asked after every image: True ends the run as an interrupt does (``interrupted``), with the
    frames so far written and the bag closed. ``ingest_process``: read and segment the images
    in a process of their own, ahead of the rest (the same output, faster); None: where the
    machine has more than one core and the bag at least :data:`_PROCESS_FROM_IMAGES` images.

    Raises:
        BagError: a missing or damaged bag, no rig calibration, a camera without images, or an
            existing output without ``overwrite``.
    """
    _check_not_the_input(Path(bag_path), Path(out_path))
    summary = RunSummary()
    start = time.perf_counter()
    with BagReader(bag_path) as bag:
        topics = bag.topics()
        calibration_topic = bag.topic_name("rig_calibration") or "rig_calibration"
        bag.require_topics([calibration_topic])
        calibration = next(msg for _, msg in bag.read([calibration_topic]))
        try:
            rig, image_kind, background_until = rig_from_msg(calibration)
        except CalibrationError as err:
            raise BagError(f"{calibration_topic}: {err}") from None
        for node, expected in (
            ("camera_ingest", config.ingest.frame_id),
            ("occupancy_fusion", config.fusion.frame_id),
        ):
            # The nodes reject such a calibration; so does the run, with the same parameter.
            if expected and rig.frame_id != expected:
                raise BagError(
                    f"{calibration_topic}: header.frame_id {rig.frame_id!r} is not the world "
                    f"frame {expected!r} of {node}.frame_id in the config (an empty frame_id "
                    "accepts any frame)"
                )
        pipeline = Pipeline(
            rig, config, image_kind=image_kind, background_until_ns=background_until
        )
        image_topics = {
            bag.topic_name(f"{name}/image_raw") or f"{name}/image_raw": name
            for name in pipeline.ingest.names
        }
        bag.require_topics(image_topics)
        total = sum(topics[t].count for t in image_topics)
        show = _progress_printer(total) if progress else None
        frame_id = rig.frame_id
        with BagWriter(out_path, overwrite=overwrite, compression=compression) as out:
            for topic, msgtype in OUTPUT_TOPICS.items():
                out.add_topic(topic, msgtype, QOS_LATCHED if topic in _LATCHED else QOS_RELIABLE)
            if write_silhouettes:
                out.add_topic("silhouettes", "vgd_msgs/msg/MultiViewSilhouettes", QOS_RELIABLE)
            truth_topic = bag.topic_name("ground_truth")
            truth = _TruthCopy(out, bag, truth_topic, topics)
            out.write("rig_calibration", bag.start_ns, calibration)
            previous_markers = 0
            finished = False
            summary.sync = pipeline.ingest.sync_stats
            try:
                if ingest_process is None:
                    ingest_process = (
                        len(os.sched_getaffinity(0)) > 1 and total >= _PROCESS_FROM_IMAGES
                    )
                with _ingesting(bag, image_topics, pipeline, ingest_process) as ingested:
                    for step in ingested:
                        summary.images = step.images
                        pipeline.seconds["ingest"] = step.seconds
                        summary.sync = step.sync
                        summary.without_background = dict(step.without_background)
                        for silhouettes in pipeline.carvable(step.sets):
                            if max_frames is not None and summary.frames >= max_frames:
                                break
                            r = pipeline.process(silhouettes)
                            truth.up_to(r.grid.stamp_ns)
                            _write_frame(out, r, frame_id, previous_markers, write_silhouettes)
                            previous_markers = len(r.decomposition.ellipsoids)
                            summary.frames += 1
                            summary.empty_frames += not r.decomposition.ellipsoids
                        if show:
                            show(summary.images, summary.frames)
                        if max_frames is not None and summary.frames >= max_frames:
                            break
                        if stop is not None and stop():
                            summary.interrupted = True
                            break
                        finished = step.last
                if finished and max_frames is None:
                    truth.rest()
            except KeyboardInterrupt:
                summary.interrupted = True
    summary.wall_s = time.perf_counter() - start
    summary.stage_s = dict(pipeline.seconds)
    summary.thin_sets = pipeline.thin_sets
    summary.carve_cameras = pipeline.fusion.min_cameras
    summary.too_few_cameras = pipeline.fusion.too_few_cameras()
    return summary


#: Images from which a run forks the ingest process by default: forking a large process costs
#: about a tenth of a second, which a shorter capture does not win back.
_PROCESS_FROM_IMAGES = 100
#: Images the ingest process may run ahead of the rest of the pipeline (two sets of 8 cameras).
_AHEAD_IMAGES = 16


@dataclass
class _Ingested:
    """What the ingest has done after one image (or, ``last``, after the end of input)."""

    images: int
    sets: list[Silhouettes]
    last: bool
    #: The ingest's counters so far: its seconds, the synchronizer's, the images left out per
    #: camera for want of a background.
    seconds: float
    sync: SyncStats
    without_background: dict[str, int]


def _ingested(
    bag: BagReader, image_topics: dict[str, str], pipeline: Pipeline
) -> Iterator[_Ingested]:
    """Read and segment the bag's images in log-time order, one :class:`_Ingested` after each,
    and one for the sets that the end of input completes."""
    images = 0

    def done(sets: list[Silhouettes], last: bool) -> _Ingested:
        ingest = pipeline.ingest
        seconds = pipeline.seconds["ingest"]
        return _Ingested(images, sets, last, seconds, ingest.sync_stats, ingest.without_background)

    # The images read as views of the bag's bytes, as camera_ingest reads them.
    for message in bag.messages(image_topics):
        images += 1
        try:
            image = image_from_cdr(message.raw)
            pixels = image_to_array(image, field=f"{message.topic}")
            stamp = image.header.stamp.sec * 1_000_000_000 + image.header.stamp.nanosec
            sets = pipeline.ingest_image(image_topics[message.topic], stamp, pixels)
        except (ValueError, VgdError) as err:
            raise BagError(f"{message.topic}: {err}") from None
        yield done(sets, False)
    # The bag is over: the last set waits for images that will never come.
    yield done(pipeline.flush_ingest(), True)


@contextlib.contextmanager
def _ingesting(
    bag: BagReader, image_topics: dict[str, str], pipeline: Pipeline, in_process: bool
) -> Iterator[Iterator[_Ingested]]:
    """:func:`_ingested`, in a forked process of its own (``in_process``) or in line.

    The ingest is a third to a half of a frame's work and needs nothing of the rest: the forked
    process (it inherits the open bag and the stages; this one reads the bag no more) reads and
    segments the next images while this one fuses, decomposes, models and writes. The sets come
    in the same order, so the output is the same. (A thread does not do: the stages hold the GIL
    for most of a frame, and two threads ran at 118 % of a core, no faster.)
    """
    items = _ingested(bag, image_topics, pipeline)
    if not in_process:
        yield items
        return
    with run_ahead(items, _AHEAD_IMAGES, name="vgd-run-ingest") as ahead:
        yield ahead


class _TruthCopy:
    """Copies the input's ground truth into the output as far as the frames written go, so an
    interrupted run (or ``max_frames``) holds the ground truth of its frames only."""

    def __init__(self, out: BagWriter, bag: BagReader, topic: str | None, topics: dict) -> None:
        self._out = out
        self._messages = [] if topic is None else list(bag.messages([topic]))
        if topic is not None:
            out.add_topic("ground_truth", topics[topic].msgtype, QOS_RELIABLE)
        # A frame is stamped with its set's latest camera stamp, which jitter moves off the
        # nominal instant of its ground truth by less than half a period (see vgd eval).
        gaps = np.diff([m.log_time_ns for m in self._messages])
        self._tolerance = int(np.median(gaps)) // 2 if len(gaps) else 0
        self._next = 0

    def up_to(self, stamp_ns: int) -> None:
        """Copy the ground truth up to ``stamp_ns`` and the half period after it."""
        while (
            self._next < len(self._messages)
            and self._messages[self._next].log_time_ns <= stamp_ns + self._tolerance
        ):
            message = self._messages[self._next]
            self._out.write_raw("ground_truth", message.log_time_ns, message.raw)
            self._next += 1

    def rest(self) -> None:
        """Copy what is left (the input was read to its end)."""
        if self._messages:
            self.up_to(self._messages[-1].log_time_ns)


def _write_frame(
    out: BagWriter, r: FrameResult, frame_id: str, previous_markers: int, silhouettes: bool
) -> None:
    stamp = r.grid.stamp_ns
    if silhouettes:
        out.write_raw("silhouettes", stamp, silhouettes_to_cdr(r.silhouettes, frame_id=frame_id))
    # Already canonical (padding zeroed): no rclpy and typestore round trip of 8 MB at 128³.
    out.write_raw("occupancy", stamp, occupancy_to_cdr(r.grid, frame_id=frame_id))
    out.write("occupied_voxels", stamp, occupancy_to_cloud(r.grid, frame_id=frame_id))
    out.write("ellipsoids", stamp, ellipsoids_to_msg(r.decomposition, frame_id=frame_id))
    out.write("joints", stamp, joints_to_msg(r.decomposition, frame_id=frame_id))
    out.write(
        "markers",
        stamp,
        decomposition_markers(r.decomposition, frame_id=frame_id, previous_count=previous_markers),
    )
    out.write(
        "labelled_voxels",
        stamp,
        labelled_voxels_to_cloud(r.ellipsoid_voxels, frame_id=frame_id, field="ellipsoid"),
    )
    out.write("loose_limbed_model", stamp, model_to_msg(r.model, frame_id=frame_id))
    out.write(
        "part_voxels",
        stamp,
        labelled_voxels_to_cloud(r.part_voxels, frame_id=frame_id, field="part"),
    )
    out.write(
        "model_markers",
        stamp,
        model_markers(r.model, frame_id=frame_id, voxel_size=r.grid.geometry.resolution),
    )
    out.write("/tf", stamp, parts_to_tf(r.model.parts, frame_id=frame_id, stamp_ns=stamp))
