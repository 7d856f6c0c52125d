"""The coarse visual hull: a sphere's box from its silhouettes, and a camera that disagrees."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vgd_ros.core.fusion.hull import (
    carve_box,
    judge_cameras,
    locate_and_carve,
    locate_subject,
    looked_at_point,
)
from vgd_ros.core.synthetic.render import pixel_rays
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.core.types import Rig

CENTER, RADIUS = np.array([0.2, -0.1, 1.1]), 0.3


@pytest.fixture(scope="module")
def rig() -> Rig:
    return camera_ring(8, size=(80, 60), center=np.array([0.0, 0.0, 1.0]), radius=0.8)


def _masks(rig: Rig) -> dict[str, np.ndarray]:
    out = {}
    for cam in rig.cameras:
        rays = pixel_rays(cam)
        offset = CENTER - cam.center
        along = rays @ offset
        inside = (offset @ offset - along**2 <= RADIUS**2) & (along > 0)
        out[cam.name] = inside.reshape(cam.height, cam.width)
    return out


def test_the_sphere_is_located_and_its_box_carved(rig: Rig) -> None:
    masks = _masks(rig)
    center, half = locate_subject(rig, masks)
    np.testing.assert_allclose(center, CENTER, atol=0.02)
    assert RADIUS < half < 3 * RADIUS
    coarse = locate_and_carve(rig, masks, tolerance=0)
    box = carve_box(rig, masks, coarse.lo - 0.1, coarse.hi + 0.1, 0.02, tolerance=0)
    # Conservative (a visual hull, silhouettes dilated by half a voxel; pixels of 3 cm at the
    # sphere) but within three voxels of it.
    assert np.all(box.lo <= CENTER - RADIUS + 1e-9)
    assert np.all(box.hi >= CENTER + RADIUS - 1e-9)
    assert np.all(box.lo >= CENTER - RADIUS - 0.06)
    assert np.all(box.hi <= CENTER + RADIUS + 0.06)


def test_the_optical_axes_meet_at_the_ring_centre(rig: Rig) -> None:
    np.testing.assert_allclose(looked_at_point(rig), [0.0, 0.0, 1.0], atol=0.3)


def test_parallel_cameras_meet_nowhere(rig: Rig) -> None:
    cams = tuple(replace(rig.cameras[0], name=f"c{i}", t=rig.cameras[0].t + np.array([i, 0, 0]))
                 for i in range(3))  # fmt: skip
    assert looked_at_point(Rig("world", cams)) is None


def test_every_camera_agrees_but_a_moved_one(rig: Rig) -> None:
    masks = _masks(rig)
    assert [v.problem for v in judge_cameras(rig, [masks])] == [""] * 8
    cams = list(rig.cameras)
    cams[5] = replace(cams[5], t=cams[5].t + np.array([0.5, 0.0, 0.0]))
    verdicts = judge_cameras(Rig("world", tuple(cams)), [masks])
    assert [v.name for v in verdicts if v.problem] == ["cam05"]
    assert verdicts[5].problem == "disagrees"
    assert verdicts[5].outside_fraction > 0.5
