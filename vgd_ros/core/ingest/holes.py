"""Small holes in a camera's foreground, filled before the fusion sees them.

The fusion's default rates make one background view a veto (Franco & Boyer with P_D 0.99: a
view at probability 0 subtracts 3.9 from the log-odds, eight foreground views add 5.5), so a
hole in one silhouette, where the subject's colour matches the background or a mask is ragged,
carves a tunnel through the whole volume. Measured with exact silhouettes of the dancer
(8 cameras, 320×240, three instants) with 5 % of each silhouette knocked out in discs of about
12 pixels: voxel IoU with the body 0.86 → 0.60 and ARI 0.81 → 0.16; with the enclosed holes of
up to 30 pixels filled, 0.78 and 0.78, and the clean silhouettes unchanged (ARI 0.807 →
0.806). Lowering P_D to 0.9 instead (one veto forgiven among 8 views) gave 0.74 / 0.56 with
holes but cost the clean hull 0.86 → 0.74 IoU. Only holes enclosed by the foreground are filled:
a gap open to the background around the subject (between the legs, under an arm) is kept. About
0.7 ms a 640×480 image with 1 % of false-foreground specks (the labelling runs on the subject's
box only).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["fill_small_holes"]

#: Levels from this one up are foreground (P ≥ 0.5).
_FOREGROUND_LEVEL = 128


def fill_small_holes(levels: np.ndarray, max_area: int) -> np.ndarray:
    """``levels`` (uint8 P × 255, (H, W)) with every background region of at most ``max_area``
    pixels that the foreground encloses (4-connected background, 8-connected foreground) set
    to 255. Returns ``levels`` itself when there is nothing to fill, else a filled copy."""
    if max_area < 1:
        return levels
    foreground = levels >= _FOREGROUND_LEVEL
    box = _dense_box(foreground)
    if box is None:
        return levels
    # A region on the box's edge may reach the background outside it: it counts as open, so
    # the box may only leave holes unfilled, never fill a gap.
    background = np.ascontiguousarray(~foreground[box], dtype=np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(background, connectivity=4)
    height, width = background.shape
    x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    w, h = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
    enclosed = (x > 0) & (y > 0) & (x + w < width) & (y + h < height)
    enclosed &= stats[:, cv2.CC_STAT_AREA] <= max_area
    enclosed[0] = False  # label 0: the foreground itself
    if not enclosed.any():
        return levels
    filled = levels.copy()  # the input may be a read-only view of a message
    filled[box][enclosed[labels]] = 255
    return filled


#: Side of the blocks whose foreground share finds the subject (pixels), and that share.
_BLOCK = 8
_DENSE = 0.25


def _dense_box(foreground: np.ndarray) -> tuple[slice, slice] | None:
    """The bounding box, one block wider on each side, of the blocks of ``_BLOCK`` pixels at
    least ``_DENSE`` foreground: the subject, without the isolated false-foreground specks that
    would stretch a plain bounding box over the whole image (and the labelling with it, 1.7
    against 0.3 ms at 640×480). None without such a block."""
    height, width = foreground.shape
    share = cv2.resize(
        foreground.view(np.uint8), (max(1, width // _BLOCK), max(1, height // _BLOCK)),
        interpolation=cv2.INTER_AREA,
    )  # fmt: skip
    dense = share.astype(np.float32) >= _DENSE
    rows = np.flatnonzero(dense.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(dense.any(axis=0))
    sy, sx = height / dense.shape[0], width / dense.shape[1]
    top, bottom = int((rows[0] - 1) * sy), int(np.ceil((rows[-1] + 2) * sy))
    left, right = int((cols[0] - 1) * sx), int(np.ceil((cols[-1] + 2) * sx))
    return (slice(max(top, 0), min(bottom, height)), slice(max(left, 0), min(right, width)))
