"""Compiled (numba) voxel kernels of :mod:`vgd_ros.core.fusion.occupancy`.

Each kernel does exactly the float32 operations of the numpy reference path in
:class:`~vgd_ros.core.fusion.occupancy.OccupancyFusion`, in the same order and without fastmath, so
both paths give bit-identical grids (``test/core/test_occupancy.py`` checks it).

Indices are cast to unsigned before indexing: numba then drops the negative-index wrap-around
code it emits for signed indices, which otherwise doubles the instructions of the gather loop.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "PIXEL_BITS",
    "PIXEL_MASK",
    "SUB_CHUNK",
    "gather_sum",
    "half_plus_half",
    "quantize_float",
    "quantize_uint8",
]

# Voxels summed per pass over a group of cameras: the float32 partial sums (8 KiB) stay in L1.
SUB_CHUNK = 2048
# A table entry is a pixel index in its low PIXEL_BITS bits and, above them, an offset added to
# the pixel's level to index the LUT (256 and 257: the outside and forced-empty terms). 23 bits
# leave room for offset 257 in 32 bits and index images of up to 2^23 - 1 pixels (4K UHD fits).
PIXEL_BITS = np.uint64(23)
PIXEL_MASK = np.uint64((1 << 23) - 1)


@numba.njit(cache=True)
def quantize_float(image: np.ndarray, levels: np.ndarray) -> None:
    """``levels[v * W + u] = rint(clip(image[v, u] * 255, 0, 255))``; NaN reads as 0.

    Args:
        image: (H, W) float32 foreground probabilities.
        levels: (>= H * W,) uint8 output, row-major pixel order.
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
            levels[row + np.uint64(x)] = np.uint8(q)


@numba.njit(cache=True)
def quantize_uint8(image: np.ndarray, levels: np.ndarray) -> None:
    """``levels[v * W + u] = image[v, u]`` for an (H, W) uint8 image (already P x 255)."""
    h, w = image.shape
    for y in range(h):
        row = np.uint64(y * w)
        for x in range(w):
            levels[row + np.uint64(x)] = image[y, x]


@numba.njit(cache=True, inline="always")
def _term(lut: np.ndarray, levels: np.ndarray, entry: np.uint64) -> np.float32:
    """The LUT term of a table entry: its pixel's level plus the entry's LUT offset."""
    return lut[np.uint64(levels[entry & PIXEL_MASK]) + (entry >> PIXEL_BITS)]


@numba.njit(cache=True, inline="always")
def _pixel_term(lut: np.ndarray, levels: np.ndarray, entry: np.uint64) -> np.float32:
    """:func:`_term` of an entry without a LUT offset: one fewer mask, shift and add."""
    return lut[levels[entry]]


@numba.njit(cache=True, inline="always")
def _four_first(term, t0, t1, t2, t3, l0, l1, l2, l3, lut, acc, pairs) -> None:
    """``acc = t(c0) + t(c1) + t(c2) + t(c3)`` over ``pairs`` pairs of voxels.

    The two voxels of a pair are summed side by side, one camera's entry at a time: one entry
    is live at once, so the loop's pointers stay in registers (holding the four entries spilled
    three pointers to the stack and added their reloads to a load-bound loop).
    """
    low = np.uint64(0xFFFFFFFF)
    high = np.uint64(32)
    for i in range(pairs):
        p = np.uint64(i)
        x = t0[p]
        s = term(lut, l0, x & low)
        r = term(lut, l0, x >> high)
        x = t1[p]
        s = s + term(lut, l1, x & low)
        r = r + term(lut, l1, x >> high)
        x = t2[p]
        s = s + term(lut, l2, x & low)
        r = r + term(lut, l2, x >> high)
        x = t3[p]
        acc[2 * p] = s + term(lut, l3, x & low)
        acc[2 * p + 1] = r + term(lut, l3, x >> high)


@numba.njit(cache=True, inline="always")
def _four_add(term, t0, t1, t2, t3, l0, l1, l2, l3, lut, acc, pairs) -> None:
    """``acc = acc + t(c0) + t(c1) + t(c2) + t(c3)``, left to right, over ``pairs`` pairs."""
    low = np.uint64(0xFFFFFFFF)
    high = np.uint64(32)
    for i in range(pairs):
        p = np.uint64(i)
        x = t0[p]
        s = acc[2 * p] + term(lut, l0, x & low)
        r = acc[2 * p + 1] + term(lut, l0, x >> high)
        x = t1[p]
        s = s + term(lut, l1, x & low)
        r = r + term(lut, l1, x >> high)
        x = t2[p]
        s = s + term(lut, l2, x & low)
        r = r + term(lut, l2, x >> high)
        x = t3[p]
        acc[2 * p] = s + term(lut, l3, x & low)
        acc[2 * p + 1] = r + term(lut, l3, x >> high)


@numba.njit(cache=True)
def _sum_one(tables, levels, lut, cameras, v) -> np.float32:
    """The sum of voxel ``v`` over ``cameras``, in order: the odd voxel at a range's end."""
    s = _term(lut, levels[cameras[0]], np.uint64(tables[cameras[0], v]))
    for k in range(1, cameras.size):
        s = s + _term(lut, levels[cameras[k]], np.uint64(tables[cameras[k], v]))
    return s


@numba.njit(cache=True)
def gather_sum(
    tables: np.ndarray,
    levels: np.ndarray,
    lut: np.ndarray,
    offsets: np.ndarray,
    cameras: np.ndarray,
    out: np.ndarray,
    start: int,
    stop: int,
) -> None:
    """``out[v - start] = sum of lut[levels[c, pixel] + offset]`` over ``cameras``, in order.

    Args:
        tables: (n_cameras, even n >= n_voxels) uint32 entries, ``pixel | offset << PIXEL_BITS``.
        levels: (n_cameras, n_pixels) uint8 level image of each camera.
        lut: (n_levels,) float32 term of each LUT index.
        offsets: (n_cameras, ceil(n / SUB_CHUNK)) bool, whether a block of ``SUB_CHUNK`` voxels
            holds an entry with a non-zero offset in that camera.
        cameras: int64 rows of ``tables`` and ``levels`` to sum, in summation order (>= 1).
        out: (stop - start,) float32 sums of voxels ``start`` to ``stop``.
        start, stop: voxel range.

    The sum runs left to right, (((a + b) + c) + d) + ..., the order of the numpy path, which
    adds one camera at a time. The voxels go by blocks of ``SUB_CHUNK``, whose partial sums stay
    in L1 while four cameras at a time are added (four table and level rows keep their pointers
    in registers); the entries of two neighbouring voxels are read in one 64-bit load, as the
    kernel is bound by its loads; a block whose entries have no offset skips the decoding.
    """
    n_cams = cameras.size
    pairs_of = tables.view(np.uint64)
    low = np.uint64(0xFFFFFFFF)
    high = np.uint64(32)
    base = start
    # Pairs start at even voxels (the low half of a little-endian 64-bit pair): an odd voxel at
    # either end is summed alone.
    if start % 2 == 1 and start < stop:
        out[0] = _sum_one(tables, levels, lut, cameras, start)
        start += 1
    if stop % 2 == 1 and start < stop:
        out[stop - 1 - base] = _sum_one(tables, levels, lut, cameras, stop - 1)
        stop -= 1
    a = start
    while a < stop:
        # Blocks are aligned on multiples of SUB_CHUNK (even), whatever the range's start.
        block = a // SUB_CHUNK
        b = min(stop, (block + 1) * SUB_CHUNK)
        pairs = (b - a) // 2
        acc = out[a - base : b - base]
        p0 = a // 2
        p1 = b // 2
        c = 0
        while c + 4 <= n_cams:
            r0, r1, r2, r3 = cameras[c], cameras[c + 1], cameras[c + 2], cameras[c + 3]
            t0, t1 = pairs_of[r0, p0:p1], pairs_of[r1, p0:p1]
            t2, t3 = pairs_of[r2, p0:p1], pairs_of[r3, p0:p1]
            l0, l1, l2, l3 = levels[r0], levels[r1], levels[r2], levels[r3]
            plain = not (offsets[r0, block] or offsets[r1, block])
            plain = plain and not (offsets[r2, block] or offsets[r3, block])
            if c == 0 and plain:
                _four_first(_pixel_term, t0, t1, t2, t3, l0, l1, l2, l3, lut, acc, pairs)
            elif c == 0:
                _four_first(_term, t0, t1, t2, t3, l0, l1, l2, l3, lut, acc, pairs)
            elif plain:
                _four_add(_pixel_term, t0, t1, t2, t3, l0, l1, l2, l3, lut, acc, pairs)
            else:
                _four_add(_term, t0, t1, t2, t3, l0, l1, l2, l3, lut, acc, pairs)
            c += 4
        while c < n_cams:
            t0 = pairs_of[cameras[c], p0:p1]
            l0 = levels[cameras[c]]
            if c == 0:
                for i in range(pairs):
                    p = np.uint64(i)
                    acc[2 * p] = _term(lut, l0, t0[p] & low)
                    acc[2 * p + 1] = _term(lut, l0, t0[p] >> high)
            else:
                for i in range(pairs):
                    p = np.uint64(i)
                    acc[2 * p] = acc[2 * p] + _term(lut, l0, t0[p] & low)
                    acc[2 * p + 1] = acc[2 * p + 1] + _term(lut, l0, t0[p] >> high)
            c += 1
        a = b


@numba.njit(cache=True)
def half_plus_half(values: np.ndarray) -> None:
    """``values = values * 0.5 + 0.5`` in place, float32: the end of the sigmoid after tanh.

    One pass instead of numpy's two; two roundings, as numpy's (no fastmath: not fused).
    """
    half = np.float32(0.5)
    for i in range(values.size):
        v = np.uint64(i)
        values[v] = values[v] * half + half
