"""Importing a folder of calibrated multi-view images into a bag (``vgd import``).

Folder layout::

    DIR/
      calibration.txt              one line per camera (or pass another file as ``calibration``)
      calibration/<camera>.yaml    ... or one OpenCV / ROS camera YAML per camera
      <camera>/<frame>.<ext>       the frames (png, jpg, jpeg, pbm, pgm, ppm, bmp, tif, tiff);
                                   files of different cameras with the same stem are one instant,
                                   instants in natural order of the stems
      <camera>/background/<frame>.<ext>   optional frames of the empty scene (written first)

Calibration list (``calibration.txt``): ``#`` starts a comment; an optional first line holding a
single integer (the image count of the Middlebury multi-view files) is skipped; every other line
is ``NAME`` followed by either 12 numbers (the 3×4 projection matrix P = K [R | t], row-major) or
21 numbers (K row-major 9, R row-major 9, t 3, as in the Middlebury ``*_par.txt`` files),
optionally followed by the image width and height. ``NAME`` is the camera folder; an image file
extension on it is dropped (``cam00.png`` → ``cam00``). P is decomposed by RQ into K (positive
diagonal, K[2,2] = 1), R (det +1) and t.

Camera YAML (``calibration/<camera>.yaml``; ROS ``camera_calibration`` files and OpenCV
``FileStorage`` files with ``!!opencv-matrix`` both work): ``camera_matrix`` (3×3),
``distortion_coefficients`` (optional), ``distortion_model`` (optional, default ``plumb_bob``),
``image_width``/``image_height`` (optional), and the extrinsics ``rotation_matrix`` (3×3) and
``translation_vector`` (3, metres), mapping a world point X to the camera's optical frame as
``R X + t``. Matrices are ``{rows, cols, data}`` mappings or nested lists.

Images may be colour frames (written as bgr8; grey ones as mono8) or silhouettes (written as
mono8, 0 = background, 255 = foreground, grey = probability × 255). Silhouettes are detected
when every frame is grey with only the values 0 and 255 (or 0 and 1), unless ``silhouettes`` is
given; ``RigCalibration.image_kind`` records which. Stamps start at
:data:`~vgd_ros.core.synthetic.EPOCH_NS` and step by 1 / fps; ``background_until`` is the stamp of
the first non-background frame (0 without background frames).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.linalg
import yaml
from sensor_msgs.msg import Image
from vgd_msgs.msg import RigCalibration

from vgd_ros.conversions.camera import array_to_image, camera_info, check_distortion, rig_to_msg
from vgd_ros.core.synthetic.render import EPOCH_NS
from vgd_ros.core.types import CameraModel, Rig
from vgd_ros.errors import CalibrationError, ConfigError, DatasetError
from vgd_ros.io.bag import QOS_LATCHED, QOS_SENSOR, BagWriter

__all__ = [
    "IMAGE_EXTENSIONS",
    "CameraCalibration",
    "decompose_projection",
    "import_dataset",
    "read_calibration",
]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".pbm", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class CameraCalibration:
    """One camera as read from a calibration file.

    Attributes:
        name: camera (folder) name.
        K: (3, 3) intrinsics, pixels, K[2, 2] = 1.
        D: distortion coefficients (may be empty).
        distortion_model: e.g. ``"plumb_bob"``, ``""`` for none.
        R: (3, 3) world → optical rotation.
        t: (3,) world → optical translation, metres.
        size: (width, height) if the file gives it, else None.
        source: where it was read (``file:line``), for error messages.
    """

    name: str
    K: np.ndarray
    D: np.ndarray
    distortion_model: str
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int] | None
    source: str


def decompose_projection(
    P: np.ndarray, *, where: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K, R, t of a 3×4 projection matrix ``P ~ K [R | t]``.

    Args:
        P: (3, 4) projection matrix (any non-zero scale, either sign).
        where: the file/line/camera the matrix comes from, named in errors.

    Returns:
        ``(K, R, t)``: K upper triangular with a positive diagonal and K[2, 2] = 1, R a rotation
        (det +1), t in the units of P's world.

    Raises:
        CalibrationError: a non-finite matrix, or one whose left 3×3 block has rank < 3.
    """
    P = np.asarray(P, dtype=float).reshape(3, 4)
    if not np.all(np.isfinite(P)):
        raise CalibrationError(f"{where}: P {P.ravel().tolist()} has non-finite values")
    M = P[:, :3]
    rank = int(np.linalg.matrix_rank(M, tol=1e-12 * max(1.0, float(np.abs(M).max()))))
    if rank < 3:
        raise CalibrationError(
            f"{where}: P {P.ravel().tolist()} is not a camera (left 3x3 block has rank {rank})"
        )
    if np.linalg.det(M) < 0:
        P = -P  # the same camera; makes det R = +1 below
        M = P[:, :3]
    K, R = scipy.linalg.rq(M)
    signs = np.diag(np.sign(np.diag(K)))
    K, R = K @ signs, signs @ R
    t = np.linalg.solve(K, P[:, 3])
    K = K / K[2, 2]
    K[1, 0] = K[2, 0] = K[2, 1] = 0.0
    K[2, 2] = 1.0
    return K, R, t


def _check_camera(name: str, K: np.ndarray, R: np.ndarray, t: np.ndarray, where: str) -> None:
    for label, value in (("K", K), ("R", R), ("t", t)):
        if not np.all(np.isfinite(value)):
            raise CalibrationError(
                f"{where}: {label} {value.ravel().tolist()} of camera "
                f"{name!r} has non-finite values"
            )
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(
            f"{where}: K of camera {name!r} has focal lengths "
            f"({float(K[0, 0])!r}, {float(K[1, 1])!r}): both must be > 0"
        )
    if np.linalg.matrix_rank(K) < 3:
        raise CalibrationError(f"{where}: K {K.ravel().tolist()} of camera {name!r} is singular")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise CalibrationError(
            f"{where}: R {R.ravel().tolist()} of camera {name!r} is not a "
            "rotation (orthonormal, det +1)"
        )


def _stem(token: str) -> str:
    p = Path(token)
    return p.stem if p.suffix.lower() in IMAGE_EXTENSIONS else token


def _read_list(path: Path) -> dict[str, CameraCalibration]:
    cameras: dict[str, CameraCalibration] = {}
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"cannot read calibration {str(path)!r}: {err}") from None
    first = True
    for number, raw in enumerate(lines, start=1):
        tokens = raw.split("#", 1)[0].split()
        if not tokens:
            continue
        if first and len(tokens) == 1 and tokens[0].isdigit():
            first = False
            continue  # Middlebury image count
        first = False
        where = f"{path}:{number}"
        name, values = _stem(tokens[0]), tokens[1:]
        try:
            numbers = np.array([float(v) for v in values])
        except ValueError:
            bad = next(v for v in values if not _is_float(v))
            raise DatasetError(f"{where}: camera {name!r}: {bad!r} is not a number") from None
        size = None
        if len(numbers) in (14, 23):
            w, h = numbers[-2:]
            if w != int(w) or h != int(h) or w < 1 or h < 1:
                raise DatasetError(
                    f"{where}: camera {name!r}: image size {float(w)!r} x {float(h)!r} invalid"
                )
            size, numbers = (int(w), int(h)), numbers[:-2]
        if len(numbers) == 12:
            K, R, t = decompose_projection(numbers.reshape(3, 4), where=f"{where} ({name!r})")
        elif len(numbers) == 21:
            K = numbers[:9].reshape(3, 3).copy()
            R, t = numbers[9:18].reshape(3, 3), numbers[18:21]
            if np.isfinite(K[2, 2]) and K[2, 2] > 0:
                K = K / K[2, 2]
            _check_camera(name, K, R, t, where)
        else:
            raise DatasetError(
                f"{where}: camera {name!r} has {len(values)} numbers; expected 12 (P), 21 "
                "(K R t), or either followed by width and height"
            )
        if name in cameras:
            raise DatasetError(f"{where}: camera {name!r} is listed twice")
        cameras[name] = CameraCalibration(name, K, np.zeros(0), "", R, t, size, where)
    if not cameras:
        raise DatasetError(f"calibration {str(path)!r} lists no camera")
    return cameras


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


class _OpenCVLoader(yaml.SafeLoader):
    """PyYAML loader that accepts OpenCV FileStorage's ``!!opencv-matrix`` tags."""


_OpenCVLoader.add_constructor(
    "tag:yaml.org,2002:opencv-matrix",
    lambda loader, node: loader.construct_mapping(node, deep=True),
)


def _matrix(doc: dict, key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    if key not in doc:
        raise DatasetError(f"{where}: key {key!r} is missing")
    value = doc[key]
    data = value.get("data") if isinstance(value, dict) else value
    try:
        array = np.array(data, dtype=float)
    except (TypeError, ValueError):
        raise DatasetError(f"{where}: {key} {value!r} is not a numeric matrix") from None
    if shape and array.size != int(np.prod(shape)):
        raise DatasetError(f"{where}: {key} has {array.size} values, expected {np.prod(shape)}")
    return array.reshape(shape) if shape else array.ravel()


def _read_yaml(path: Path) -> CameraCalibration:
    where = str(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"cannot read calibration {where!r}: {err}") from None
    if text.startswith("%YAML:1.0"):
        text = text.split("\n", 1)[1] if "\n" in text else ""  # PyYAML rejects the 1.0 header
    try:
        doc = yaml.load(text, Loader=_OpenCVLoader)
    except yaml.YAMLError as err:
        raise DatasetError(f"{where}: not valid YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{where}: expected a mapping of calibration keys")
    name = str(doc.get("camera_name") or path.stem)
    K = _matrix(doc, "camera_matrix", (3, 3), where)
    R = _matrix(doc, "rotation_matrix", (3, 3), where)
    t = _matrix(doc, "translation_vector", (3,), where)
    has_d = "distortion_coefficients" in doc
    D = _matrix(doc, "distortion_coefficients", (), where) if has_d else np.zeros(0)
    if np.isfinite(K[2, 2]) and K[2, 2] > 0:
        K = K / K[2, 2]
    _check_camera(name, K, R, t, where)
    if not np.all(np.isfinite(D)):
        raise CalibrationError(f"{where}: distortion_coefficients {D.tolist()} not finite")
    D = D if np.any(D) else np.zeros(0)
    size = None
    if "image_width" in doc or "image_height" in doc:
        try:
            size = (int(doc["image_width"]), int(doc["image_height"]))
        except (KeyError, TypeError, ValueError):
            raise DatasetError(
                f"{where}: image_width {doc.get('image_width')!r} / image_height "
                f"{doc.get('image_height')!r} invalid"
            ) from None
    # OpenCV files name no model: 5 coefficients or fewer are plumb_bob, up to 8 rational.
    default = "plumb_bob" if D.size <= 5 else "rational_polynomial"
    model = str(doc.get("distortion_model") or default) if D.size else ""
    check_distortion(where, model, D)
    return CameraCalibration(name, K, D, model, R, t, size, where)


def read_calibration(path: Path | str) -> dict[str, CameraCalibration]:
    """Cameras of a calibration list file or of a folder of per-camera YAML files, by name.

    Raises:
        DatasetError: an unreadable or malformed file (naming the file, line and value).
        CalibrationError: a matrix that is not a camera.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".yaml", ".yml"))
        if not files:
            raise DatasetError(f"calibration folder {str(path)!r} has no .yaml file")
        cameras: dict[str, CameraCalibration] = {}
        for f in files:
            cam = _read_yaml(f)
            if cam.name in cameras:
                raise DatasetError(f"{f}: camera {cam.name!r} also in {cameras[cam.name].source}")
            cameras[cam.name] = cam
        return cameras
    if not path.is_file():
        raise DatasetError(f"calibration {str(path)!r} does not exist")
    if path.suffix.lower() in (".yaml", ".yml"):
        cam = _read_yaml(path)
        return {cam.name: cam}
    return _read_list(path)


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


def import_dataset(
    directory: Path | str,
    out: Path | str,
    *,
    fps: float = 30.0,
    silhouettes: bool | None = None,
    calibration: Path | str | None = None,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write a folder of calibrated multi-view images as a bag (layout: module docstring).

    Args:
        directory: the dataset folder.
        out: the bag folder to create.
        fps: frame rate the frames were captured at, frames per second.
        silhouettes: the images are silhouettes (True), frames (False), or detect (None).
        calibration: a calibration file or YAML folder (default: ``DIR/calibration.txt``, else
            ``DIR/calibration/``).
        overwrite: replace an existing ``out``.
        progress: called as ``progress(done, total)`` after each instant written.

    Returns:
        ``out`` as a Path.

    Raises:
        DatasetError: missing folder/camera/file, unreadable image, size mismatch.
        CalibrationError: a calibration matrix that is not a camera.
        BagError: ``out`` exists and ``overwrite`` is false.
    """
    root = Path(directory)
    if root.is_file():
        raise DatasetError(f"dataset folder {str(root)!r} is a file, not a folder")
    if not root.is_dir():
        raise DatasetError(f"dataset folder {str(root)!r} does not exist")
    if not (fps > 0 and np.isfinite(fps)):
        raise ConfigError(f"fps must be positive, got {fps!r}")
    if calibration is None:
        for candidate in (root / "calibration.txt", root / "calibration"):
            if candidate.exists():
                calibration = candidate
                break
        else:
            raise DatasetError(
                f"dataset {str(root)!r} has neither calibration.txt nor a calibration/ folder"
            )
    cal = read_calibration(calibration)
    cal_path = Path(calibration)
    folders = {
        p.name: p
        for p in root.iterdir()
        if p.is_dir() and p.resolve() != cal_path.resolve() and _images(p)
    }
    for name, cam in cal.items():
        if name not in folders:
            raise DatasetError(
                f"{cam.source}: camera {name!r} has no image folder "
                f"{str(root / name)!r} (or it holds no image)"
            )
    for name in folders:
        if name not in cal:
            raise DatasetError(
                f"image folder {str(folders[name])!r}: camera {name!r} is not in "
                f"calibration {str(cal_path)!r}"
            )
    names = sorted(cal, key=_natural)
    frames = {n: _images(folders[n]) for n in names}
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
    backgrounds = {
        n: (_images(folders[n] / "background") if (folders[n] / "background").is_dir() else {})
        for n in names
    }

    # First pass: read and check every image before writing anything.
    sizes: dict[str, tuple[int, int]] = {}
    binary = True
    for n in names:
        expected, origin = cal[n].size, cal[n].source
        for path in [*backgrounds[n].values(), *frames[n].values()]:
            image = _load(path)
            size = (image.shape[1], image.shape[0])
            if expected is None:
                expected, origin = size, f"the first image of camera {n!r}"
            if size != expected:
                raise DatasetError(
                    f"image {str(path)!r} is {size[0]}x{size[1]} but "
                    f"{origin} says {expected[0]}x{expected[1]}"
                )
            if binary and path.parent == folders[n]:
                grey = _grey(image)
                binary = grey is not None and (
                    bool(np.all((grey == 0) | (grey == 255))) or bool(np.all(grey <= 1))
                )
        sizes[n] = expected
    as_silhouettes = binary if silhouettes is None else silhouettes

    rig = Rig(
        "world",
        tuple(
            CameraModel(
                n,
                sizes[n][0],
                sizes[n][1],
                cal[n].K,
                cal[n].D,
                cal[n].distortion_model,
                cal[n].R,
                cal[n].t,
            )
            for n in names
        ),
    )
    n_background = max((len(b) for b in backgrounds.values()), default=0)
    instants = sorted({s for f in frames.values() for s in f}, key=_natural)

    def stamp(i: int) -> int:
        return EPOCH_NS + round(i * 1e9 / fps)

    total = n_background + len(instants)
    kind = (
        RigCalibration.IMAGE_KIND_SILHOUETTES
        if as_silhouettes
        else RigCalibration.IMAGE_KIND_FRAMES
    )
    path = Path(out)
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
    return path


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
