"""Reading camera calibration files: projection-matrix lists, dome text files, camera YAML.

Three kinds of file (docs/import.md shows an example of each):

* a **list**: ``#`` starts a comment; an optional first line holding a single integer is the
  number of cameras listed (checked); every other line is ``NAME`` followed by either 12 numbers
  (the 3×4 projection matrix P = K [R | t], row-major) or 21 numbers (K row-major 9, R row-major
  9, t 3), optionally followed by the image width and height. ``NAME`` is a camera folder or an
  image file (``dancer0001.pbm``: camera ``dancer0001``, whose one image is that file). P is
  decomposed by RQ into K (positive diagonal, K[2,2] = 1), R (det +1) and t.
* a **dome** file: per camera an index line (one token), K (3 lines of 3 numbers), one line of
  distortion coefficients (``k1 k2``, up to 8: plumb_bob order), [R | t] (3 lines of 4 numbers);
  an optional first line holding the number of cameras (checked). Camera ``i`` is named
  ``cam<ii>`` (two digits) when its index is a number, else the index itself.
* **camera YAML** (ROS ``camera_calibration`` or OpenCV ``FileStorage`` with
  ``!!opencv-matrix``): ``camera_matrix`` (3×3), ``distortion_coefficients`` (optional),
  ``distortion_model`` (optional, default ``plumb_bob``), ``image_width``/``image_height``
  (optional), and the extrinsics ``rotation_matrix`` (3×3) and ``translation_vector`` (3).
  Matrices are ``{rows, cols, data}`` mappings or nested lists.

In every file a world point X maps to the camera's optical frame as ``R X + t``. A rotation
within :data:`ROTATION_REPAIR_TOLERANCE` of orthonormal (printed matrices are rounded) is made
exactly orthonormal, with a note; one further off is refused.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.linalg
import yaml

from vgd_ros.conversions.camera import check_distortion
from vgd_ros.core.types import CameraModel, Rig
from vgd_ros.errors import CalibrationError, ConfigError, DatasetError

__all__ = [
    "IMAGE_EXTENSIONS",
    "ROTATION_REPAIR_TOLERANCE",
    "UP_AXES",
    "Calibration",
    "CameraCalibration",
    "decompose_projection",
    "read_calibration",
    "rig_of",
    "to_world",
    "transform_world",
    "up_axis_rotation",
]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".pbm", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")

#: Largest entry of |R Rᵀ − I| that is repaired (SVD) instead of refused: 6-decimal text is
#: ~1e-6 off, a typo or a scaled matrix 1e-2 or more.
ROTATION_REPAIR_TOLERANCE = 1e-3

#: ``--up-axis`` values: the axis of the file's world that points up.
UP_AXES = ("x", "-x", "y", "-y", "z", "-z")


@dataclass(frozen=True)
class CameraCalibration:
    """One camera as read from a calibration file.

    Attributes:
        name: camera name (its image folder, or the stem of its one image file).
        K: (3, 3) intrinsics, pixels, K[2, 2] = 1.
        D: distortion coefficients (may be empty).
        distortion_model: e.g. ``"plumb_bob"``, ``""`` for none.
        R: (3, 3) world → optical rotation.
        t: (3,) world → optical translation, in the file's length unit until scaled.
        size: (width, height) if the file gives it, else None.
        source: where it was read (``file:line``), for error messages.
        image: the image file a list line names (``dancer0001.pbm``), else ``""``.
    """

    name: str
    K: np.ndarray
    D: np.ndarray
    distortion_model: str
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int] | None
    source: str
    image: str = ""


@dataclass(frozen=True)
class Calibration:
    """The cameras of a calibration file or folder, by name, and what reading them noted.

    Attributes:
        cameras: camera name → calibration, in file order.
        notes: one line per repair made (re-orthonormalized rotations), for the user.
        layout: ``"list"``, ``"dome"`` or ``"yaml"``.
    """

    cameras: dict[str, CameraCalibration]
    notes: tuple[str, ...]
    layout: str


def decompose_projection(
    P: np.ndarray, *, where: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K, R, t of a 3×4 projection matrix ``P ~ K [R | t]``.

    RQ-decomposes the left 3×3 block; the signs are fixed so that K has a positive diagonal
    and det R = +1 (P and −P are the same camera).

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


def _orthonormality_error(R: np.ndarray) -> float:
    return float(np.abs(R @ R.T - np.eye(3)).max())


def _nearest_rotation(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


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
    error = _orthonormality_error(R)
    if error > ROTATION_REPAIR_TOLERANCE:
        raise CalibrationError(
            f"{where}: R {R.ravel().tolist()} of camera {name!r} is not a rotation "
            f"(|R Rt - I| reaches {error:.2g}, more than the {ROTATION_REPAIR_TOLERANCE:g} "
            "that rounding explains): correct that camera's rotation in the file (a typo, "
            "a scaled or transposed matrix?)"
        )
    if np.linalg.det(R) < 0:
        raise CalibrationError(
            f"{where}: R {R.ravel().tolist()} of camera {name!r} has determinant -1 (a "
            "reflection, not a rotation): negate R and t in the file if its world is "
            "left-handed, or fix the sign typo"
        )


def _repair_rotations(
    cameras: dict[str, CameraCalibration],
) -> tuple[dict[str, CameraCalibration], tuple[str, ...]]:
    """Rotations made exactly orthonormal, and a note naming the largest deviation."""
    worst, worst_name, repaired = 0.0, "", 0
    out = {}
    for name, cam in cameras.items():
        error = _orthonormality_error(cam.R)
        if error > 1e-9:
            repaired += 1
            if error > worst:
                worst, worst_name = error, name
            cam = replace(cam, R=_nearest_rotation(cam.R))
        out[name] = cam
    if not repaired:
        return out, ()
    return out, (
        f"re-orthonormalized the rotations of {repaired} of {len(cameras)} cameras (SVD): the "
        f"largest deviation |R Rt - I| was {worst:.1e}, camera {worst_name!r} (rounded text)",
    )


def _stem(token: str) -> tuple[str, str]:
    """Camera name and image file of a list line's name token."""
    p = Path(token)
    if p.suffix.lower() in IMAGE_EXTENSIONS:
        return p.stem, token
    return token, ""


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _numbers(tokens: list[str], where: str, name: str) -> np.ndarray:
    bad = next((v for v in tokens if not _is_float(v)), None)
    if bad is not None:
        raise DatasetError(f"{where}: camera {name!r}: {bad!r} is not a number")
    return np.array([float(v) for v in tokens])


def _lines(path: Path) -> list[tuple[int, list[str]]]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"cannot read calibration {str(path)!r}: {err}") from None
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        tokens = raw.split("#", 1)[0].split()
        if tokens:
            out.append((number, tokens))
    return out


def _count_line(path: Path, lines: list[tuple[int, list[str]]], dome: bool) -> int | None:
    """The camera count a first line holding one integer gives (then removed), else None."""
    if not lines or len(lines[0][1]) != 1 or not lines[0][1][0].isdigit():
        return None
    # In a dome file every camera starts with a one-token line too: it is the count only when
    # the next line is another one-token line (the first camera's index).
    if dome and not (len(lines) > 1 and len(lines[1][1]) == 1):
        return None
    return int(lines.pop(0)[1][0])


def _check_count(path: Path, count: int | None, cameras: dict) -> None:
    if count is not None and count != len(cameras):
        raise DatasetError(
            f"{path}:1: the count line says {count} cameras but the file lists "
            f"{len(cameras)} ({', '.join(list(cameras)[:3])}, ...): a camera is missing or "
            "the count is wrong; correct the file"
        )


def _is_dome(lines: list[tuple[int, list[str]]]) -> bool:
    """A dome file: a one-token line followed by a line of 3 numbers (K's first row)."""
    start = (
        1 if lines and len(lines[0][1]) == 1 and len(lines) > 1 and len(lines[1][1]) == 1 else 0
    )
    return (
        len(lines) > start + 1
        and len(lines[start][1]) == 1
        and len(lines[start + 1][1]) == 3
        and all(_is_float(v) for v in lines[start + 1][1])
    )


def _add(cameras: dict[str, CameraCalibration], cam: CameraCalibration) -> None:
    if cam.name in cameras:
        raise DatasetError(
            f"{cam.source}: camera {cam.name!r} is listed twice (also at "
            f"{cameras[cam.name].source})"
        )
    cameras[cam.name] = cam


def _read_list(path: Path) -> dict[str, CameraCalibration]:
    cameras: dict[str, CameraCalibration] = {}
    lines = _lines(path)
    count = _count_line(path, lines, dome=False)
    for number, tokens in lines:
        where = f"{path}:{number}"
        (name, image), values = _stem(tokens[0]), tokens[1:]
        numbers = _numbers(values, where, name)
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
        _add(cameras, CameraCalibration(name, K, np.zeros(0), "", R, t, size, where, image))
    if not cameras:
        raise DatasetError(f"calibration {str(path)!r} lists no camera")
    _check_count(path, count, cameras)
    return cameras


# Rows of one dome camera after its index line: K (3 of 3), distortion (1 of 1-8), [R|t] (3 of 4).
_DOME_ROWS = ((3, 3), (3, 3), (3, 3), (1, 8), (4, 4), (4, 4), (4, 4))


def _read_dome(path: Path) -> dict[str, CameraCalibration]:
    cameras: dict[str, CameraCalibration] = {}
    lines = _lines(path)
    count = _count_line(path, lines, dome=True)
    i = 0
    while i < len(lines):
        number, tokens = lines[i]
        if len(tokens) != 1:
            raise DatasetError(
                f"{path}:{number}: expected a camera's index line (one token), got "
                f"{len(tokens)} tokens {' '.join(tokens[:4])!r}"
            )
        index = tokens[0]
        name = f"cam{int(index):02d}" if index.isdigit() else index
        where = f"{path}:{number}"
        rows = []
        for k, (lo, hi) in enumerate(_DOME_ROWS, start=1):
            if i + k >= len(lines):
                raise DatasetError(
                    f"{where}: camera {name!r} ends after {k - 1} of its 7 rows (K 3, "
                    "distortion 1, [R|t] 3): the file is truncated"
                )
            row_number, row = lines[i + k]
            if not lo <= len(row) <= hi:
                expected = f"{lo}" if lo == hi else f"{lo} to {hi}"
                raise DatasetError(
                    f"{path}:{row_number}: camera {name!r}: row {k} has {len(row)} numbers, "
                    f"expected {expected} (rows: K 3x3, distortion k1 k2 ..., [R|t] 3x4)"
                )
            rows.append(_numbers(row, f"{path}:{row_number}", name))
        i += 1 + len(_DOME_ROWS)
        K = np.array(rows[:3])
        if np.isfinite(K[2, 2]) and K[2, 2] > 0:
            K = K / K[2, 2]
        D = rows[3]
        Rt = np.array(rows[4:])
        R, t = Rt[:, :3], Rt[:, 3]
        _check_camera(name, K, R, t, where)
        if not np.all(np.isfinite(D)):
            raise CalibrationError(f"{where}: distortion {D.tolist()} of {name!r} not finite")
        model = ("plumb_bob" if D.size <= 5 else "rational_polynomial") if np.any(D) else ""
        D = D if np.any(D) else np.zeros(0)
        _add(cameras, CameraCalibration(name, K, D, model, R, t, None, where))
    if not cameras:
        raise DatasetError(f"calibration {str(path)!r} lists no camera")
    _check_count(path, count, cameras)
    return cameras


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


def read_calibration(path: Path | str) -> Calibration:
    """Cameras of a list file, a dome file, or one or a folder of camera YAML files.

    Raises:
        DatasetError: an unreadable or malformed file (naming the file, line and value), or a
            count line that disagrees with the cameras listed.
        CalibrationError: a matrix that is not a camera.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".yaml", ".yml"))
        if not files:
            raise DatasetError(f"calibration folder {str(path)!r} has no .yaml file")
        cameras: dict[str, CameraCalibration] = {}
        for f in files:
            _add(cameras, _read_yaml(f))
        layout = "yaml"
    elif not path.is_file():
        raise DatasetError(f"calibration {str(path)!r} does not exist")
    elif path.suffix.lower() in (".yaml", ".yml"):
        cam = _read_yaml(path)
        cameras, layout = {cam.name: cam}, "yaml"
    elif _is_dome(_lines(path)):
        cameras, layout = _read_dome(path), "dome"
    else:
        cameras, layout = _read_list(path), "list"
    cameras, notes = _repair_rotations(cameras)
    return Calibration(cameras, notes, layout)


def up_axis_rotation(axis: str) -> np.ndarray:
    """(3, 3) rotation taking the world whose up is ``axis`` (``"-y"``) to one with z up.

    A quarter or half turn about x (for ±y, −z) or about y (for ±x).

    Raises:
        ConfigError: an axis not in :data:`UP_AXES`.
    """
    if axis not in UP_AXES:
        raise ConfigError(f"up axis {axis!r} is not one of {', '.join(UP_AXES)}")
    return np.array(_UP_ROTATIONS[axis], dtype=float)


# Rows of the rotation for each up axis: the up axis goes to +z, x stays x (or, for ±x, y
# stays y).
_UP_ROTATIONS = {
    "x": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
    "-x": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
    "y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "-y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-z": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
}


def to_world(
    cameras: dict[str, CameraCalibration],
    *,
    scale: float = 1.0,
    up_axis: str | None = None,
    world_transform: Sequence[float] | None = None,
) -> tuple[dict[str, CameraCalibration], list[str]]:
    """The cameras in metres and z up as the user asked, and the lines that say what was done.

    Args:
        cameras: as read.
        scale: metres per length unit of the file.
        up_axis: the file's axis that points up (one of :data:`UP_AXES`), turned to +z.
        world_transform: 12 numbers, R row-major and t in metres: ``X' = R X + t`` after
            scaling.

    Returns:
        The cameras, and notes: what was applied, or a hint when neither an up axis nor a
        transform is given and the cameras' image-up directions average away from +z.

    Raises:
        ConfigError: both an up axis and a transform, or a bad value of either.
    """
    notes: list[str] = []
    if up_axis is not None and world_transform is not None:
        raise ConfigError("give --up-axis or --world-transform, not both")
    rotation = translation = None
    if up_axis is not None:
        rotation = up_axis_rotation(up_axis)
    elif world_transform is not None:
        values = np.asarray(world_transform, dtype=float)
        if values.shape != (12,):
            raise ConfigError(
                f"world transform needs 12 numbers (R row-major, t in metres), got {values.size}"
            )
        rotation, translation = values[:9].reshape(3, 3), values[9:]
    cameras = transform_world(cameras, scale=scale, rotation=rotation, translation=translation)
    said = []
    if scale != 1.0:
        said.append(f"lengths x {scale:g} (to metres)")
    if up_axis is not None:
        said.append(f"the file's {up_axis} axis turned to +z")
    if world_transform is not None:
        said.append("the world transform applied")
    if said:
        notes.append("world: " + ", ".join(said))
    if up_axis is None and world_transform is None:
        notes.extend(_up_hint(cameras))
    return cameras, notes


def _up_hint(cameras: dict[str, CameraCalibration]) -> list[str]:
    """A hint when the cameras' image-up directions average away from +z (a world taken from a
    camera: z forward, y down), so 3D views would show the scene lying down."""
    up = -np.mean([cam.R[1] for cam in cameras.values()], axis=0)
    if np.linalg.norm(up) < 1e-6 or up[2] >= 0.7 * np.linalg.norm(up):
        return []
    axis = int(np.argmax(np.abs(up)))
    name = ("-" if up[axis] < 0 else "") + "xyz"[axis]
    return [
        f"note: the cameras' image-up directions average to the world's {name} axis, not +z "
        f"(REP 103 is z up; 3D views would show the scene on its side): --up-axis {name}"
    ]


def transform_world(
    cameras: dict[str, CameraCalibration],
    *,
    scale: float = 1.0,
    rotation: np.ndarray | None = None,
    translation: np.ndarray | None = None,
) -> dict[str, CameraCalibration]:
    """The cameras in a new world: lengths times ``scale`` (to metres), then ``X' = A X + b``.

    Args:
        cameras: as read.
        scale: metres per length unit of the file (0.1 for decimetres, 0.001 for millimetres).
        rotation: (3, 3) A, a rotation (default identity).
        translation: (3,) b, metres (default zero).

    Raises:
        ConfigError: a scale that is not a positive number, or an A that is not a rotation.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise ConfigError(f"scale must be a positive number (metres per unit), got {scale!r}")
    A = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
    b = np.zeros(3) if translation is None else np.asarray(translation, dtype=float).reshape(3)
    if (
        not np.all(np.isfinite(A))
        or _orthonormality_error(A) > ROTATION_REPAIR_TOLERANCE
        or np.linalg.det(A) < 0
    ):
        raise ConfigError(f"world transform rotation {A.ravel().tolist()} is not a rotation")
    if not np.all(np.isfinite(b)):
        raise ConfigError(f"world transform translation {b.tolist()} is not finite")
    A = _nearest_rotation(A)
    out = {}
    for name, cam in cameras.items():
        # x_cam = R X + s t with X = Aᵀ (X' − b): R' = R Aᵀ, t' = s t − R Aᵀ b.
        R = cam.R @ A.T
        out[name] = replace(cam, R=R, t=scale * cam.t - R @ b)
    return out


def rig_of(
    cameras: Mapping[str, CameraCalibration],
    *,
    sizes: Mapping[str, tuple[int, int]] | None = None,
    size: tuple[int, int] | None = None,
    frame_id: str = "world",
) -> Rig:
    """A rig of calibrated cameras, in the given order.

    Args:
        cameras: by name.
        sizes: image (width, height) per camera, overriding what the file gives.
        size: (width, height) of every camera the file and ``sizes`` give none.
        frame_id: the world frame.

    Raises:
        ConfigError: a camera without image size.
    """
    out = []
    for name, cam in cameras.items():
        wh = (sizes or {}).get(name) or cam.size or size
        if wh is None:
            raise ConfigError(
                f"{cam.source}: camera {name!r} has no image size: give --size WIDTHxHEIGHT"
            )
        out.append(
            CameraModel(name, int(wh[0]), int(wh[1]), cam.K, cam.D, cam.distortion_model,
                        cam.R, cam.t)
        )  # fmt: skip
    return Rig(frame_id, tuple(out))
