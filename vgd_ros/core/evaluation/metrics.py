"""Quality metrics of a decomposition, and clustering baselines on the same voxels (DESIGN §6).

The VGD paper judges its results by eye and names "a quantitative quality metric" and "a
comparison with clustering algorithms" as future work; this module provides both:

* geometric quality without ground truth: coverage, empty ratio per ellipsoid, volume IoU of the
  union of the ellipsoids with the occupancy;
* part agreement with ground-truth part labels: adjusted Rand index (ARI), matched-part IoU
  (Hungarian matching), over- and under-segmentation counts;
* joints against true joints: precision / recall within a distance, mean position error;
* baselines: k-means (Lloyd, k-means++ seeding) and a full-covariance Gaussian mixture (EM,
  k-means initialisation) with as many components as VGD found, both seeded explicitly.

References:
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §5 (the method), §7
    (conclusion: quality metric and clustering comparison as future work).
    Hubert, L., Arabie, P. (1985). Comparing partitions. Journal of Classification 2, 193-218
    (adjusted Rand index).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from vgd_ros.core.decomposition.ellipsoids import ellipsoid_empty_ratio, ellipsoid_mask
from vgd_ros.core.types import DecompositionResult, OccupancyGrid

__all__ = [
    "BaselineResult",
    "FrameMetrics",
    "JointScores",
    "SegmentationScores",
    "adjusted_rand_index",
    "coverage",
    "empty_ratios",
    "frame_metrics",
    "gmm_baseline",
    "joint_scores",
    "kmeans_baseline",
    "segmentation_scores",
    "union_iou",
]


def _union_mask(result: DecompositionResult) -> np.ndarray:
    union = np.zeros(result.geometry.shape, dtype=bool)
    for e in result.ellipsoids:
        union |= ellipsoid_mask(e, result.geometry)
    return union


def coverage(result: DecompositionResult, grid: OccupancyGrid) -> float:
    """Fraction of the occupied voxels whose centre lies inside an accepted ellipsoid.

    Returns 1.0 for a grid with no occupied voxel (nothing is left uncovered).

    References:
        DESIGN §6; Simas et al. 2013, §5 ("capable of representing all objects volumes").
    """
    occ = grid.occupied
    n = int(np.count_nonzero(occ))
    if n == 0:
        return 1.0
    return int(np.count_nonzero(_union_mask(result) & occ)) / n


def empty_ratios(result: DecompositionResult, grid: OccupancyGrid) -> np.ndarray:
    """(n_ellipsoids,) fraction of the grid cells inside each ellipsoid that are not occupied.

    Recomputed from the ellipsoids' world geometry (cells outside the grid count as empty, as
    in the decomposition), so it checks :attr:`Ellipsoid.empty_ratio` independently.

    References:
        Simas et al. 2013, §5 c (the validity criterion) and §6 (threshold 0.3).
    """
    occ = grid.occupied
    return np.array(
        [ellipsoid_empty_ratio(e, occ, result.geometry) for e in result.ellipsoids], dtype=float
    )


def union_iou(result: DecompositionResult, grid: OccupancyGrid) -> float:
    """Volume IoU (in voxels of the grid) of the union of the ellipsoid solids and the occupancy.

    Returns 1.0 when both are empty.

    References:
        DESIGN §6.
    """
    occ = grid.occupied
    union = _union_mask(result)
    denom = int(np.count_nonzero(union | occ))
    return 1.0 if denom == 0 else int(np.count_nonzero(union & occ)) / denom


def _contingency(truth: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contingency table (T, P) of two 1-D labelings and their sorted distinct values."""
    t_vals, t_idx = np.unique(truth, return_inverse=True)
    p_vals, p_idx = np.unique(pred, return_inverse=True)
    table = np.bincount(t_idx * len(p_vals) + p_idx, minlength=len(t_vals) * len(p_vals))
    return table.reshape(len(t_vals), len(p_vals)), t_vals, p_vals


def _pairs(n: np.ndarray) -> float:
    n = np.asarray(n, dtype=float)
    return float((n * (n - 1.0) / 2.0).sum())


def adjusted_rand_index(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index of two labelings of the same items.

    Args:
        labels_true, labels_pred: int arrays of the same shape; every distinct value is a
            cluster (including -1, which is one cluster like any other).

    Returns:
        ARI in [-1, 1]: 1 for identical partitions (whatever the label values), about 0 for
        independent ones. Two trivial identical partitions (one cluster each, or all
        singletons), where the formula is 0/0, give 1.0; fewer than two items give 1.0.

    Raises:
        ValueError: if the shapes differ.

    References:
        Hubert & Arabie 1985, eq. (5): (Σ C(n_ij,2) − E) / (½(Σ C(a_i,2) + Σ C(b_j,2)) − E),
        E = Σ C(a_i,2) Σ C(b_j,2) / C(n,2).
    """
    a = np.asarray(labels_true).ravel()
    b = np.asarray(labels_pred).ravel()
    if np.asarray(labels_true).shape != np.asarray(labels_pred).shape:
        raise ValueError(
            f"labels_pred must have the shape of labels_true {np.shape(labels_true)!r}, "
            f"got {np.shape(labels_pred)!r}"
        )
    if a.size < 2:
        return 1.0
    table, _, _ = _contingency(a, b)
    index = _pairs(table)
    rows = _pairs(table.sum(axis=1))
    cols = _pairs(table.sum(axis=0))
    expected = rows * cols / _pairs(np.array([a.size]))
    maximum = (rows + cols) / 2.0
    if maximum == expected:
        return 1.0
    return (index - expected) / (maximum - expected)


@dataclass(frozen=True)
class SegmentationScores:
    """Agreement of predicted voxel labels with ground-truth part labels.

    Attributes:
        ari: adjusted Rand index over the evaluated voxels (-1 predictions form one cluster).
        matched_part_iou: mean over the true parts of the IoU with the predicted segment matched
            to it one-to-one (Hungarian, maximising the total IoU); unmatched parts count 0.
        n_parts: number of true parts among the evaluated voxels.
        n_segments: number of predicted segments (labels >= 0) among them.
        over_segmentation: extra segments: each segment is attributed to the true part it
            overlaps most, and every part attributed k >= 1 segments adds k - 1.
        under_segmentation: merged parts: each true part is attributed to the predicted label
            covering most of it, and every segment attributed k >= 1 parts adds k - 1.
        missed_parts: true parts whose largest share of voxels is unassigned (-1).
    """

    ari: float
    matched_part_iou: float
    n_parts: int
    n_segments: int
    over_segmentation: int
    under_segmentation: int
    missed_parts: int


def segmentation_scores(
    labels_pred: np.ndarray, labels_true: np.ndarray, mask: np.ndarray | None = None
) -> SegmentationScores:
    """Compare predicted labels (segment id, -1 = none) with true part labels (-1 = background).

    Args:
        labels_pred: int array, e.g. :attr:`DecompositionResult.labels` or a baseline's labels.
        labels_true: int array of the same shape, part id per voxel, -1 for background.
        mask: boolean array of the same shape selecting the evaluated voxels; default: the
            voxels with a true part (``labels_true >= 0``). Ties (equal overlaps) go to the
            lowest id.

    Returns:
        The scores; see :class:`SegmentationScores`.

    Raises:
        ValueError: if the shapes differ.

    References:
        DESIGN §6; Simas et al. 2013, §7 (quantitative metric as future work).
    """
    pred = np.asarray(labels_pred)
    truth = np.asarray(labels_true)
    if pred.shape != truth.shape:
        raise ValueError(
            f"labels_pred must have the shape of labels_true {truth.shape!r}, got {pred.shape!r}"
        )
    sel = truth >= 0 if mask is None else np.asarray(mask, dtype=bool)
    if sel.shape != truth.shape:
        raise ValueError(f"mask must have the shape {truth.shape!r}, got {sel.shape!r}")
    t, p = truth[sel].ravel(), pred[sel].ravel()
    ari = adjusted_rand_index(t, p)
    parts = t >= 0
    table, t_vals, p_vals = _contingency(t[parts], p[parts])
    n_parts = len(t_vals)
    seg_cols = np.flatnonzero(p_vals >= 0)
    n_segments = len(seg_cols)
    if n_parts == 0:
        return SegmentationScores(ari, float("nan"), 0, n_segments, 0, 0, 0)
    part_size = table.sum(axis=1)
    seg_size = np.array([np.count_nonzero(p == v) for v in p_vals[seg_cols]], dtype=float)
    inter = table[:, seg_cols].astype(float)
    iou = inter / (part_size[:, None] + seg_size[None, :] - inter) if n_segments else inter
    rows, cols = linear_sum_assignment(iou, maximize=True)
    matched = float(iou[rows, cols].sum()) / n_parts
    over = under = 0
    if n_segments:
        seg_owner = np.argmax(inter, axis=0)  # part attributed to each segment
        over = int(np.maximum(np.bincount(seg_owner, minlength=n_parts) - 1, 0).sum())
    part_best = np.argmax(table, axis=1)  # column (may be the -1 column) covering most
    assigned = np.isin(part_best, seg_cols)
    missed = int(np.count_nonzero(~assigned))
    if assigned.any():
        under = int(np.maximum(np.bincount(part_best[assigned]) - 1, 0).sum())
    return SegmentationScores(ari, matched, n_parts, n_segments, over, under, missed)


@dataclass(frozen=True)
class JointScores:
    """Found joints against true joints, matched one-to-one (Hungarian on distance).

    Attributes:
        precision: matched found joints / found joints (nan when none was found).
        recall: matched true joints / true joints (nan when there is no true joint).
        mean_error: mean distance of the matched pairs, in the unit of ``max_distance`` as
            passed to :func:`joint_scores` (voxels in :class:`FrameMetrics`); nan if none.
        n_true, n_found, n_matched: counts.
        max_distance: the matching distance.
    """

    precision: float
    recall: float
    mean_error: float
    n_true: int
    n_found: int
    n_matched: int
    max_distance: float


def joint_scores(found: np.ndarray, true: np.ndarray, *, max_distance: float) -> JointScores:
    """Match found joint positions to true ones and score them.

    Args:
        found: (K, 3) found joint positions.
        true: (M, 3) true joint positions, same unit.
        max_distance: a pair farther apart than this is not a match (same unit).

    Returns:
        The scores; the assignment first maximises the number of pairs within
        ``max_distance``, then minimises their total distance.

    Raises:
        ValueError: on a negative ``max_distance`` or arrays that are not (N, 3).

    References:
        DESIGN §6 (joints: precision/recall within a distance, position error).
    """
    if not max_distance >= 0:
        raise ValueError(f"max_distance must be >= 0, got {max_distance!r}")
    f = np.asarray(found, dtype=float).reshape(-1, 3) if np.size(found) else np.zeros((0, 3))
    t = np.asarray(true, dtype=float).reshape(-1, 3) if np.size(true) else np.zeros((0, 3))
    n_matched, errors = 0, np.zeros(0)
    if len(f) and len(t):
        dist = np.linalg.norm(f[:, None, :] - t[None, :, :], axis=2)
        # Pairs beyond the gate cost more than any set of gated pairs could, so the assignment
        # maximises the number of matches first.
        big = 1.0 + dist.sum() + max_distance * dist.size
        rows, cols = linear_sum_assignment(np.where(dist <= max_distance, dist, big))
        errors = dist[rows, cols][dist[rows, cols] <= max_distance]
        n_matched = len(errors)
    precision = n_matched / len(f) if len(f) else float("nan")
    recall = n_matched / len(t) if len(t) else float("nan")
    mean_error = float(errors.mean()) if n_matched else float("nan")
    return JointScores(
        precision, recall, mean_error, len(t), len(f), n_matched, float(max_distance)
    )


@dataclass(frozen=True)
class BaselineResult:
    """Labels of a clustering baseline on the occupied voxels.

    Attributes:
        labels: int32 array of the grid's shape: cluster id per occupied voxel, -1 elsewhere.
        elapsed_ms: wall time of the call (from the grid to the labels), milliseconds.
        n_components: number of clusters asked for (capped at the number of voxels).
    """

    labels: np.ndarray
    elapsed_ms: float
    n_components: int


def _occupied_points(grid: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    occ = grid.occupied
    return occ, np.argwhere(occ).astype(float)


def _sq_dist(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    d = (x * x).sum(axis=1)[:, None] - 2.0 * x @ c.T + (c * c).sum(axis=1)[None, :]
    return np.maximum(d, 0.0)


def _kmeans(x: np.ndarray, k: int, rng: np.random.Generator, max_iter: int) -> np.ndarray:
    """Lloyd's k-means with k-means++ seeding (Arthur & Vassilvitskii 2007); labels (N,)."""
    centers = np.empty((k, x.shape[1]))
    centers[0] = x[rng.integers(len(x))]
    d2 = _sq_dist(x, centers[:1])[:, 0]
    for j in range(1, k):
        total = d2.sum()
        pick = rng.choice(len(x), p=d2 / total) if total > 0 else rng.integers(len(x))
        centers[j] = x[pick]
        d2 = np.minimum(d2, _sq_dist(x, centers[j : j + 1])[:, 0])
    labels = np.full(len(x), -1)
    for _ in range(max_iter):
        new = np.argmin(_sq_dist(x, centers), axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        counts = np.bincount(labels, minlength=k)
        sums = np.stack(
            [np.bincount(labels, weights=x[:, i], minlength=k) for i in range(x.shape[1])], axis=1
        )
        # An emptied cluster keeps its previous centre.
        nonempty = counts > 0
        centers[nonempty] = sums[nonempty] / counts[nonempty, None]
    return labels


def _to_grid(occ: np.ndarray, labels: np.ndarray) -> np.ndarray:
    out = np.full(occ.shape, -1, dtype=np.int32)
    out[occ] = labels
    return out


def kmeans_baseline(
    grid: OccupancyGrid, n_components: int, *, seed: int = 0, max_iter: int = 100
) -> BaselineResult:
    """k-means on the occupied voxel centres (voxel units), k-means++ seeding.

    Args:
        grid: occupancy grid.
        n_components: number of clusters (e.g. the number of VGD ellipsoids), >= 0.
        seed: seed of the k-means++ draws.
        max_iter: maximum number of Lloyd iterations.

    Returns:
        A :class:`BaselineResult`; with no voxel or ``n_components == 0`` every label is -1.

    Raises:
        ValueError: on a negative ``n_components`` or ``max_iter`` < 1.

    References:
        Simas et al. 2013, §7 (comparison with clustering algorithms as future work).
    """
    _check_baseline_args(n_components, max_iter)
    start = time.perf_counter()
    occ, x = _occupied_points(grid)
    k = min(n_components, len(x))
    labels = _kmeans(x, k, np.random.default_rng(seed), max_iter) if k else np.full(len(x), -1)
    out = _to_grid(occ, labels)
    return BaselineResult(out, (time.perf_counter() - start) * 1e3, k)


def _check_baseline_args(n_components: int, max_iter: int) -> None:
    if int(n_components) != n_components or n_components < 0:
        raise ValueError(f"n_components must be an integer >= 0, got {n_components!r}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")


def _gaussian_log_pdf(x: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """(N, K) log densities of K full-covariance Gaussians, via batched Cholesky factors."""
    n, d = x.shape
    k = len(means)
    inv_chol = np.linalg.inv(np.linalg.cholesky(covs))  # (K, d, d): L⁻¹, so |L⁻¹(x - μ)|²
    # All K whitenings in one matrix product: (N, d) @ (d, K*d).
    y = (x @ inv_chol.transpose(2, 0, 1).reshape(d, k * d)).reshape(n, k, d)
    y -= np.einsum("kij,kj->ki", inv_chol, means)[None]
    log_det = -2.0 * np.log(np.diagonal(inv_chol, axis1=1, axis2=2)).sum(axis=1)
    return -0.5 * ((y * y).sum(axis=2) + log_det[None, :] + d * math.log(2.0 * math.pi))


def gmm_baseline(
    grid: OccupancyGrid,
    n_components: int,
    *,
    seed: int = 0,
    max_iter: int = 100,
    tol: float = 1e-4,
    reg_covar: float = 1e-2,
) -> BaselineResult:
    """Gaussian mixture (full covariances) fitted by EM to the occupied voxel centres.

    Args:
        grid: occupancy grid.
        n_components: number of components (e.g. the number of VGD ellipsoids), >= 0.
        seed: seed of the k-means initialisation.
        max_iter: maximum number of EM iterations.
        tol: stop when the mean log-likelihood per voxel improves by less than this.
        reg_covar: added to the covariance diagonals, voxels² (keeps one-voxel-thin
            components non-singular).

    Returns:
        A :class:`BaselineResult`: each voxel labelled by its most probable component.

    Raises:
        ValueError: on a negative ``n_components``, ``max_iter`` < 1, or negative ``tol`` or
            ``reg_covar``.

    References:
        Dempster, Laird, Rubin (1977), EM; Simas et al. 2013, §7 (clustering comparison).
    """
    _check_baseline_args(n_components, max_iter)
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol!r}")
    if not reg_covar >= 0:
        raise ValueError(f"reg_covar must be >= 0, got {reg_covar!r}")
    start = time.perf_counter()
    occ, x = _occupied_points(grid)
    k = min(n_components, len(x))
    if k == 0:
        return BaselineResult(_to_grid(occ, np.full(len(x), -1)), 0.0, 0)
    resp = np.eye(k)[_kmeans(x, k, np.random.default_rng(seed), max_iter)]
    # Centred coordinates keep the raw-moment covariances below accurate.
    x = x - x.mean(axis=0)
    d = x.shape[1]
    outer = (x[:, :, None] * x[:, None, :]).reshape(len(x), d * d)
    eye = np.eye(d) * reg_covar
    previous = -np.inf
    for _ in range(max_iter):
        # M-step from the responsibilities.
        nk = resp.sum(axis=0) + 10.0 * np.finfo(float).eps
        weights = nk / len(x)
        means = (resp.T @ x) / nk[:, None]
        second = (resp.T @ outer).reshape(k, d, d) / nk[:, None, None]
        covs = second - means[:, :, None] * means[:, None, :] + eye
        # E-step: responsibilities from the log densities (log-sum-exp for stability).
        log_p = _gaussian_log_pdf(x, means, covs) + np.log(weights)
        top = log_p.max(axis=1, keepdims=True)
        log_norm = top + np.log(np.exp(log_p - top).sum(axis=1, keepdims=True))
        resp = np.exp(log_p - log_norm)
        current = float(log_norm.mean())
        if current - previous < tol:
            break
        previous = current
    out = _to_grid(occ, np.argmax(resp, axis=1))
    return BaselineResult(out, (time.perf_counter() - start) * 1e3, k)


@dataclass(frozen=True)
class FrameMetrics:
    """All quality metrics of one frame's decomposition.

    Attributes:
        n_occupied: occupied voxels.
        n_ellipsoids, n_joints: sizes of the decomposition.
        coverage: occupied voxels inside an ellipsoid / occupied voxels.
        assigned_fraction: occupied voxels labelled with an ellipsoid / occupied voxels.
        union_iou: IoU of the union of the ellipsoids with the occupancy.
        empty_ratios: per ellipsoid, recomputed from the geometry.
        mean_empty_ratio, max_empty_ratio: over the ellipsoids (nan without ellipsoids).
        segmentation: scores against the true part labels over the occupied voxels that have
            a true part (None without ground truth).
        joints: scores against the true joints, distances in voxels (None without them).
    """

    n_occupied: int
    n_ellipsoids: int
    n_joints: int
    coverage: float
    assigned_fraction: float
    union_iou: float
    empty_ratios: tuple[float, ...]
    mean_empty_ratio: float
    max_empty_ratio: float
    segmentation: SegmentationScores | None
    joints: JointScores | None

    def to_dict(self) -> dict:
        """JSON-ready dict (nested dicts, lists; nan becomes None)."""
        return _json_ready(asdict(self))


def _json_ready(value: object) -> object:
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, float | np.floating):
        return None if math.isnan(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def frame_metrics(
    result: DecompositionResult,
    grid: OccupancyGrid,
    truth_labels: np.ndarray | None = None,
    true_joints: np.ndarray | None = None,
    *,
    joint_distance_voxels: float = 2.0,
) -> FrameMetrics:
    """Compute every metric of one frame.

    Args:
        result: the decomposition of ``grid``.
        grid: the occupancy grid.
        truth_labels: optional int array of the grid's shape, true part id per voxel, -1 for
            background.
        true_joints: optional (M, 3) true joint positions, metres (world frame).
        joint_distance_voxels: matching distance of joints, voxels.

    Returns:
        A :class:`FrameMetrics`.

    Raises:
        ValueError: if ``truth_labels`` does not have the grid's shape.

    References:
        DESIGN §6; Simas et al. 2013, §5-§7.
    """
    occ = grid.occupied
    n_occ = int(np.count_nonzero(occ))
    ratios = empty_ratios(result, grid)
    seg = None
    if truth_labels is not None:
        truth = np.asarray(truth_labels)
        if truth.shape != occ.shape:
            raise ValueError(
                f"truth_labels must have the grid's shape {occ.shape!r}, got {truth.shape!r}"
            )
        seg = segmentation_scores(result.labels, truth, occ & (truth >= 0))
    joints = None
    if true_joints is not None:
        res = result.geometry.resolution
        found = np.array([j.position for j in result.joints]).reshape(-1, 3)
        joints = joint_scores(
            found / res,
            np.asarray(true_joints, dtype=float).reshape(-1, 3) / res,
            max_distance=joint_distance_voxels,
        )
    assigned = int(np.count_nonzero(occ & (result.labels >= 0)))
    return FrameMetrics(
        n_occupied=n_occ,
        n_ellipsoids=len(result.ellipsoids),
        n_joints=len(result.joints),
        coverage=coverage(result, grid),
        assigned_fraction=assigned / n_occ if n_occ else 1.0,
        union_iou=union_iou(result, grid),
        empty_ratios=tuple(float(r) for r in ratios),
        mean_empty_ratio=float(ratios.mean()) if len(ratios) else float("nan"),
        max_empty_ratio=float(ratios.max()) if len(ratios) else float("nan"),
        segmentation=seg,
        joints=joints,
    )
