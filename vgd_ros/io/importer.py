"""Importing a folder of calibrated multi-view images into a bag (``vgd import``).

Layouts (docs/import.md shows each with an example)::

    DIR/<camera>/<frame>.<ext>   one folder per camera; files of different cameras with the
                                 same stem are one instant, instants in natural order of the
                                 stems; <camera>/background/<frame>.<ext> optional frames of the
                                 empty scene (written first)
    DIR/<image>.<ext>            flat: one image per camera, named by the calibration list
                                 (``dancer0001.pbm`` + its 12 numbers of P), one instant

with the calibration (:mod:`vgd_ros.io.calibration_files`: a list, a dome file, camera YAML) in
``DIR/calibration.txt``, ``DIR/calibration/``, the one ``*.txt`` file of DIR, or ``calibration``.
A dome file's camera ``cam03`` reads the folder ``cam03``, else the one folder whose name holds
the number 3 (``c3``, ``03``, ``camera_3``). Images: png, jpg, jpeg, pbm, pgm, ppm, bmp, tif, tiff.

Images are colour frames (written as bgr8; grey ones as mono8) or silhouettes (written as mono8,
0 = background, 255 = foreground, grey = probability × 255). They are taken as silhouettes when
every image is grey with at least :data:`SILHOUETTE_EXTREME_FRACTION` of its pixels black or
white (masks, anti-aliased ones included) or holds only 0 and 1, unless ``silhouettes`` says;
``RigCalibration.image_kind`` records which, and the import says which and why.

Before writing, every camera is judged by name: a listed image missing, a camera that lacks
images the others have (a warning: those instants are fused without it), and for silhouettes one
that sees none of the other cameras' hull or sees it mostly outside its silhouette (a typo in P,
a flipped axis: an error naming it, ``exclude_cameras`` goes on without it). The lengths are
scaled to metres and the world turned z up as asked, and the calibration written is in that
world. Stamps start at :data:`~vgd_ros.core.synthetic.EPOCH_NS` and step by 1 / fps;
``background_until`` is the stamp of the first non-background frame (0 without background
frames).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from sensor_msgs.msg import Image
from vgd_msgs.msg import RigCalibration

from vgd_ros.config import FusionSettings
from vgd_ros.conversions.camera import array_to_image, camera_info, rig_to_msg
from vgd_ros.core.fusion.hull import judge_cameras, locate_and_carve, looked_at_point
from vgd_ros.core.synthetic.render import EPOCH_NS
from vgd_ros.core.types import Rig
from vgd_ros.errors import ConfigError, DatasetError
from vgd_ros.io.bag import QOS_LATCHED, QOS_SENSOR, BagWriter
from vgd_ros.io.calibration_files import (
    IMAGE_EXTENSIONS,
    Calibration,
    read_calibration,
    rig_of,
    to_world,
)

__all__ = ["SILHOUETTE_EXTREME_FRACTION", "ImportResult", "import_dataset"]

#: Fraction of a grey image's pixels at 0 or 255 from which it is a mask, not a camera frame.
SILHOUETTE_EXTREME_FRACTION = 0.9

#: Instants whose silhouettes judge the cameras and locate the subject (evenly spread).
JUDGED_INSTANTS = 5

#: Fraction of the subject's box inside the default grid below which `vgd bounds` is suggested.
MIN_BOX_INSIDE = 0.9


@dataclass(frozen=True)
class ImportResult:
    """What an import wrote and decided.

    Attributes:
        path: the bag written.
        notes: one line each: the images' kind and why, repairs, missing images, the world.
        subject_box: (lo, hi) of the subject's coarse hull in the written world, metres, when
            the images are silhouettes; else None.
        outside_default_grid: the subject (or the point the cameras look at) lies mostly outside
            the default grid bounds: ``vgd bounds`` finds them.
    """

    path: Path
    notes: tuple[str, ...]
    subject_box: tuple[np.ndarray, np.ndarray] | None
    outside_default_grid: bool


def _natural(name: str) -> list[object]:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def _images(folder: Path) -> dict[str, Path]:
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
    return {p.stem: p for p in sorted(files, key=lambda p: _natural(p.stem))}


def _load(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise DatasetError(f"cannot read image {str(path)!r} (unreadable or not an image)")
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise DatasetError(f"image {str(path)!r} has unsupported pixel type {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    return image


def _grey(image: np.ndarray) -> np.ndarray | None:
    """The single channel of a grey image (2-D, or 3 equal channels), else None."""
    if image.ndim == 2:
        return image
    if np.array_equal(image[:, :, 0], image[:, :, 1]) and np.array_equal(
        image[:, :, 0], image[:, :, 2]
    ):
        return image[:, :, 0]
    return None


def _find_calibration(root: Path, notes: list[str]) -> Path:
    for candidate in (root / "calibration.txt", root / "calibration"):
        if candidate.exists():
            return candidate
    texts = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() == ".txt")
    if len(texts) == 1:
        notes.append(f"calibration: {texts[0].name} (the one .txt file of the folder)")
        return texts[0]
    found = f" ({', '.join(p.name for p in texts)}: pass one with --calibration)" if texts else ""
    raise DatasetError(
        f"dataset {str(root)!r} has no calibration.txt, calibration/ folder or single .txt "
        f"file{found}"
    )


def _number(name: str) -> int | None:
    digits = re.findall(r"\d+", name)
    return int(digits[0]) if len(digits) == 1 else None


def _camera_folder(
    name: str, layout: str, folders: dict[str, Path], taken: set[str]
) -> Path | None:
    if name in folders:
        return folders[name]
    if layout != "dome" or _number(name) is None:
        return None
    matches = [f for f in folders if f not in taken and _number(f) == _number(name)]
    if len(matches) > 1:
        raise DatasetError(
            f"dome camera {name!r} could be any of the folders {sorted(matches)}: rename all "
            f"but one, or name the folder {name!r}"
        )
    return folders[matches[0]] if matches else None


def _sources(
    root: Path, cal_path: Path, cal: Calibration, names: list[str], notes: list[str]
) -> tuple[dict[str, dict[str, Path]], dict[str, dict[str, Path]]]:
    """Each camera's frames (stem → file) and background frames, checked against the list."""
    folders = {
        p.name: p
        for p in root.iterdir()
        if p.is_dir() and p.resolve() != cal_path.resolve() and _images(p)
    }
    # The folders of excluded cameras are left alone.
    for name in cal.cameras:
        folder = None if name in names else _camera_folder(name, cal.layout, folders, set())
        if folder is not None:
            del folders[folder.name]
    frames: dict[str, dict[str, Path]] = {}
    used: dict[str, str] = {}
    for name in names:
        cam = cal.cameras[name]
        folder = _camera_folder(name, cal.layout, folders, set(used))
        if folder is None and cam.image:
            image = root / cam.image
            if not image.is_file() and (cal_path.parent / cam.image).is_file():
                image = cal_path.parent / cam.image
            if not image.is_file():
                raise DatasetError(
                    f"{cam.source}: camera {name!r}: image {cam.image!r} does not exist in "
                    f"{str(root)!r}: restore it, or go on without it: --exclude-camera {name}"
                )
            frames[name] = {"0": image}
            continue
        if folder is None:
            raise DatasetError(
                f"{cam.source}: camera {name!r} has no image folder "
                f"{str(root / name)!r} (or it holds no image)"
            )
        used[folder.name] = name
        frames[name] = _images(folder)
    renamed = [f"{name} <- {folder}" for folder, name in used.items() if folder != name]
    if renamed:
        shown = ", ".join(renamed[:3]) + (", ..." if len(renamed) > 3 else "")
        notes.append(f"dome cameras read the folders of their number: {shown}")
    flat = {n for n, f in frames.items() if set(f) == {"0"} and cal.cameras[n].image}
    for folder in folders:
        if folder not in used and not flat:
            raise DatasetError(
                f"image folder {str(folders[folder])!r}: camera {folder!r} is not in "
                f"calibration {str(cal_path)!r}"
            )
    stems = {n: set(f) for n, f in frames.items() if f}
    for n, own in stems.items():
        others = set().union(*(s for m, s in stems.items() if m != n))
        if others and not own & others:
            # Its every instant would hold its image alone: it could never be fused.
            raise DatasetError(
                f"camera {n!r}'s image names share none with the other cameras' "
                f"({n}/{next(iter(own))!r}, ...): the images of one instant are the files of "
                "the same name (stem) in every camera folder, e.g. 000.png"
            )
    instants = set().union(*stems.values())
    for n in names:
        missing = sorted(instants - stems[n], key=_natural)
        if missing:
            shown = ", ".join(missing[:3]) + (", ..." if len(missing) > 3 else "")
            notes.append(
                f"warning: camera {n!r} has no image for {len(missing)} of {len(instants)} "
                f"instants ({shown}): they are fused without it (--exclude-camera {n} leaves "
                "it out everywhere)"
            )
    backgrounds = {}
    for n in names:
        folder = root / used[n] / "background" if n in used else None
        backgrounds[n] = _images(folder) if folder is not None and folder.is_dir() else {}
    return frames, backgrounds


def _classify(
    extremes: int, pixels: int, zero_one: bool, colour: str, silhouettes: bool | None
) -> tuple[bool, str]:
    """(silhouettes?, the one line that says why, with the flag that overrides it)."""
    fraction = extremes / pixels if pixels else 0.0
    if colour:
        detected, why = False, f"camera frames: colour images ({colour})"
    elif zero_one:
        detected, why = True, "silhouettes: grey images holding only 0 and 1"
    elif fraction >= SILHOUETTE_EXTREME_FRACTION:
        detected = True
        why = f"silhouettes: grey images, {100 * fraction:.1f} % of pixels at 0 or 255 (masks"
        why += ")" if fraction == 1 else ", grey levels taken as probabilities)"
    else:
        detected = False
        why = (
            f"camera frames: grey images with only {100 * fraction:.1f} % of pixels at 0 or "
            f"255 (masks have at least {100 * SILHOUETTE_EXTREME_FRACTION:.0f} %)"
        )
    if silhouettes is None:
        flag = "--no-silhouettes" if detected else "--silhouettes"
        return detected, f"images: {why}; {flag} if they are not"
    told = "silhouettes" if silhouettes else "camera frames"
    return silhouettes, f"images: {told} as told (detected {why})"


def _judge(rig: Rig, masks: list[dict[str, np.ndarray]]) -> None:
    verdicts = [v for v in judge_cameras(rig, masks) if v.problem]
    if not verdicts:
        return
    worst = verdicts[0]
    others = [v.name for v in verdicts[1:]]
    also = f" (also {', '.join(repr(n) for n in others)})" if others else ""
    if worst.problem == "sees-none":
        where = "behind it" if worst.behind_fraction > 0.5 else "outside its image"
        what = (
            f"sees none of the subject: the other cameras' hull lies {where} (turned away, or "
            "a wrong calibration?)"
        )
    else:
        what = (
            f"{100 * worst.outside_fraction:.0f} % of the other cameras' hull projects outside "
            "its silhouettes (a typo in its calibration, a flipped image axis, the wrong "
            "images?)"
        )
    raise DatasetError(
        f"camera {worst.name!r} {what}{also}: --exclude-camera {worst.name} goes on without it "
        "(--no-check-cameras imports as it is)"
    )


def _judge_aim(rig: Rig) -> None:
    """Without silhouettes: every camera must see the point the others' optical axes meet at."""
    if len(rig.cameras) < 3:
        return
    point = looked_at_point(rig)
    if point is None:
        return
    for cam in rig.cameras:
        uv, depth = cam.project(point[None, :])
        u, v = uv[0]
        if depth[0] > 0 and 0 <= u < cam.width and 0 <= v < cam.height:
            continue
        where = "behind it" if depth[0] <= 0 else f"at pixel ({u:.0f}, {v:.0f}), outside its image"
        raise DatasetError(
            f"camera {cam.name!r} does not look where the others do: the point their optical "
            f"axes meet, {np.round(point, 3).tolist()}, lies {where} (turned away, or a wrong "
            f"calibration?): --exclude-camera {cam.name} goes on without it "
            "(--no-check-cameras imports as it is)"
        )


def _default_box() -> tuple[np.ndarray, np.ndarray]:
    fusion = FusionSettings()
    return np.array(fusion.grid_min), np.array(fusion.grid_max)


def _inside_fraction(lo: np.ndarray, hi: np.ndarray) -> float:
    dlo, dhi = _default_box()
    overlap = np.clip(np.minimum(hi, dhi) - np.maximum(lo, dlo), 0.0, None)
    return float(np.prod(overlap) / np.prod(hi - lo))


def import_dataset(
    directory: Path | str,
    out: Path | str,
    *,
    fps: float = 30.0,
    silhouettes: bool | None = None,
    calibration: Path | str | None = None,
    scale: float = 1.0,
    up_axis: str | None = None,
    world_transform: Sequence[float] | None = None,
    exclude_cameras: Sequence[str] = (),
    check_cameras: bool = True,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> ImportResult:
    """Write a folder of calibrated multi-view images as a bag (layouts: module docstring).

    Args:
        directory: the dataset folder.
        out: the bag folder to create.
        fps: frame rate the frames were captured at, frames per second.
        silhouettes: the images are silhouettes (True), frames (False), or detect (None).
        calibration: a calibration file or YAML folder (default: found in ``directory``).
        scale: metres per length unit of the calibration (0.1: decimetres, 0.001: mm).
        up_axis: the calibration world's axis that points up (``"-y"``), turned to +z.
        world_transform: 12 numbers (R row-major, t in metres): ``X' = R X + t`` after scaling.
        exclude_cameras: cameras to leave out.
        check_cameras: judge every camera by the others' hull (silhouettes).
        overwrite: replace an existing ``out``.
        progress: called as ``progress(done, total)`` after each instant written.

    Raises:
        DatasetError: missing folder/camera/file, unreadable image, size mismatch, a camera
            the others' hull disagrees with.
        CalibrationError: a calibration matrix that is not a camera.
        ConfigError: a bad scale, up axis or world transform.
        BagError: ``out`` exists and ``overwrite`` is false.
    """
    root = Path(directory)
    if root.is_file():
        raise DatasetError(f"dataset folder {str(root)!r} is a file, not a folder")
    if not root.is_dir():
        raise DatasetError(f"dataset folder {str(root)!r} does not exist")
    if not (fps > 0 and np.isfinite(fps)):
        raise ConfigError(f"fps must be positive, got {fps!r}")
    notes: list[str] = []
    cal_path = Path(calibration) if calibration is not None else _find_calibration(root, notes)
    cal = read_calibration(cal_path)
    notes.extend(f"calibration: {note}" for note in cal.notes)
    unknown = [n for n in exclude_cameras if n not in cal.cameras]
    if unknown:
        raise DatasetError(
            f"--exclude-camera {unknown[0]}: no such camera in {str(cal_path)!r} (cameras: "
            f"{', '.join(list(cal.cameras)[:8])}{', ...' if len(cal.cameras) > 8 else ''})"
        )
    names = sorted((n for n in cal.cameras if n not in exclude_cameras), key=_natural)
    if not names:
        raise DatasetError("every camera is excluded: nothing to import")
    frames, backgrounds = _sources(root, cal_path, cal, names, notes)
    instants = sorted({s for f in frames.values() for s in f}, key=_natural)
    step = max(1, -(-len(instants) // JUDGED_INSTANTS))
    judged = set(instants[::step])

    # First pass: read and check every image before writing anything.
    sizes: dict[str, tuple[int, int]] = {}
    extremes = pixels = 0
    zero_one, colour = True, ""
    samples: dict[str, dict[str, np.ndarray]] = {}
    for n in names:
        expected, origin = cal.cameras[n].size, cal.cameras[n].source
        for stem, path in [*((None, p) for p in backgrounds[n].values()), *frames[n].items()]:
            image = _load(path)
            size = (image.shape[1], image.shape[0])
            if expected is None:
                expected, origin = size, f"the first image of camera {n!r}"
            if size != expected:
                raise DatasetError(
                    f"image {str(path)!r} is {size[0]}x{size[1]} but "
                    f"{origin} says {expected[0]}x{expected[1]}"
                )
            if stem is None:
                continue
            grey = _grey(image)
            if grey is None:
                colour = colour or f"{path.parent.name}/{path.name}"
                continue
            extremes += int(np.count_nonzero((grey == 0) | (grey == 255)))
            pixels += grey.size
            zero_one = zero_one and bool(np.all(grey <= 1))
            if stem in judged:
                samples.setdefault(stem, {})[n] = grey
        sizes[n] = expected
    as_silhouettes, why = _classify(extremes, pixels, zero_one, colour, silhouettes)
    notes.insert(0, why)

    cameras, said = to_world(
        {n: cal.cameras[n] for n in names},
        scale=scale,
        up_axis=up_axis,
        world_transform=world_transform,
    )
    notes.extend(said)
    rig = rig_of(cameras, sizes=sizes)
    masks = []
    if as_silhouettes:
        level = 1 if zero_one else 128
        masks = [{n: g >= level for n, g in s.items()} for _, s in sorted(samples.items())]
    if check_cameras and masks:
        _judge(rig, masks)
    elif check_cameras:
        _judge_aim(rig)
    subject_box, outside = _subject(rig, masks)

    n_background = max((len(b) for b in backgrounds.values()), default=0)
    path = Path(out)
    _write(path, rig, frames, backgrounds, instants, n_background, as_silhouettes, fps,
           overwrite, progress)  # fmt: skip
    return ImportResult(path, tuple(notes), subject_box, outside)


def _subject(
    rig: Rig, masks: list[dict[str, np.ndarray]]
) -> tuple[tuple[np.ndarray, np.ndarray] | None, bool]:
    """The subject's box (silhouettes) and whether it, or the point the cameras look at, lies
    mostly outside the default grid."""
    boxes = [
        b
        for b in (locate_and_carve(rig, m, tolerance=0) or locate_and_carve(rig, m) for m in masks)
        if b is not None
    ]
    if boxes:
        lo = np.min([b.lo for b in boxes], axis=0)
        hi = np.max([b.hi for b in boxes], axis=0)
        return (lo, hi), _inside_fraction(lo, hi) < MIN_BOX_INSIDE
    point = looked_at_point(rig)
    if point is None:
        return None, False
    dlo, dhi = _default_box()
    return None, not bool(np.all((point >= dlo) & (point <= dhi)))


def _write(
    path: Path,
    rig: Rig,
    frames: dict[str, dict[str, Path]],
    backgrounds: dict[str, dict[str, Path]],
    instants: list[str],
    n_background: int,
    as_silhouettes: bool,
    fps: float,
    overwrite: bool,
    progress: Callable[[int, int], None] | None,
) -> None:
    names = rig.names

    def stamp(i: int) -> int:
        return EPOCH_NS + round(i * 1e9 / fps)

    total = n_background + len(instants)
    kind = (
        RigCalibration.IMAGE_KIND_SILHOUETTES
        if as_silhouettes
        else RigCalibration.IMAGE_KIND_FRAMES
    )
    with BagWriter(path, overwrite=overwrite) as bag:
        bag.add_topic("rig_calibration", "vgd_msgs/msg/RigCalibration", QOS_LATCHED)
        for n in names:
            bag.add_topic(f"{n}/image_raw", "sensor_msgs/msg/Image", QOS_SENSOR)
            bag.add_topic(f"{n}/camera_info", "sensor_msgs/msg/CameraInfo", QOS_SENSOR)
        bag.write(
            "rig_calibration",
            stamp(0),
            rig_to_msg(
                rig,
                stamp_ns=stamp(0),
                image_kind=kind,
                background_until_ns=stamp(n_background) if n_background else 0,
            ),
        )
        schedule = [
            (i, {n: list(backgrounds[n].values())[i] for n in names if i < len(backgrounds[n])})
            for i in range(n_background)
        ]
        schedule += [
            (n_background + j, {n: frames[n][s] for n in names if s in frames[n]})
            for j, s in enumerate(instants)
        ]
        for done, (index, files) in enumerate(schedule, start=1):
            for cam in rig.cameras:
                if cam.name not in files:
                    continue
                msg = _image_msg(
                    _load(files[cam.name]), as_silhouettes, stamp(index), f"{cam.name}_optical"
                )
                bag.write(f"{cam.name}/image_raw", stamp(index), msg)
                bag.write(
                    f"{cam.name}/camera_info",
                    stamp(index),
                    camera_info(cam, stamp_ns=stamp(index)),
                )
            if progress is not None:
                progress(done, total)


def _image_msg(image: np.ndarray, silhouettes: bool, stamp_ns: int, frame_id: str) -> Image:
    if silhouettes:
        grey = _grey(image)
        if grey is None:
            grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if grey.max(initial=0) <= 1:
            grey = grey * np.uint8(255)  # 0/1 masks
        return array_to_image(grey, encoding="mono8", stamp_ns=stamp_ns, frame_id=frame_id)
    if image.ndim == 2:
        return array_to_image(image, encoding="mono8", stamp_ns=stamp_ns, frame_id=frame_id)
    return array_to_image(image, encoding="bgr8", stamp_ns=stamp_ns, frame_id=frame_id)
