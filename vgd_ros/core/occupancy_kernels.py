"""Compiled (numba) voxel kernels of :mod:`vgd_ros.core.occupancy`.

Each kernel does exactly the float32 operations of the numpy reference path in
:class:`~vgd_ros.core.occupancy.OccupancyFusion`, in the same order and without fastmath, so
both paths give bit-identical grids (``test/core/test_occupancy.py`` checks it).

Indices are cast to unsigned before indexing: numba then drops the negative-index wrap-around
code it emits for signed indices, which otherwise doubles the instructions of the gather loop.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["gather_sum", "half_plus_half", "quantize_float", "quantize_uint8"]

# Voxels summed per pass over a group of cameras: the float32 partial sums (8 KiB) stay in L1.
_SUB_CHUNK = 2048


@numba.njit(cache=True)
def quantize_float(image: np.ndarray, levels: np.ndarray) -> None:
    """``levels[v * W + u] = rint(clip(image[v, u] * 255, 0, 255))``; NaN reads as 0.

    Args:
        image: (H, W) float32 foreground probabilities.
        levels: (>= H * W,) uint16 output, row-major pixel order.
    """
    h, w = image.shape
    scale = np.float32(255.0)
    top = np.float32(255.0)
    for y in range(h):
        row = np.uint64(y * w)
        for x in range(w):
            q = np.rint(image[y, x] * scale)
            if q > top:
                q = top
            if not q >= 0:  # negative or NaN
                q = np.float32(0.0)
            levels[row + np.uint64(x)] = np.uint16(q)


@numba.njit(cache=True)
def quantize_uint8(image: np.ndarray, levels: np.ndarray) -> None:
    """``levels[v * W + u] = image[v, u]`` for an (H, W) uint8 image (already P x 255)."""
    h, w = image.shape
    for y in range(h):
        row = np.uint64(y * w)
        for x in range(w):
            levels[row + np.uint64(x)] = image[y, x]


@numba.njit(cache=True)
def gather_sum(
    tables: np.ndarray,
    levels: np.ndarray,
    lut: np.ndarray,
    cameras: np.ndarray,
    out: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """``out[v - start] = sum of lut[levels[c, tables[c, v]]]`` over ``cameras``, in order.

    Args:
        tables: (n_cameras, n_voxels) uint32 pixel index of every voxel in each camera.
        levels: (n_cameras, n_pixels) uint16 level image of each camera (a LUT index).
        lut: (n_levels,) float32 contribution of each level.
        cameras: int64 rows of ``tables`` and ``levels`` to sum, in summation order (>= 1).
        out: (stop - start,) float32 sums of voxels ``start`` to ``stop``.
        start, stop: voxel range.

    The sum runs left to right, (((a + b) + c) + d) + ..., the order of the numpy path, which
    adds one camera at a time. Four table and level rows per pass keep the pointers in
    registers while the loads of different voxels overlap.
    """
    n_cams = cameras.size
    for a in range(start, stop, _SUB_CHUNK):
        b = min(stop, a + _SUB_CHUNK)
        m = b - a
        acc = out[a - start : b - start]
        c = 0
        while c + 4 <= n_cams:
            t0 = tables[cameras[c], a:b]
            t1 = tables[cameras[c + 1], a:b]
            t2 = tables[cameras[c + 2], a:b]
            t3 = tables[cameras[c + 3], a:b]
            l0 = levels[cameras[c]]
            l1 = levels[cameras[c + 1]]
            l2 = levels[cameras[c + 2]]
            l3 = levels[cameras[c + 3]]
            if c == 0:
                for i in range(m):
                    v = np.uint64(i)
                    s = lut[l0[t0[v]]] + lut[l1[t1[v]]]
                    s = s + lut[l2[t2[v]]]
                    acc[v] = s + lut[l3[t3[v]]]
            else:
                for i in range(m):
                    v = np.uint64(i)
                    s = acc[v] + lut[l0[t0[v]]]
                    s = s + lut[l1[t1[v]]]
                    s = s + lut[l2[t2[v]]]
                    acc[v] = s + lut[l3[t3[v]]]
            c += 4
        while c < n_cams:
            t0 = tables[cameras[c], a:b]
            l0 = levels[cameras[c]]
            if c == 0:
                for i in range(m):
                    v = np.uint64(i)
                    acc[v] = lut[l0[t0[v]]]
            else:
                for i in range(m):
                    v = np.uint64(i)
                    acc[v] = acc[v] + lut[l0[t0[v]]]
            c += 1


@numba.njit(cache=True)
def half_plus_half(values: np.ndarray) -> None:
    """``values = values * 0.5 + 0.5`` in place, float32: the end of the sigmoid after tanh.

    One pass instead of numpy's two; two roundings, as numpy's (no fastmath: not fused).
    """
    half = np.float32(0.5)
    for i in range(values.size):
        v = np.uint64(i)
        values[v] = values[v] * half + half
