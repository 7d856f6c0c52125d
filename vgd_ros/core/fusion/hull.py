"""A coarse visual hull of binary silhouettes: where the subject is, and which camera disagrees.

Not the Bayesian fusion (:mod:`.occupancy`): a plain shape-from-silhouette carving, conservative
(each silhouette dilated by half a voxel's image), used before a run to find the grid bounds
(``vgd bounds``) and to judge every camera of an import by the others' hull.

A camera that does not see a voxel (behind it, outside its image) does not vote on it, as in the
fusion; a voxel is in the hull when at least half of the cameras see it and at most
``tolerance`` of those see it outside their silhouette, so that one bad camera among several
does not empty the hull it is judged by.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from vgd_ros.core.fusion.occupancy import grid_from_bounds
from vgd_ros.core.types import CameraModel, Rig

__all__ = [
    "COARSE_CELLS",
    "CameraVerdict",
    "HullBox",
    "carve_box",
    "judge_cameras",
    "locate_and_carve",
    "locate_subject",
    "looked_at_point",
]

#: Cells along the longest side of the cube that locates the subject.
COARSE_CELLS = 40
#: Cells along the longest side of the hull's box in which the cameras are judged.
JUDGE_CELLS = 64

#: A camera that sees less than this fraction of the others' hull "sees none of it".
MIN_SEEN_FRACTION = 0.05
#: A camera that sees more than this fraction of the others' hull outside its silhouette
#: disagrees with them.
MAX_OUTSIDE_FRACTION = 0.5

Masks = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class HullBox:
    """Axis-aligned box of the hull's voxels (their cells' outer faces), world frame, metres.

    Attributes:
        lo, hi: (3,) corners.
        voxels: number of hull voxels.
    """

    lo: np.ndarray
    hi: np.ndarray
    voxels: int


@dataclass(frozen=True)
class CameraVerdict:
    """How one camera agrees with the hull of the others.

    Attributes:
        name: the camera.
        seen_fraction: fraction of the others' hull voxels inside its image (in front of it).
        outside_fraction: fraction of those it sees outside its silhouette.
        behind_fraction: fraction of the others' hull voxels behind it.
        problem: ``""`` (agrees), ``"sees-none"`` or ``"disagrees"``.
    """

    name: str
    seen_fraction: float
    outside_fraction: float
    behind_fraction: float
    problem: str


def _ray(cam: CameraModel, u: float, v: float) -> np.ndarray:
    direction = cam.R.T @ np.linalg.solve(cam.K, np.array([u, v, 1.0]))
    return direction / np.linalg.norm(direction)


#: Smallest eigenvalue per line of the normal equations of :func:`_nearest_point`: lines closer
#: to parallel than about 6 degrees of spread meet nowhere in particular.
MIN_LINE_SPREAD = 0.01


def _nearest_point(origins: np.ndarray, directions: np.ndarray) -> np.ndarray | None:
    """Least-squares point nearest to the lines ``origin + s direction`` (None: near-parallel
    lines)."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in zip(origins, directions):
        M = np.eye(3) - np.outer(d, d)
        A += M
        b += M @ c
    if np.linalg.eigvalsh(A)[0] < MIN_LINE_SPREAD * len(origins):
        return None
    return np.linalg.solve(A, b)


def _robust_point(origins: np.ndarray, directions: np.ndarray) -> np.ndarray | None:
    """The point nearest to most of the lines: lines far from the first fit are dropped (a
    camera with a wrong calibration looks elsewhere)."""
    if len(origins) < 2:
        return None
    point = _nearest_point(origins, directions)
    for _ in range(3):
        if point is None:
            return None
        offset = point - origins
        along = np.sum(offset * directions, axis=1)
        distance = np.linalg.norm(offset - along[:, None] * directions, axis=1)
        keep = (distance <= 3.0 * np.median(distance) + 1e-9) & (along > 0)
        if keep.sum() < 2:
            return point
        point = _nearest_point(origins[keep], directions[keep]) if keep.sum() > 1 else point
    return point


def looked_at_point(rig: Rig) -> np.ndarray | None:
    """The point the cameras' optical axes pass nearest to (None with fewer than 2 cameras)."""
    origins = np.array([c.center for c in rig.cameras])
    directions = np.array([_ray(c, c.K[0, 2], c.K[1, 2]) for c in rig.cameras])
    return _robust_point(origins, directions)


def locate_subject(rig: Rig, masks: Masks) -> tuple[np.ndarray, float] | None:
    """Centre and half size (metres) of a cube holding the subject of one instant's masks.

    The centre is the point nearest to the rays through the silhouettes' centroids; the half
    size 1.5 times the median over cameras of the silhouette's half extent at that depth.
    None when fewer than two cameras see a silhouette.
    """
    origins, directions, cams = [], [], []
    for cam in rig.cameras:
        mask = masks.get(cam.name)
        if mask is None or not mask.any():
            continue
        v, u = np.nonzero(mask)
        origins.append(cam.center)
        directions.append(_ray(cam, float(u.mean()), float(v.mean())))
        cams.append((cam, u, v))
    point = _robust_point(np.array(origins), np.array(directions)) if origins else None
    if point is None:
        return None
    halves = []
    for cam, u, v in cams:
        depth = float((cam.R @ point + cam.t)[2])
        if depth > 0:
            pixels = 0.5 * max(u.max() - u.min() + 1, v.max() - v.min() + 1)
            halves.append(pixels * depth / min(cam.K[0, 0], cam.K[1, 1]))
    if not halves:
        return None
    return point, 1.5 * float(np.median(halves))


def _views(
    rig: Rig, masks: Masks, points: np.ndarray, resolution: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per camera and point: seen (in front, in the image), inside the (dilated) silhouette,
    behind the camera. Shapes (cameras, points)."""
    n = len(rig.cameras)
    seen = np.zeros((n, len(points)), dtype=bool)
    inside = np.zeros_like(seen)
    behind = np.zeros_like(seen)
    for i, cam in enumerate(rig.cameras):
        uv, depth = cam.project(points)
        behind[i] = depth <= 0
        with np.errstate(invalid="ignore"):
            u = np.rint(uv[:, 0])
            v = np.rint(uv[:, 1])
            ok = (depth > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        seen[i] = ok
        mask = masks.get(cam.name)
        if mask is None:
            # No image of this camera at this instant: it neither votes nor is judged.
            seen[i] = behind[i] = False
            continue
        # Half a voxel's image at the median depth: a limb thinner than a voxel still counts.
        median_depth = float(np.median(depth[ok])) if ok.any() else 1.0
        radius = math.ceil(0.5 * resolution * cam.K[0, 0] / max(median_depth, 1e-6))
        grown = mask.astype(np.uint8)
        if radius > 0:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
            grown = cv2.dilate(grown, kernel)
        idx = np.flatnonzero(ok)
        inside[i, idx] = grown[v[idx].astype(int), u[idx].astype(int)] > 0
    return seen, inside, behind


def _hull(seen: np.ndarray, inside: np.ndarray, active: np.ndarray, tolerance: int) -> np.ndarray:
    count = int(active.sum())
    seen_by = seen[active].sum(axis=0)
    outside_by = (seen[active] & ~inside[active]).sum(axis=0)
    return (seen_by >= max(2, (count + 1) // 2)) & (outside_by <= tolerance)


def _tolerance(cameras: int) -> int:
    return 1 if cameras >= 5 else 0


def carve_box(
    rig: Rig,
    masks: Masks,
    lo: Sequence[float] | np.ndarray,
    hi: Sequence[float] | np.ndarray,
    resolution: float,
    *,
    tolerance: int | None = None,
) -> HullBox | None:
    """The hull's box within the box [lo, hi] at ``resolution`` metres (None: empty hull).

    ``tolerance``: cameras that may see a hull voxel outside their silhouette (default: 1 from
    5 cameras on, else 0).
    """
    geometry = grid_from_bounds(lo, hi, resolution)
    points = geometry.all_centers()
    seen, inside, _ = _views(rig, masks, points, resolution)
    active = np.ones(len(rig.cameras), dtype=bool)
    if tolerance is None:
        tolerance = _tolerance(len(rig.cameras))
    hull = _hull(seen, inside, active, tolerance)
    if not hull.any():
        return None
    occupied = points[hull]
    half = 0.5 * resolution
    return HullBox(occupied.min(axis=0) - half, occupied.max(axis=0) + half, int(hull.sum()))


def locate_and_carve(rig: Rig, masks: Masks, *, tolerance: int | None = None) -> HullBox | None:
    """The hull's box of one instant, at :data:`COARSE_CELLS` cells across the located cube,
    the cube doubled (up to three times) while the hull touches its faces (``tolerance``: as
    :func:`carve_box`'s)."""
    located = locate_subject(rig, masks)
    if located is None:
        return None
    center, half = located
    box = None
    for _ in range(4):
        resolution = 2 * half / COARSE_CELLS
        lo, hi = center - half, center + half
        box = carve_box(rig, masks, lo, hi, resolution, tolerance=tolerance)
        if box is None:
            return None
        if np.all(box.lo > lo + resolution / 2) and np.all(box.hi < hi - resolution / 2):
            return box
        half *= 2
    return box


def judge_cameras(rig: Rig, mask_sets: Sequence[Masks]) -> list[CameraVerdict]:
    """Every camera judged by the hull of the others over some instants' masks.

    A camera disagrees when more of the others' hull that it sees falls outside its silhouette
    than :data:`MAX_OUTSIDE_FRACTION`, or than the median camera's fraction by more than
    :data:`MIN_OUTSIDE_MARGIN` and :data:`OUTSIDE_MADS` median absolute deviations (a hull of
    fewer cameras is larger, so every camera sees some of it outside). The worst camera is set
    aside and the rest judged again (by the absolute test alone), until all agree.

    Args:
        rig: the cameras (at least 3).
        mask_sets: instants, each camera name → (H, W) boolean silhouette.

    Returns:
        One verdict per camera, in rig order; an empty list when no instant locates a subject
        (fewer than two silhouettes) or the rig has fewer than 3 cameras.
    """
    n = len(rig.cameras)
    if n < 3:
        return []
    views = []
    for masks in mask_sets:
        located = locate_subject(rig, masks)
        if located is None:
            continue
        center, half = located
        lo, hi = center - half, center + half
        # Judged in the hull's box at a finer grid than the search cube: more of the small
        # hull's voxels, steadier fractions.
        box = locate_and_carve(rig, masks)
        if box is not None:
            pad = (box.hi - box.lo).max() / COARSE_CELLS
            lo, hi = box.lo - pad, box.hi + pad
        resolution = float((hi - lo).max()) / JUDGE_CELLS
        points = grid_from_bounds(lo, hi, resolution).all_centers()
        present = np.array([c.name in masks for c in rig.cameras])
        views.append((*_views(rig, masks, points, resolution), present))
    if not views:
        return []
    active = np.ones(n, dtype=bool)
    verdicts: dict[int, CameraVerdict] = {}
    while True:
        # Once a camera is set aside, the others' hulls lose a camera and its tolerance: their
        # fractions no longer compare with the first judgement's, so only the absolute test.
        current = _verdicts(rig, views, active, relative=bool(active.all()))
        bad = [v for i, v in current.items() if v.problem and active[i]]
        if not bad or active.sum() <= 3:
            verdicts.update(current)
            break
        worst = max(bad, key=lambda v: (v.problem == "sees-none", v.outside_fraction))
        index = rig.names.index(worst.name)
        verdicts[index] = worst
        active[index] = False
    return [verdicts[i] for i in range(n)]


#: :func:`judge_cameras`' relative test: a camera disagrees whose outside fraction exceeds the
#: median camera's by more than this, and by more than :data:`OUTSIDE_MADS` median absolute
#: deviations.
MIN_OUTSIDE_MARGIN = 0.1
OUTSIDE_MADS = 6.0


def _verdicts(
    rig: Rig, views: list, active: np.ndarray, *, relative: bool
) -> dict[int, CameraVerdict]:
    """Verdicts of the active cameras (and of the others, against the active ones' hull)."""
    fractions = {i: _fractions(views, active, i) for i in range(len(rig.cameras))}
    outside = np.array([fractions[i][1] for i in np.flatnonzero(active)])
    median = float(np.median(outside))
    spread = float(np.median(np.abs(outside - median)))
    limit = MAX_OUTSIDE_FRACTION
    if relative:
        limit = min(limit, median + max(MIN_OUTSIDE_MARGIN, OUTSIDE_MADS * spread))
    out = {}
    for i, (seen, outside, behind, judged) in fractions.items():
        problem = ""
        if judged and seen < MIN_SEEN_FRACTION:
            problem = "sees-none"
        elif judged and outside > limit:
            problem = "disagrees"
        out[i] = CameraVerdict(rig.cameras[i].name, seen, outside, behind, problem)
    return {i: v for i, v in out.items() if active[i] or v.problem}


def _fractions(views: list, active: np.ndarray, i: int) -> tuple[float, float, float, bool]:
    """Seen, outside and behind fractions of camera ``i`` over the hull of the other active
    cameras, and whether that hull had any voxel."""
    others = active.copy()
    others[i] = False
    tolerance = _tolerance(int(others.sum()))
    hull_total = seen_total = outside_total = behind_total = 0
    for seen, inside, behind, present in views:
        if not present[i]:
            continue
        hull = _hull(seen, inside, others, tolerance)
        hull_total += int(hull.sum())
        seen_total += int((hull & seen[i]).sum())
        outside_total += int((hull & seen[i] & ~inside[i]).sum())
        behind_total += int((hull & behind[i]).sum())
    return (
        seen_total / hull_total if hull_total else 0.0,
        outside_total / seen_total if seen_total else 0.0,
        behind_total / hull_total if hull_total else 0.0,
        hull_total > 0,
    )
