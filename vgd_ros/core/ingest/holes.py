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
a gap open to the background around the subject (between the legs, under an arm) is kept.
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
    foreground = levels >= _FOREGROUND_LEVEL
    rows = np.flatnonzero(foreground.any(axis=1))
    if max_area < 1 or rows.size == 0:
        return levels
    cols = np.flatnonzero(foreground.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    # Outside the foreground's bounding box all is background: a region on the box's edge
    # reaches it, and is open.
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
