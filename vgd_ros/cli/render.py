"""``vgd render RUN --input BAG --out DIR``: PNG pictures of a run."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from vgd_ros.conversions.camera import image_to_array, rig_from_msg, time_to_ns
from vgd_ros.conversions.grid import occupancy_from_msg
from vgd_ros.conversions.model import model_from_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg, joints_from_msg
from vgd_ros.errors import BagError, ConfigError
from vgd_ros.io.bag import BagReader
from vgd_ros.pictures import caption, contact_sheet, draw_model, draw_overlay, draw_volume

HELP = (
    "draw ellipsoids and joints over the camera images, 3D views of the decomposition and the "
    "Loose-Limbed model, and a contact sheet"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, help="output bag of `vgd run`")
    parser.add_argument("--input", type=Path, required=True, help="the bag `vgd run` read")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNG files")
    parser.add_argument("--frames", type=int, default=4, help="frames to draw, evenly spaced")


def _write(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise BagError(f"cannot write {str(path)!r}")


def _row_aligned(tiles: list[np.ndarray], columns: int) -> list[np.ndarray | None]:
    """``tiles`` followed by empty tiles up to the end of their last row."""
    return [*tiles, *[None] * (-len(tiles) % columns)]


def render(run_bag: Path, input_bag: Path, out: Path, *, frames: int = 4) -> list[Path]:
    """Write the pictures; returns the files written, contact sheet last."""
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
        grids, ellipsoids, joints, models = {}, {}, {}, {}
        # A run without the model stage (or an older run) still gets the other pictures.
        topics = ["occupancy", "ellipsoids", "joints"]
        topics += ["loose_limbed_model"] * ("loose_limbed_model" in bag.topics())
        for m, msg in bag.read(topics):
            if m.log_time_ns in chosen:
                if m.topic == "occupancy":
                    grids[m.log_time_ns] = occupancy_from_msg(msg)
                elif m.topic == "ellipsoids":
                    ellipsoids[m.log_time_ns] = ellipsoids_from_msg(msg)[1]
                elif m.topic == "joints":
                    joints[m.log_time_ns] = joints_from_msg(msg)[1]
                else:
                    models[m.log_time_ns] = model_from_msg(msg)
    cameras = {c.name: c for c in rig.cameras}
    images: dict[tuple[int, str], np.ndarray] = {}
    with BagReader(input_bag) as bag:
        for m, msg in bag.read([f"{name}/image_raw" for name in cameras]):
            stamp = time_to_ns(msg.header.stamp)
            if stamp in chosen:
                pixels = image_to_array(msg)
                images[(stamp, m.topic.split("/")[0])] = (
                    pixels[:, :, ::-1] if msg.encoding == "rgb8" else pixels
                )
    out.mkdir(parents=True, exist_ok=True)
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
            view = draw_model(grids[stamp], state)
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
    written = render(args.run, args.input, args.out, frames=args.frames)
    print(f"{len(written)} pictures in {args.out}; overview: {written[-1]}")
    return 0
