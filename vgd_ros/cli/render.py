"""``vgd render RUN --input BAG --out DIR``: PNG pictures of a run."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from vgd_ros.conversions.camera import image_to_array, rig_from_msg, time_to_ns
from vgd_ros.conversions.grid import occupancy_from_msg
from vgd_ros.conversions.parts import ellipsoids_from_msg, joints_from_msg
from vgd_ros.errors import BagError
from vgd_ros.io.bag import BagReader
from vgd_ros.pictures import contact_sheet, draw_overlay, draw_volume

HELP = "draw ellipsoids and joints over the camera images, a 3D view and a contact sheet"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, help="output bag of `vgd run`")
    parser.add_argument("--input", type=Path, required=True, help="the bag `vgd run` read")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNG files")
    parser.add_argument("--frames", type=int, default=3, help="frames to draw, evenly spaced")


def _write(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise BagError(f"cannot write {str(path)!r}")


def render(run_bag: Path, input_bag: Path, out: Path, *, frames: int = 3) -> list[Path]:
    """Write the pictures; returns the files written, contact sheet last."""
    with BagReader(run_bag) as bag:
        bag.require_topics(["occupancy", "ellipsoids", "joints", "rig_calibration"])
        rig, _, _ = rig_from_msg(next(msg for _, msg in bag.read(["rig_calibration"])))
        stamps = [m.log_time_ns for m in bag.messages(["ellipsoids"])]
        if not stamps:
            raise BagError(f"run {str(run_bag)!r} has no frames")
        chosen = sorted({stamps[int(i)] for i in np.linspace(0, len(stamps) - 1, frames)})
        grids, ellipsoids, joints = {}, {}, {}
        for m, msg in bag.read(["occupancy", "ellipsoids", "joints"]):
            if m.log_time_ns in chosen:
                if m.topic == "occupancy":
                    grids[m.log_time_ns] = occupancy_from_msg(msg)
                elif m.topic == "ellipsoids":
                    ellipsoids[m.log_time_ns] = ellipsoids_from_msg(msg)[1]
                else:
                    joints[m.log_time_ns] = joints_from_msg(msg)[1]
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
    sheet = []
    for stamp in chosen:
        volume = draw_volume(grids[stamp], ellipsoids[stamp], joints[stamp])
        path = out / f"volume_{stamp}.png"
        _write(path, volume)
        written.append(path)
        sheet.append(volume)
        for name, cam in cameras.items():
            if (stamp, name) not in images:
                continue
            overlay = draw_overlay(images[(stamp, name)], cam, ellipsoids[stamp], joints[stamp])
            path = out / f"overlay_{stamp}_{name}.png"
            _write(path, overlay)
            written.append(path)
            if stamp == chosen[len(chosen) // 2]:
                sheet.append(overlay)
    path = out / "contact_sheet.png"
    _write(path, contact_sheet(sheet))
    written.append(path)
    return written


def run(args: argparse.Namespace) -> int:
    written = render(args.run, args.input, args.out, frames=args.frames)
    print(f"{len(written)} pictures in {args.out}; overview: {written[-1]}")
    return 0
