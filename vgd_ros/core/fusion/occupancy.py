"""Bayesian fusion of multi-view foreground probabilities into a voxel occupancy grid.

For voxel X projecting to pixel p_i in camera i, with foreground probability f_i = f_i(p_i),
detection rate P_D = P(S=1 | X occupied) and false-alarm rate P_FA = P(S=1 | X empty), a uniform
prior 1/2 and independent views (DESIGN §4.1)::

    P(X occupied) = sigmoid(sum_i log[P_D f_i + (1-P_D)(1-f_i)] - log[P_FA f_i + (1-P_FA)(1-f_i)])

The rig is static, so the voxel → pixel projection is computed once per calibration (lens
distortion honoured) and stored per camera as flat pixel indices. Foreground probabilities are
read to 8 bits, the precision of the mono8 ``MultiViewSilhouettes``: each pixel becomes a level
k = rint(255 f), and a 258-entry look-up table holds the term of each level (half the log
ratio, for f = k / 255 in float32, as the messages and the ingest stage write them), so a frame
costs no logarithm per pixel. A frame is then, per camera, one level image and one gather of it
through the camera's index table, summed in float32; voxels are processed in cache-sized
chunks, and the sigmoid is applied while a chunk is in cache.

Level images are uint8 (the 256 levels, half the bytes of uint16: the four images a kernel pass
reads at once fit in L2). Two extra LUT entries make the tables branch-free: entry 256 holds
what a camera that does not see the voxel contributes (0 with ``outside_view="ignore"``, a
background pixel's term with ``"empty"``), entry 257 a large negative value, for the voxels seen
by fewer than ``min_views`` cameras so that they come out empty. As they do not fit a uint8
level, a table entry carries an offset above its pixel index (``pixel | offset << 23``) and the
LUT index is the pixel's level + the offset; the sentinel entries point at a pixel kept at level
0 after each image.

The gather and sum run in a compiled kernel (:mod:`vgd_ros.core.fusion.kernels`) or, with
``compiled=False``, in numpy; both do the same float32 operations in the same order and give
bit-identical grids.

References:
    J.-S. Franco and E. Boyer, "Fusion of multi-view silhouette cues using a space occupancy
    grid", ICCV 2005.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vgd_ros.core.fusion import kernels as occupancy_kernels
from vgd_ros.core.types import CameraModel, GridGeometry, OccupancyGrid, Rig, Silhouettes

__all__ = ["FusionParams", "OccupancyFusion", "grid_from_bounds"]

_OUTSIDE_VIEW = ("ignore", "empty")
# Levels of the foreground probability (P x 255, as mono8), then the two sentinel levels.
_TOP_LEVEL = 255
_OUTSIDE_LEVEL = _TOP_LEVEL + 1
_FORCED_EMPTY_LEVEL = _TOP_LEVEL + 2
# A table entry is pixel | offset << _PIXEL_BITS; the LUT index is the pixel's level + offset.
_PIXEL_BITS = int(occupancy_kernels.PIXEL_BITS)
_PIXEL_MASK = int(occupancy_kernels.PIXEL_MASK)
# The largest image: its pixels and the sentinels' pixel after them fit the mask.
_MAX_PIXELS = _PIXEL_MASK
# Term of a voxel with too few views, per camera: tanh saturates to exactly -1, so P == 0.
_FORCED_EMPTY = np.float32(-5e3)
# Points are projected in batches of this many voxels while the tables are built.
_BUILD_BATCH = 1 << 18


# The smallest distance of P_D and P_FA from 0 and 1 (see FusionParams).
_MIN_PROBABILITY = 1e-6


@dataclass(frozen=True)
class FusionParams:
    """Parameters of :class:`OccupancyFusion`.

    Attributes:
        p_detection: P_D, probability that an occupied voxel's pixel is foreground, in (0, 1):
            high, as a missed detection is rare.
        p_false_alarm: P_FA, probability that an empty voxel's pixel is foreground, in (0, 1),
            below ``p_detection``. High: an empty voxel near the object often lies in its
            visual cone and projects onto its silhouette, so a foreground pixel says little
            (log(P_D / P_FA) = +0.68 by default) while a background one vetoes
            (log((1 - P_D) / (1 - P_FA)) = -3.9): the grid approaches the visual hull. With
            P_D = 1 - P_FA instead (e.g. 0.9 / 0.1) each view is a ±log 9 vote and a fixed
            threshold keeps more voxels the more cameras there are (IoU with the true volume
            0.74 / 0.50 / 0.43 for 4 / 8 / 16 cameras at threshold 0.99, against 0.78 / 0.90 /
            0.85 for the defaults; ``bench/quality_occupancy.py``).
        threshold: probability at or above which a voxel counts as occupied (recorded in the
            grid). With binary silhouettes and the default rates, k foreground and m background
            views give log-odds 0.68 k - 3.9 m, and 0.9 (log-odds 2.2) needs at least 4
            foreground views and none in background, up to 8 cameras; from 9 foreground views
            on, one background view (a missed detection) is tolerated, from 15 on, two. Above
            0.94, a ring of 4 cameras can never make a voxel occupied.
        outside_view: what a camera contributes to a voxel outside its image or behind it:
            ``"ignore"`` (nothing, DESIGN §4.1) or ``"empty"`` (a background observation, which
            carves everything outside the camera's field of view).
        min_views: voxels seen by fewer cameras of the rig get probability 0: a single view does
            not localise anything in depth. Counted on the rig, not per frame.
        chunk_voxels: voxels fused per chunk; sized so the chunk's buffers stay in L2 cache.
        compiled: gather and sum with the compiled kernel; false runs the numpy reference path
            (bit-identical output, 4 to 5 times slower).
    """

    p_detection: float = 0.99
    p_false_alarm: float = 0.5
    threshold: float = 0.9
    outside_view: str = "ignore"
    min_views: int = 2
    chunk_voxels: int = 32768
    compiled: bool = True

    def __post_init__(self) -> None:
        for name in ("p_detection", "p_false_alarm", "threshold"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {value!r}")
        for name in ("p_detection", "p_false_alarm"):
            # The per-level terms are float32: closer to 0 or 1, a term's denominator cancels
            # to 0 and its log-odds to infinity.
            value = getattr(self, name)
            if not _MIN_PROBABILITY <= value <= 1.0 - _MIN_PROBABILITY:
                raise ValueError(
                    f"{name} must be in [{_MIN_PROBABILITY:g}, {1 - _MIN_PROBABILITY:g}] "
                    f"(float32 log-odds), got {value!r}"
                )
        if not self.p_false_alarm < self.p_detection:
            raise ValueError(
                f"p_false_alarm must be below p_detection ({self.p_detection!r}), "
                f"got {self.p_false_alarm!r}"
            )
        if self.outside_view not in _OUTSIDE_VIEW:
            raise ValueError(
                f"outside_view must be one of {_OUTSIDE_VIEW}, got {self.outside_view!r}"
            )
        if self.min_views < 0:
            raise ValueError(f"min_views must be >= 0, got {self.min_views!r}")
        if self.chunk_voxels < 1:
            raise ValueError(f"chunk_voxels must be >= 1, got {self.chunk_voxels!r}")


def grid_from_bounds(
    lo: Sequence[float] | np.ndarray, hi: Sequence[float] | np.ndarray, resolution: float
) -> GridGeometry:
    """The grid of cubic voxels of edge ``resolution`` whose cells tile the box [lo, hi].

    Args:
        lo, hi: (3,) opposite corners of the box in the world frame, metres, ``lo < hi``.
        resolution: voxel edge length, metres.

    Returns:
        A grid whose first cell starts at ``lo``; it has ``ceil((hi - lo) / resolution)`` cells
        per axis, so its cells cover the box (the last cell may stick out by less than a voxel).
    """
    lo_a = np.asarray(lo, dtype=float)
    hi_a = np.asarray(hi, dtype=float)
    if lo_a.shape != (3,) or hi_a.shape != (3,):
        raise ValueError(f"lo and hi must have shape (3,), got {lo!r} and {hi!r}")
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0, got {resolution!r}")
    if not np.all(hi_a > lo_a):
        raise ValueError(f"hi must exceed lo on every axis, got lo={lo!r} hi={hi!r}")
    # The tolerance keeps an exact multiple of the resolution from gaining a cell to rounding.
    n = np.ceil((hi_a - lo_a) / resolution - 1e-9).astype(int)
    shape = (int(n[0]), int(n[1]), int(n[2]))
    return GridGeometry(origin=lo_a + 0.5 * resolution, resolution=float(resolution), shape=shape)


def _view_radius(camera: CameraModel) -> float:
    """Largest undistorted normalised radius ``|(x, y)| / z`` of a point the camera may see.

    Two limits, for a lens with distortion (none: infinite): the radial polynomial's monotone
    range — beyond it the polynomial folds back and maps points far outside the field of view
    into the image — and twice the undistorted radius of the image's farthest corner, beyond
    which no point of the field of view lies; this bounds the tangential terms too, which grow
    with the radius squared and fold a point from the side of the camera into the image.
    """
    d = np.zeros(8)
    d[: min(8, len(camera.D))] = np.asarray(camera.D, dtype=float)[:8]
    if not np.any(d):
        return np.inf
    k1, k2, _, _, k3, k4, k5, k6 = d
    # The farthest image corner in normalised (distorted) coordinates.
    K = camera.K
    corners_u = np.array([-0.5, camera.width - 0.5])
    corners_v = np.array([-0.5, camera.height - 0.5])
    yd = (corners_v - K[1, 2]) / K[1, 1]
    xd = (corners_u[:, None] - K[0, 2] - K[0, 1] * yd[None, :]) / K[0, 0]
    corner = float(np.sqrt(np.max(xd**2 + yd[None, :] ** 2)))
    r = np.linspace(0.0, max(10.0, 4.0 * corner), 100_001)
    r2 = r * r
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / den
    bad = (np.diff(rd) <= 0) | (den[1:] <= 0)
    monotone = float(r[np.argmax(bad)]) if np.any(bad) else np.inf
    # The undistorted radius of the corner, on the monotone part of the polynomial.
    reach = np.flatnonzero((rd >= corner) & (r < monotone))
    corner_undistorted = float(r[reach[0]]) if reach.size else monotone
    return min(monotone, 2.0 * corner_undistorted)


def _pixel_table(camera: CameraModel, geometry: GridGeometry, table: np.ndarray) -> np.ndarray:
    """Write the flat pixel index of every voxel centre in ``camera``; return which are seen.

    Voxels are in grid order, x fastest. The index of the nearest pixel is ``v * width + u``;
    unseen voxels (behind the camera, outside the image, or beyond :func:`_view_radius`) get
    ``width * height``.

    Args:
        camera: the camera.
        geometry: the grid.
        table: (n_voxels,) int32 output.
    """
    nx, ny, nz = geometry.shape
    n = nx * ny * nz
    w, h = camera.width, camera.height
    r_max = _view_radius(camera)
    seen = np.empty(n, dtype=bool)
    for s in range(0, n, _BUILD_BATCH):
        flat = np.arange(s, min(n, s + _BUILD_BATCH))
        idx = np.stack([flat % nx, (flat // nx) % ny, flat // (nx * ny)], axis=1)
        pts = geometry.centers(idx)
        uv, depth = camera.project(pts)
        with np.errstate(invalid="ignore"):
            # Pixel centres sit at integer coordinates, so the nearest pixel is floor(x + 1/2).
            u = np.floor(uv[:, 0] + 0.5)
            v = np.floor(uv[:, 1] + 0.5)
            ok = (depth > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
            if np.isfinite(r_max):
                cam = pts @ camera.R.T + camera.t
                r2 = (cam[:, 0] ** 2 + cam[:, 1] ** 2) / cam[:, 2] ** 2
                ok &= r2 < r_max**2
        pix = np.where(ok, v * w + u, w * h)
        table[s : s + len(flat)] = pix
        seen[s : s + len(flat)] = ok
    return seen


class OccupancyFusion:
    """Franco-Boyer occupancy fusion over a static rig and grid.

    The voxel → pixel tables are built in the constructor (about 0.1 s per camera per million
    voxels); build a new instance when the calibration or the grid changes. ``update`` reuses
    per-camera buffers: an instance is not thread-safe.

    Args:
        rig: the calibrated cameras; silhouettes are matched to them by name.
        geometry: the voxel grid.
        params: fusion parameters.

    References:
        Franco and Boyer, ICCV 2005 (see the module docstring).
    """

    def __init__(
        self, rig: Rig, geometry: GridGeometry, params: FusionParams | None = None
    ) -> None:
        self._params = params if params is not None else FusionParams()
        if not rig.cameras:
            raise ValueError(f"rig.cameras must not be empty, got {rig.cameras!r}")
        if len(set(rig.names)) != len(rig.names):
            raise ValueError(f"rig camera names must be distinct, got {rig.names!r}")
        if any(n < 1 for n in geometry.shape) or len(geometry.shape) != 3:
            raise ValueError(f"geometry.shape must be 3 positive sizes, got {geometry.shape!r}")
        self._rig = rig
        self._geometry = geometry
        p = self._params
        self._index = {cam.name: i for i, cam in enumerate(rig.cameras)}
        n = int(np.prod(geometry.shape))
        hw = np.array([c.width * c.height for c in rig.cameras])
        if hw.max() > _MAX_PIXELS:
            raise ValueError(
                f"camera images must have at most {_MAX_PIXELS} pixels, got {int(hw.max())} "
                f"({rig.cameras[int(hw.argmax())].name!r})"
            )
        # Even length: the kernel reads the entries of two voxels at once (the pad is not used).
        self._tables = np.empty((len(rig.cameras), n + n % 2), dtype=np.uint32)
        self._view_count = np.zeros(n, dtype=np.int32)
        pixels = np.empty(n, dtype=np.int32)
        for i, cam in enumerate(rig.cameras):
            seen = _pixel_table(cam, geometry, pixels)
            self._view_count += seen
            table = self._tables[i]
            table[:n] = pixels
            table[n:] = hw[i]
            table[:n][~seen] = hw[i] | _OUTSIDE_LEVEL << _PIXEL_BITS
        weak = self._view_count < p.min_views
        self._tables[:, :n][:, weak] = (hw | _FORCED_EMPTY_LEVEL << _PIXEL_BITS)[:, None]
        # Whether each block of the kernel's SUB_CHUNK voxels has an entry with an offset.
        sub = occupancy_kernels.SUB_CHUNK
        self._offsets = np.zeros((len(rig.cameras), -(-self._tables.shape[1] // sub)), bool)
        for i, table in enumerate(self._tables):
            self._offsets[i, np.flatnonzero(table >> _PIXEL_BITS) // sub] = True
        # The sentinels' pixel sits in every camera's level image, right after its pixels, and
        # stays at level 0 (written once, here).
        self._levels = np.zeros((len(rig.cameras), int(hw.max()) + 1), dtype=np.uint8)
        self._lut = self._level_terms()
        # Scratch of the numpy path, reused so no frame pays for fresh pages.
        self._chunk_pixels = np.empty(p.chunk_voxels, dtype=np.uint32)
        self._chunk_index = np.empty(p.chunk_voxels, dtype=np.uint32)
        self._chunk_levels = np.empty(p.chunk_voxels, dtype=np.uint8)
        self._chunk_terms = np.empty(p.chunk_voxels, dtype=np.float32)
        self._scratch = np.empty(int(hw.max()), dtype=np.float32)

    @property
    def rig(self) -> Rig:
        return self._rig

    @property
    def geometry(self) -> GridGeometry:
        return self._geometry

    @property
    def params(self) -> FusionParams:
        return self._params

    @property
    def view_count(self) -> np.ndarray:
        """Number of cameras whose image contains each voxel centre, int32, ``geometry.shape``."""
        return self._view_count.reshape(self._geometry.shape, order="F")

    @property
    def min_cameras(self) -> int:
        """The fewest cameras of a set that can make a voxel occupied: the sum of that many
        full-foreground votes, log(P_D / P_FA) each, reaches the threshold's log-odds (4 with
        the defaults). A set of fewer comes out empty whatever its images show, so the callers
        leave out a partial set of fewer (one of 3 cameras of 4 published an empty grid, and the
        model took it for every object gone)."""
        p = self._params
        vote = math.log(p.p_detection / p.p_false_alarm)
        needed = math.log(p.threshold / (1.0 - p.threshold)) if p.threshold < 1 else math.inf
        if needed <= 0:
            return 1
        if vote <= 0:
            return len(self._rig.cameras) + 1
        return max(1, math.ceil(needed / vote - 1e-9))

    def max_probability(self, n_cameras: int) -> float:
        """The occupancy probability that ``n_cameras`` full-foreground views give a voxel (and
        no other view): the most such a set can reach."""
        p = self._params
        return 1.0 / (1.0 + (p.p_false_alarm / p.p_detection) ** n_cameras)

    def too_few_cameras(self) -> str | None:
        """Why no voxel can ever be filled, where the whole rig has fewer cameras than
        :attr:`min_cameras` (None otherwise): a sentence for a warning, with the way out."""
        cameras = len(self._rig.cameras)
        if cameras >= self.min_cameras:
            return None
        return (
            f"the rig has {cameras} cameras, but a voxel needs the votes of {self.min_cameras} "
            f"to reach fusion.threshold {self._params.threshold:g}: {cameras} full-foreground "
            f"views give at most P = {self.max_probability(cameras):.3f}, so every grid is "
            "empty; a fusion.threshold below that lets this rig fill voxels (a looser hull), or "
            "add cameras"
        )

    def can_fill(self, n_cameras: int) -> bool:
        """Whether a set of ``n_cameras`` of the rig is worth fusing: at least
        :attr:`min_cameras`, or the whole rig (a rig too small for the threshold still gives its
        empty grids, which the callers report)."""
        return n_cameras >= min(self.min_cameras, len(self._rig.cameras))

    def _level_terms(self) -> np.ndarray:
        """Half the log ratio of every level, then the outside and forced-empty terms, float32.

        Half, because sigmoid(x) = (1 + tanh(x / 2)) / 2 and halving is exact in floating
        point: the sum of the halves is exactly half the sum. Level k stands for
        f = float32(k) / 255, the value the messages and the ingest stage decode.
        """
        p = self._params
        f = np.arange(_TOP_LEVEL + 1, dtype=np.float32) / np.float32(_TOP_LEVEL)
        num = f * np.float32(2 * p.p_detection - 1) + np.float32(1 - p.p_detection)
        den = f * np.float32(2 * p.p_false_alarm - 1) + np.float32(1 - p.p_false_alarm)
        terms = np.empty(_FORCED_EMPTY_LEVEL + 1, dtype=np.float32)
        terms[: _TOP_LEVEL + 1] = np.log(num / den) * np.float32(0.5)
        terms[_OUTSIDE_LEVEL] = terms[0] if p.outside_view == "empty" else 0.0
        terms[_FORCED_EMPTY_LEVEL] = _FORCED_EMPTY
        return terms

    def _fill(self, cam: CameraModel, image: np.ndarray) -> None:
        """Write the level image of ``image`` into the camera's row (sentinels untouched)."""
        if image.shape != (cam.height, cam.width):
            raise ValueError(
                f"silhouette of camera {cam.name!r} must have shape "
                f"{(cam.height, cam.width)}, got {image.shape!r}"
            )
        row = self._levels[self._index[cam.name], : cam.width * cam.height]
        if image.dtype == np.uint8:
            if self._params.compiled:
                occupancy_kernels.quantize_uint8(image, row)
            else:
                row[:] = image.ravel()
            return
        if not np.issubdtype(image.dtype, np.floating):
            raise ValueError(
                f"silhouette of camera {cam.name!r} must be float or uint8, got {image.dtype}"
            )
        f = image.astype(np.float32, copy=False)
        if self._params.compiled:
            occupancy_kernels.quantize_float(f, row)
            return
        q = self._scratch[: f.size].reshape(f.shape)
        np.multiply(f, np.float32(_TOP_LEVEL), out=q)
        np.rint(q, out=q)
        np.fmax(q, np.float32(0), out=q)  # fmax, not maximum: NaN reads as level 0
        np.fmin(q, np.float32(_TOP_LEVEL), out=q)
        row[:] = q.ravel()

    def _fuse(self, silhouettes: Silhouettes, *, probability: bool) -> np.ndarray:
        by_name = dict(zip(silhouettes.names, silhouettes.probabilities, strict=True))
        present = [cam for cam in self._rig.cameras if cam.name in by_name]
        if not present:
            raise ValueError(
                f"silhouettes.names must include a camera of the rig {self._rig.names!r}, "
                f"got {silhouettes.names!r}"
            )
        for cam in present:
            self._fill(cam, np.asarray(by_name[cam.name]))
        cameras = np.array([self._index[cam.name] for cam in present], dtype=np.int64)
        n = self._view_count.size
        out = np.empty(n, dtype=np.float32)
        step = self._params.chunk_voxels
        for s in range(0, n, step):
            acc = out[s : s + step]
            if self._params.compiled:
                occupancy_kernels.gather_sum(
                    self._tables, self._levels, self._lut, self._offsets, cameras, acc,
                    s, s + len(acc),
                )  # fmt: skip
            else:
                self._gather_sum_numpy(cameras, acc, s)
            if probability:
                # The sums are half the log-odds: P = (1 + tanh(sum)) / 2, computed while the
                # chunk is in cache; tanh saturates without the overflow warnings of exp.
                np.tanh(acc, out=acc)
                if self._params.compiled:
                    occupancy_kernels.half_plus_half(acc)
                else:
                    acc *= np.float32(0.5)
                    acc += np.float32(0.5)
            else:
                acc += acc  # doubling is exact
        return out.reshape(self._geometry.shape, order="F")

    def _gather_sum_numpy(self, cameras: np.ndarray, acc: np.ndarray, start: int) -> None:
        """The reference of :func:`occupancy_kernels.gather_sum`: one camera at a time."""
        m = len(acc)
        pixels, index = self._chunk_pixels[:m], self._chunk_index[:m]
        levels, terms = self._chunk_levels[:m], self._chunk_terms[:m]
        for k, c in enumerate(cameras):
            entries = self._tables[c, start : start + m]
            np.bitwise_and(entries, _PIXEL_MASK, out=pixels)
            # mode="clip" skips numpy's per-index error path; the tables are in range anyway.
            np.take(self._levels[c], pixels, out=levels, mode="clip")
            np.right_shift(entries, _PIXEL_BITS, out=index)
            np.add(index, levels, out=index)
            np.take(self._lut, index, out=acc if k == 0 else terms, mode="clip")
            if k > 0:
                acc += terms

    def log_odds(self, silhouettes: Silhouettes) -> np.ndarray:
        """Posterior log-odds log(P / (1 - P)) of every voxel, float32, ``geometry.shape``.

        Same inputs and conventions as :meth:`update`; voxels with fewer than ``min_views``
        views get a large negative value.
        """
        return self._fuse(silhouettes, probability=False)

    def update(self, silhouettes: Silhouettes) -> OccupancyGrid:
        """Fuse one synchronized set of foreground probabilities.

        Args:
            silhouettes: one (height, width) image per camera, matched to the rig by name;
                float values are read as probabilities to 8 bits (clipped to [0, 1], NaN as
                0), uint8 values as P × 255. A rig camera absent from the set contributes
                nothing; names not in the rig are ignored.

        Returns:
            The grid at ``silhouettes.stamp_ns``; ``probability`` is float32 of shape
            ``geometry.shape``, Fortran-ordered (x fastest, as in the message).
        """
        grid = self._fuse(silhouettes, probability=True)
        return OccupancyGrid(
            stamp_ns=silhouettes.stamp_ns,
            geometry=self._geometry,
            probability=grid,
            threshold=self._params.threshold,
        )
