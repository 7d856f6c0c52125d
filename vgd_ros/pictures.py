"""Pictures of results: ellipsoids and joints over camera images, a 3D view, a contact sheet.

Plain OpenCV drawing on core types; ``vgd render`` feeds it from bags.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from vgd_ros.conversions.parts import PALETTE
from vgd_ros.core.model.state import ModelState
from vgd_ros.core.types import CameraModel, Ellipsoid, Joint, LabelledVoxels, OccupancyGrid

__all__ = ["caption", "contact_sheet", "draw_model", "draw_overlay", "draw_volume"]

#: Space left around the occupied voxels in the 3D views, metres.
VIEW_MARGIN_M = 0.25


def _bgr(index: int) -> tuple[int, int, int]:
    r, g, b = PALETTE[index % len(PALETTE)]
    return int(255 * b), int(255 * g), int(255 * r)


def _surface(e: Ellipsoid, n: int = 24) -> np.ndarray:
    """(n*n, 3) points on an ellipsoid's surface, world frame."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], -1).reshape(-1, 3)
    return e.center + sphere @ e.axes


def _outline(points_2d: np.ndarray) -> np.ndarray:
    return cv2.convexHull(np.round(points_2d).astype(np.int32))


def draw_overlay(
    image: np.ndarray,
    camera: CameraModel,
    ellipsoids: Sequence[Ellipsoid],
    joints: Sequence[Joint],
) -> np.ndarray:
    """The camera image (bgr8) with the ellipsoids' outlines and the joints projected on it."""
    canvas = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    fill = canvas.copy()
    for e in ellipsoids:
        uv, depth = camera.project(_surface(e))
        if np.all(depth > 0):
            hull = _outline(uv)
            cv2.fillConvexPoly(fill, hull, _bgr(e.id), lineType=cv2.LINE_AA)
            cv2.polylines(canvas, [hull], True, _bgr(e.id), 1, cv2.LINE_AA)
    canvas = cv2.addWeighted(fill, 0.35, canvas, 0.65, 0)
    centers = {e.id: e.center for e in ellipsoids}
    for j in joints:
        pts = np.array([j.position, centers[j.ellipsoid_a], centers[j.ellipsoid_b]])
        uv, depth = camera.project(pts)
        if np.all(depth > 0):
            p = np.round(uv).astype(int).tolist()
            for q in p[1:]:
                cv2.line(canvas, tuple(p[0]), tuple(q), (255, 255, 255), 1, cv2.LINE_AA)
            cv2.circle(canvas, tuple(p[0]), 3, (255, 255, 255), -1, cv2.LINE_AA)
    return canvas


def draw_volume(
    grid: OccupancyGrid,
    ellipsoids: Sequence[Ellipsoid],
    joints: Sequence[Joint],
    *,
    size: int = 480,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 20.0,
    links: bool = False,
    labelled: LabelledVoxels | None = None,
) -> np.ndarray:
    """An orthographic 3D view: occupied voxels (grey, shaded by depth) and ellipsoid outlines.

    Joints are white dots; with ``links``, each is also drawn as lines to the centres of its two
    ellipsoids (a kinematic tree; the decomposition's many contacts would clutter the view).
    With ``labelled`` (the frame's voxels with a part id each) the voxels are drawn in the
    colour of their label (grey: none) and the ellipsoids as outlines only.
    """
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    # View rotation: world z up → image up; looking from azimuth / elevation.
    right = np.array([np.cos(az), np.sin(az), 0.0])
    forward = np.array([-np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), -np.sin(el)])
    up = np.cross(right, forward)
    g = grid.geometry
    idx = np.argwhere(grid.occupied)
    if labelled is not None:
        occupied = np.asarray(labelled.points, dtype=float).reshape(-1, 3)
        idx = occupied
    elif idx.size:
        occupied = g.centers(idx)
    if idx.size:  # frame what is there: a person fills a fifth of a 2 m grid's view
        lo, hi = occupied.min(axis=0) - VIEW_MARGIN_M, occupied.max(axis=0) + VIEW_MARGIN_M
    else:
        lo = g.origin - g.resolution / 2
        hi = lo + g.resolution * np.array(g.shape)
    centre = (lo + hi) / 2
    scale = 0.9 * size / np.linalg.norm(hi - lo)

    def to_px(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rel = points - centre
        xy = np.stack([rel @ right, -(rel @ up)], axis=1) * scale + size / 2
        return xy, rel @ forward

    canvas = np.full((size, size, 3), 30, np.uint8)
    if idx.size:
        xy, depth = to_px(occupied)
        order = np.argsort(-depth)  # far first, so near voxels paint over them
        shade = np.interp(depth[order], (depth.min(), depth.max() + 1e-9), (230, 90))
        radius = max(1, round(0.5 * g.resolution * scale))
        colours = np.full((len(order), 3), 255.0)
        if labelled is not None:
            labels = np.asarray(labelled.labels)[order]
            colours[labels >= 0] = [_bgr(int(k)) for k in labels[labels >= 0]]
        colours = colours * (shade / 255.0)[:, None]
        for (x, y), c in zip(
            np.round(xy[order]).astype(int).tolist(), colours.astype(int).tolist()
        ):
            cv2.circle(canvas, (x, y), radius, tuple(c), -1)
    fill = canvas.copy()
    for e in ellipsoids:
        xy, _ = to_px(_surface(e))
        hull = _outline(xy)
        cv2.fillConvexPoly(fill, hull, _bgr(e.id), lineType=cv2.LINE_AA)
        cv2.polylines(canvas, [hull], True, _bgr(e.id), 1, cv2.LINE_AA)
    if labelled is None:
        canvas = cv2.addWeighted(fill, 0.45, canvas, 0.55, 0)
    centers = {e.id: e.center for e in ellipsoids}
    for j in joints:
        ends = [centers[j.ellipsoid_a], centers[j.ellipsoid_b]] if links else []
        xy, _ = to_px(np.array([j.position, *ends]))
        joint, *others = [tuple(q) for q in np.round(xy).astype(int).tolist()]
        for q in others:
            cv2.line(canvas, joint, q, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.circle(canvas, joint, 3, (255, 255, 255), -1)
    return canvas


def draw_model(
    grid: OccupancyGrid,
    state: ModelState,
    part_voxels: LabelledVoxels | None = None,
    **view: float,
) -> np.ndarray:
    """The Loose-Limbed model in the 3D view of :func:`draw_volume`: each part's ellipsoid in
    the colour of its id (stable over frames, as in the RViz markers) and the connections as
    joint → part centre lines, over the frame's occupied voxels — coloured by part with
    ``part_voxels`` (the model's voxel labels)."""
    parts = [
        Ellipsoid(
            id=p.id, center=p.position, axes=(p.rotation * p.semi_axes).T, n_voxels=0,
            empty_ratio=0.0, group=p.group,
        )
        for p in state.parts
    ]  # fmt: skip
    connections = [
        Joint(
            id=i, ellipsoid_a=c.part_a, ellipsoid_b=c.part_b, position=c.joint_world,
            v1=np.zeros(3), v2=np.zeros(3), n_contacts=0,
        )
        for i, c in enumerate(state.connections)
    ]  # fmt: skip
    return draw_volume(grid, parts, connections, links=True, labelled=part_voxels, **view)


def caption(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with ``text`` in white on a dark band along its top edge."""
    out = image.copy()
    scale = max(0.4, image.shape[1] / 800)
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    band = h + base + 8
    out[:band, : min(out.shape[1], w + 10)] //= 3
    cv2.putText(
        out, text, (5, h + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA
    )
    return out


def contact_sheet(
    images: Sequence[np.ndarray | None], *, columns: int = 4, width: int = 320
) -> np.ndarray:
    """Images scaled to ``width`` and tiled ``columns`` per row on a dark background; a None
    leaves its tile empty (to start a new row)."""
    if not any(img is not None for img in images):
        raise ValueError("contact_sheet needs at least one image, got none")
    tiles = [
        None if img is None
        else cv2.resize(img, (width, round(img.shape[0] * width / img.shape[1])),
                        interpolation=cv2.INTER_AREA)
        for img in images
    ]  # fmt: skip
    rows = []
    for start in range(0, len(tiles), columns):
        group = tiles[start : start + columns]
        # Each row as tall as its tallest tile: camera images (4:3) under square 3D views
        # leave no band; a row of empty tiles keeps the height of the sheet's tallest.
        heights = [t.shape[0] for t in group if t is not None]
        height = max(heights or [t.shape[0] for t in tiles if t is not None])
        blank = np.zeros((height, width, 3), np.uint8)
        row = [
            blank if t is None else np.pad(t, ((0, height - t.shape[0]), (0, 0), (0, 0)))
            for t in group
        ]
        row += [blank] * (columns - len(row))
        rows.append(np.hstack(row))
    return np.vstack(rows)
