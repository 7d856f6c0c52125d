"""``vgd render RUN --input BAG --out DIR``: PNG pictures of a run."""

from __future__ import annotations

import argparse
import bisect
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.conversions.camera import image_to_array, rig_from_msg, time_to_ns
from vgd_ros.conversions.grid import labelled_voxels_from_cloud, occupancy_from_msg
from vgd_ros.conversions.model import model_from_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg, joints_from_msg
from vgd_ros.errors import BagError, ConfigError
from vgd_ros.io.bag import BagReader
from vgd_ros.pictures import caption, contact_sheet, draw_model, draw_overlay, draw_volume


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, help="output bag of `vgd run`")
    parser.add_argument("--input", type=Path, required=True, help="the bag `vgd run` read")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNG files")
    parser.add_argument(
        "--frames", type=int, default=4, help="frames to draw, evenly spaced (default 4)"
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=DEFAULT_CONFIG,
        help="params file of the run (default: config/vgd.yaml)",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the pictures in an existing --out folder (one holding only PNG files)",
    )


def _is_picture(path: Path) -> bool:
    """Whether ``path`` is a file this command writes (a render's own names)."""
    return path.is_file() and (
        path.name == "contact_sheet.png"
        or (path.suffix == ".png" and path.name.startswith(("volume_", "model_", "overlay_")))
    )


def _prepare_out(out: Path, overwrite: bool) -> None:
    """Create ``out``, or empty an earlier render's with ``overwrite``: stale pictures of an
    earlier render (other frames) must not pass for this run's, and a folder of other files (a
    bag, a dataset, images of the user's) is never written into."""
    if out.exists() and not out.is_dir():
        raise BagError(f"--out {str(out)!r} is a file, not a folder")
    present = sorted(out.iterdir()) if out.is_dir() else []
    if present:
        foreign = [p.name for p in present if not _is_picture(p)]
        if foreign:
            raise BagError(
                f"--out {str(out)!r} holds {foreign[0]!r} and is not a folder of pictures: "
                "not writing into it"
            )
        if not overwrite:
            raise BagError(f"--out {str(out)!r} holds pictures already (use --overwrite)")
        for picture in present:
            picture.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BagError(f"cannot create --out {str(out)!r}: {err}") from None


def _write(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise BagError(f"cannot write {str(path)!r}")


def _row_aligned(tiles: list[np.ndarray], columns: int) -> list[np.ndarray | None]:
    """``tiles`` followed by empty tiles up to the end of their last row."""
    return [*tiles, *[None] * (-len(tiles) % columns)]


def _image_stamps(
    bag: BagReader, chosen: list[int], stamps: list[int], max_interval_ns: int | None
) -> Callable[[str, int], int | None]:
    """Which source image of a camera belongs to a frame: ``(camera, stamp) → frame stamp``.

    ``chosen`` are the frames drawn (sorted), ``stamps`` every frame of the run.

    A frame's stamp is the latest of its set's source images, so the cameras' images are not
    found by equality with it. A run written with its silhouettes knows each camera's source
    stamp exactly. Otherwise the set's image of a camera is taken to be the camera's image
    nearest the frame stamp, not after it (no image of the set is later), and within the
    synchronizer's max interval; with no max interval set, within half the median gap between
    the run's frames (about a frame period: a nearer image can only be of that capture).
    """
    if "silhouettes" in bag.topics():
        exact: dict[tuple[str, int], int] = {}
        for _, msg in bag.read(["silhouettes"]):
            frame = time_to_ns(msg.header.stamp)
            if frame in chosen:
                for name, source in zip(msg.camera_names, msg.source_stamps, strict=True):
                    exact[(name, time_to_ns(source))] = frame
        return lambda camera, stamp: exact.get((camera, stamp))
    if max_interval_ns is None:
        gaps = np.diff(stamps)
        max_interval_ns = int(np.median(gaps)) // 2 if len(gaps) else 0

    def frame_of(camera: str, stamp: int) -> int | None:
        i = bisect.bisect_left(chosen, stamp)  # the first frame stamped at or after the image
        if i < len(chosen) and chosen[i] - stamp <= max_interval_ns:
            return chosen[i]
        return None

    return frame_of


def _check_same_rig(rig, bag: BagReader, run_bag: Path, input_bag: Path) -> None:
    """Refuse an input bag whose rig is not the run's: its images would be drawn under the
    run's ellipsoids projected through the wrong cameras. (Another capture with the same rig is
    told by its image stamps, once they are read.)"""
    topic = bag.topic_name("rig_calibration")
    if topic is None:
        return  # images only: nothing to compare
    theirs, _, _ = rig_from_msg(next(msg for _, msg in bag.read([topic])))
    ours = {c.name: c for c in rig.cameras}
    for cam in theirs.cameras:
        mine = ours.get(cam.name)
        same = mine is not None and (mine.width, mine.height) == (cam.width, cam.height)
        if same:
            same = all(
                np.allclose(getattr(mine, f), getattr(cam, f), atol=1e-6) for f in ("K", "R", "t")
            )
        if not same:
            raise BagError(
                f"--input {str(input_bag)!r} is not the capture of run {str(run_bag)!r}: its "
                f"camera {cam.name!r} differs from the run's rig_calibration"
            )


def render(
    run_bag: Path,
    input_bag: Path,
    out: Path,
    *,
    frames: int = 4,
    max_interval_ns: int | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Write the pictures; returns the files written, contact sheet last.

    ``overwrite``: replace the pictures of an existing ``out`` (see :func:`_prepare_out`).

    ``max_interval_ns`` is the ingest synchronizer's (``ingest.max_interval_s``; None: no
    limit), used to find each camera's image of a frame (see :func:`_image_stamps`).
    """
    if frames < 1:
        raise ConfigError(f"--frames must be >= 1, got {frames}")
    with BagReader(run_bag) as bag:
        bag.require_topics(["occupancy", "ellipsoids", "joints", "rig_calibration"])
        rig, _, _ = rig_from_msg(next(msg for _, msg in bag.read(["rig_calibration"])))
        stamps = [m.log_time_ns for m in bag.messages(["ellipsoids"])]
        if not stamps:
            raise BagError(f"run {str(run_bag)!r} has no frames")
        chosen = sorted({stamps[int(i)] for i in np.linspace(0, len(stamps) - 1, frames)})
        start_ns = stamps[0]
        grids, ellipsoids, joints, models, part_voxels = {}, {}, {}, {}, {}
        # A run without the model stage (or an older run) still gets the other pictures.
        topics = ["occupancy", "ellipsoids", "joints"]
        topics += [t for t in ("loose_limbed_model", "part_voxels") if t in bag.topics()]
        for m, msg in bag.read(topics):
            if m.log_time_ns in chosen:
                if m.topic == "occupancy":
                    grids[m.log_time_ns] = occupancy_from_msg(msg)
                elif m.topic == "ellipsoids":
                    ellipsoids[m.log_time_ns] = ellipsoids_from_msg(msg)[1]
                elif m.topic == "joints":
                    joints[m.log_time_ns] = joints_from_msg(msg)[1]
                elif m.topic == "part_voxels":
                    part_voxels[m.log_time_ns] = msg
                else:
                    models[m.log_time_ns] = model_from_msg(msg)
        frame_of = _image_stamps(bag, chosen, stamps, max_interval_ns)
    cameras = {c.name: c for c in rig.cameras}
    images: dict[tuple[int, str], np.ndarray] = {}
    # Distance of each kept image to its frame stamp: a nearer image of the camera replaces it.
    distance: dict[tuple[int, str], int] = {}
    with BagReader(input_bag) as bag:
        _check_same_rig(rig, bag, run_bag, input_bag)
        # The bag's own topic names: `ros2 bag record` stores them absolute (/cam00/image_raw).
        camera_of = {
            bag.topic_name(f"{name}/image_raw") or f"{name}/image_raw": name for name in cameras
        }
        for m, msg in bag.read(camera_of):
            stamp = time_to_ns(msg.header.stamp)
            name = camera_of[m.topic]
            frame = frame_of(name, stamp)
            if frame is None or distance.get((frame, name), frame - stamp + 1) <= frame - stamp:
                continue
            pixels = image_to_array(msg)
            images[(frame, name)] = pixels[:, :, ::-1] if msg.encoding == "rgb8" else pixels
            distance[(frame, name)] = frame - stamp
        topics = bag.topics()
        if not images and any(t in topics and topics[t].count for t in camera_of):
            # Another capture with the same rig: its images are of other instants.
            raise BagError(
                f"--input {str(input_bag)!r} is not the capture of run {str(run_bag)!r}: none "
                "of its images is of a frame of the run"
            )
    _prepare_out(out, overwrite)
    written: list[Path] = []
    volumes, model_views, overlays = [], [], []
    for stamp in chosen:
        at = f"t = {(stamp - start_ns) / 1e9:.2f} s"
        volume = draw_volume(grids[stamp], ellipsoids[stamp], joints[stamp])
        path = out / f"volume_{stamp}.png"
        _write(path, volume)
        written.append(path)
        volumes.append(caption(volume, f"{at}: {len(ellipsoids[stamp])} ellipsoids"))
        if stamp in models:
            state = models[stamp]
            voxels = part_voxels.get(stamp)
            if voxels is not None:
                size = grids[stamp].geometry.resolution
                voxels = labelled_voxels_from_cloud(voxels, field="part", voxel_size=size)
            view = draw_model(grids[stamp], state, voxels)
            path = out / f"model_{stamp}.png"
            _write(path, view)
            written.append(path)
            text = f"{at}: model, {len(state.parts)} parts, {len(state.connections)} connections"
            model_views.append(caption(view, text))
        for name, cam in cameras.items():
            if (stamp, name) not in images:
                continue
            overlay = draw_overlay(images[(stamp, name)], cam, ellipsoids[stamp], joints[stamp])
            path = out / f"overlay_{stamp}_{name}.png"
            _write(path, overlay)
            written.append(path)
            if stamp == chosen[len(chosen) // 2]:
                overlays.append(caption(overlay, f"{name}, {at}"))
    path = out / "contact_sheet.png"
    # Rows: the decomposition over time, the model over time, then every camera at mid-run.
    columns = max(len(chosen), 4)
    tiles = [t for group in (volumes, model_views, overlays) for t in _row_aligned(group, columns)]
    _write(path, contact_sheet(tiles, columns=columns))
    written.append(path)
    return written


def run(args: argparse.Namespace) -> int:
    max_interval_s = load_config(args.config).ingest.ingest.max_interval_s
    written = render(
        args.run,
        args.input,
        args.out,
        frames=args.frames,
        max_interval_ns=round(max_interval_s * 1e9) or None,
        overwrite=args.overwrite,
    )
    print(f"{len(written)} pictures in {args.out}; overview: {written[-1]}")
    return 0
