"""Grid bounds of a bag's subject (``vgd bounds``): a coarse visual hull over its instants.

The images go through the same ingest stage as ``vgd run`` (silhouettes pass through, camera
frames are segmented against the learned background), so the hull is carved from what the fusion
will see. Each sampled instant's subject is located and carved coarsely
(:func:`~vgd_ros.core.fusion.hull.locate_and_carve`), then carved again at the run's voxel size
within that box; the bounds are the union of the instants' boxes plus a margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vgd_ros.config import FusionSettings, PipelineConfig
from vgd_ros.conversions.camera import image_to_array, rig_from_msg, time_to_ns
from vgd_ros.core.fusion.hull import COARSE_CELLS, carve_box, locate_and_carve
from vgd_ros.core.ingest.silhouettes import IngestStage
from vgd_ros.core.types import Rig, Silhouettes
from vgd_ros.errors import BagError, CalibrationError, ConfigError, VgdError
from vgd_ros.io.bag import BagReader

__all__ = ["SubjectBounds", "find_bounds", "write_bounds_params"]


@dataclass(frozen=True)
class SubjectBounds:
    """Where the subject of a bag lies.

    Attributes:
        grid_min, grid_max: (3,) corners of the grid to fuse, world frame, metres (the hull's box
            plus the margin).
        resolution: voxel edge, metres.
        instants: instants carved.
        hull_min, hull_max: (3,) the hull's box without the margin.
    """

    grid_min: np.ndarray
    grid_max: np.ndarray
    resolution: float
    instants: int
    hull_min: np.ndarray
    hull_max: np.ndarray


def _masks(silhouettes: Silhouettes) -> dict[str, np.ndarray]:
    out = {}
    for name, p in zip(silhouettes.names, silhouettes.probabilities):
        out[name] = p >= (128 if p.dtype == np.uint8 else 0.5)
    return out


def _instant_box(rig: Rig, masks: dict[str, np.ndarray], voxel: float):
    # The strict hull first (every camera agrees): the tolerant one also keeps what a single
    # camera rules out, and with few cameras that is metres of phantom volume. The tolerant
    # hull where the strict one is empty (a camera that disagrees).
    for tolerance in (0, None):
        coarse = locate_and_carve(rig, masks, tolerance=tolerance)
        if coarse is not None:
            pad = (coarse.hi - coarse.lo).max() / COARSE_CELLS
            lo, hi = coarse.lo - pad, coarse.hi + pad
            return carve_box(rig, masks, lo, hi, voxel, tolerance=tolerance) or coarse
    return None


def find_bounds(
    bag_path: str | Path,
    config: PipelineConfig,
    *,
    voxel: float,
    margin: float,
    max_instants: int = 30,
) -> SubjectBounds:
    """The grid bounds of a bag's subject at ``voxel`` metres.

    Args:
        bag_path: the bag (rig calibration and images, as ``vgd import`` writes).
        config: the run's settings (ingest: background learning and synchronization).
        voxel: voxel edge of the run, metres.
        margin: added to every side of the hull's box, metres.
        max_instants: instants carved at most, spread evenly over the bag.

    Raises:
        BagError: an unreadable bag, no calibration, or no instant whose silhouettes (two
            cameras or more) locate a subject.
        ConfigError: a non-positive voxel or a negative margin.
    """
    if not (np.isfinite(voxel) and voxel > 0):
        raise ConfigError(f"--voxel must be a positive length in metres, got {voxel!r}")
    if not (np.isfinite(margin) and margin >= 0):
        raise ConfigError(f"--margin must be >= 0 metres, got {margin!r}")
    with BagReader(bag_path) as bag:
        topic = bag.topic_name("rig_calibration") or "rig_calibration"
        bag.require_topics([topic])
        try:
            rig, kind, until = rig_from_msg(next(msg for _, msg in bag.read([topic])))
        except CalibrationError as err:
            raise BagError(f"{topic}: {err}") from None
        stage = IngestStage(rig, config.ingest.ingest, image_kind=kind, background_until_ns=until)
        topics = {bag.topic_name(f"{n}/image_raw") or f"{n}/image_raw": n for n in stage.names}
        bag.require_topics(topics)
        counts = bag.topics()
        sets = max(counts[t].count for t in topics)
        step = max(1, -(-sets // max_instants))
        boxes, seen = [], 0

        def carve(found: list[Silhouettes]) -> None:
            nonlocal seen
            for s in found:
                if seen % step == 0:
                    box = _instant_box(rig, _masks(s), voxel)
                    if box is not None:
                        boxes.append(box)
                seen += 1

        for message, image in bag.read(topics):
            try:
                found = stage.add_image(
                    topics[message.topic], time_to_ns(image.header.stamp), image_to_array(image)
                )
            except (ValueError, VgdError) as err:
                raise BagError(f"{message.topic}: {err}") from None
            carve(found)
        carve(stage.flush())
    if not boxes:
        raise BagError(
            f"{str(bag_path)!r}: no instant's silhouettes locate a subject (fewer than two "
            "cameras see a foreground, or the cameras' hulls do not meet): check the images "
            "with vgd render, or the calibration"
        )
    lo = np.min([b.lo for b in boxes], axis=0)
    hi = np.max([b.hi for b in boxes], axis=0)
    return SubjectBounds(lo - margin, hi + margin, float(voxel), len(boxes), lo, hi)


def write_bounds_params(
    path: str | Path, bounds: SubjectBounds, *, base: str | Path | None, source: str
) -> None:
    """A params file for ``vgd run --config`` and the nodes: the fusion's grid set to the bounds.

    Args:
        path: the file to write.
        bounds: what :func:`find_bounds` found.
        base: a params file whose other settings are kept (its comments are not), or None for a
            file with the fusion's three parameters only (the rest default).
        source: the command that found the bounds, written in the file's first comment.

    Raises:
        ConfigError: a grid larger than the fusion accepts (naming the voxel count), or an
            unreadable base.
    """
    grid_min = [round(float(v), 4) for v in bounds.grid_min]
    grid_max = [round(float(v), 4) for v in bounds.grid_max]
    try:
        FusionSettings(grid_min=tuple(grid_min), grid_max=tuple(grid_max),
                       resolution=bounds.resolution)  # fmt: skip
    except ValueError as err:
        raise ConfigError(f"bounds {grid_min} .. {grid_max}: {err}") from None
    document: dict[str, Any] = {}
    if base is not None:
        try:
            document = yaml.safe_load(Path(base).read_text()) or {}
        except (OSError, yaml.YAMLError) as err:
            raise ConfigError(f"config {str(base)!r} cannot be read: {err}") from None
    key = next((k for k in document if str(k).rsplit("/", 1)[-1] == "occupancy_fusion"), None)
    key = key or "/**/occupancy_fusion"
    section = document.setdefault(key, {}).setdefault("ros__parameters", {})
    section.update(grid_min=grid_min, grid_max=grid_max, resolution=bounds.resolution)
    header = (
        f"# Grid bounds found by `{source}` from {bounds.instants} instants: the subject's "
        f"hull\n# spans {_corner(bounds.hull_min)} .. {_corner(bounds.hull_max)} m. "
        "`vgd run BAG --config THIS`, or the nodes' --params-file.\n"
    )
    body = yaml.safe_dump(document, sort_keys=False, default_flow_style=None)
    Path(path).write_text(header + body)


def _corner(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.3f}" for v in values) + "]"
