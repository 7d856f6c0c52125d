"""Synthetic scenes: exact solids, a renderer that agrees with the ground truth, sane bodies."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from vgd_ros.core.synthetic import (
    SCENES,
    PartShape,
    Realism,
    Renderer,
    build_scene,
    camera_ring,
    capture,
    ground_truth_labels,
    label_points,
)
from vgd_ros.core.types import GridGeometry

SHAPES = {
    "capsule": PartShape.capsule(0.3, 0.05, 0.04, 0.07),
    "sphere": PartShape.sphere(0.1),
    "superquadric_boxy": PartShape.superquadric((0.2, 0.15, 0.1), 0.5, 0.7),
    "superquadric_pinched": PartShape.superquadric((0.2, 0.15, 0.1), 1.8, 1.5),
}


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_ray_cast_matches_brute_force_march(name: str) -> None:
    shape = SHAPES[name]
    rng = np.random.default_rng(7)
    o = rng.normal(size=(2000, 3))
    o /= np.linalg.norm(o, axis=1, keepdims=True)
    target = rng.uniform(-1, 1, size=(2000, 3)) * shape.half_extents
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, normals = shape.ray_cast(o, d)
    steps = np.linspace(0.0, 2.0, 2001)  # 1 mm
    inside = np.stack([shape.inside(o + s * d) for s in steps], axis=1)
    marched = np.where(inside.any(axis=1), steps[np.argmax(inside, axis=1)], np.inf)
    hit = np.isfinite(t)
    # Rays grazing the surface within one march step may disagree; all others must not.
    agree = hit == np.isfinite(marched)
    assert agree.mean() > 0.998
    both = hit & np.isfinite(marched)
    assert np.all(np.abs(t[both] - marched[both]) <= 1.01e-3)
    np.testing.assert_allclose(np.linalg.norm(normals[hit], axis=1), 1.0, atol=1e-9)
    # Outward normals face the incoming ray.
    assert np.all(np.einsum("ij,ij->i", normals[hit], d[hit]) <= 1e-9)


def test_shape_rejects_non_convex_exponent() -> None:
    with pytest.raises(ValueError, match="exponent_axial must be in"):
        PartShape.superquadric((0.1, 0.1, 0.1), 2.5, 1.0)


def test_dancer_body_has_fifteen_named_parts_of_human_size() -> None:
    gt = build_scene("dancer").ground_truth(0.0, stamp_ns=0)
    names = [p.name for p in gt.parts]
    assert len(names) == 15
    assert names[:3] == ["pelvis", "torso", "head"]
    assert {"left_hand", "right_foot", "left_shank", "right_upper_arm"} <= set(names)
    roots = [p for p in gt.parts if p.parent_id == p.id]
    assert [p.name for p in roots] == ["pelvis"]
    assert [p.id for p in gt.parts] == list(range(15))
    top = max(p.world_bounds()[1][2] for p in gt.parts)
    points = np.random.default_rng(0).uniform([-1, -1, 0], [1, 1, 2], (200_000, 3))
    inside = points[label_points(gt, points) >= 0]
    assert 1.70 < inside[:, 2].max() <= top < 1.82
    assert inside[:, 2].min() < 0.02
    assert len(gt.joints) == 14


def test_child_is_about_1_1_m_and_ball_is_separate() -> None:
    gt = build_scene("child_ball").ground_truth(0.3, stamp_ns=0)
    child = [p for p in gt.parts if p.object_id == 0]
    assert 1.05 < max(p.world_bounds()[1][2] for p in child) < 1.15
    ball = [p for p in gt.parts if p.object_id == 1]
    assert [p.name for p in ball] == ["ball"]
    assert ball[0].shape.kind == 2


@pytest.mark.parametrize("scene", SCENES)
def test_each_object_is_one_connected_solid_with_little_interpenetration(scene: str) -> None:
    sc = build_scene(scene)
    for time_s in (0.0, 0.55):
        gt = sc.ground_truth(time_s, stamp_ns=0)
        for object_id in sorted({p.object_id for p in gt.parts}):
            parts = [p for p in gt.parts if p.object_id == object_id]
            lo = np.min([p.world_bounds()[0] for p in parts], axis=0) - 0.02
            hi = np.max([p.world_bounds()[1] for p in parts], axis=0) + 0.02
            res = 0.012
            shape = tuple(int(n) for n in np.ceil((hi - lo) / res) + 1)
            pts = GridGeometry(lo, res, shape).all_centers()
            occupied = np.zeros(len(pts), dtype=int)
            for p in parts:
                occupied += p.contains(pts)
            grid = (occupied > 0).reshape(shape, order="F")
            _, n = ndimage.label(grid, structure=np.ones((3, 3, 3)))
            assert n == 1, f"{scene} t={time_s} object {object_id}: {n} pieces"
            overlap = (occupied > 1).sum() / max((occupied > 0).sum(), 1)
            assert overlap < 0.08, f"{scene}: {overlap:.1%} of the volume in two parts"


def test_ground_truth_labels_match_point_labels_and_first_part_wins() -> None:
    gt = build_scene("dancer").ground_truth(0.4, stamp_ns=0)
    geometry = GridGeometry(np.array([-0.7, -0.7, 0.0]), 0.03, (48, 48, 62))
    labels = ground_truth_labels(gt, geometry)
    assert labels.shape == geometry.shape
    assert labels.dtype == np.int32
    flat = label_points(gt, geometry.all_centers())
    np.testing.assert_array_equal(labels.ravel(order="F"), flat)
    assert set(np.unique(labels)) == {-1, *range(15)}
    # Where two parts overlap, the lower id wins.
    pts = geometry.all_centers()
    both = gt.parts[0].contains(pts) & gt.parts[1].contains(pts)
    assert both.any()
    assert np.all(flat[both] == 0)


@pytest.mark.parametrize("k1", [0.0, -0.12])
def test_every_voxel_of_a_true_part_projects_into_every_silhouette(k1: float) -> None:
    scene = build_scene("dancer")
    rig = camera_ring(
        4, size=(160, 120), center=scene.center, radius=scene.radius, distortion_k1=k1
    )
    renderer = Renderer(rig, textured_background=False)
    gt = scene.ground_truth(0.7, stamp_ns=0)
    geometry = GridGeometry(np.array([-1.0, -1.0, 0.0]), 0.025, (80, 80, 72))
    labels = ground_truth_labels(gt, geometry)
    points = geometry.centers(np.argwhere(labels >= 0))
    assert len(points) > 1000
    for index, cam in enumerate(rig.cameras):
        _, mask = renderer.render(index, gt)
        fg = mask >= 0
        # A point strictly inside may project within a pixel of the silhouette's edge, where the
        # ray through the neighbouring pixel centre misses: allow one pixel.
        grown = ndimage.binary_dilation(fg, structure=np.ones((3, 3)))
        uv, depth = cam.project(points)
        assert np.all(depth > 0)
        u, v = np.rint(uv).astype(int).T
        ok = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        assert ok.all()
        assert grown[v, u].all(), f"{cam.name}: {np.sum(~grown[v, u])} voxels outside"
        assert fg[v, u].mean() > 0.97


def test_background_pixels_see_no_part() -> None:
    scene = build_scene("dog_man")
    rig = camera_ring(2, size=(120, 90), center=scene.center, radius=scene.radius)
    renderer = Renderer(rig, textured_background=True)
    gt = scene.ground_truth(0.2, stamp_ns=0)
    from vgd_ros.core.synthetic.render import pixel_rays

    rng = np.random.default_rng(2)
    for index, cam in enumerate(rig.cameras):
        _, mask = renderer.render(index, gt)
        rays = pixel_rays(cam)
        for want_fg in (False, True):
            pix = rng.choice(np.flatnonzero((mask.ravel() >= 0) == want_fg), 150)
            steps = np.linspace(0.5, 9.0, 3000)
            pts = cam.center + steps[None, :, None] * rays[pix][:, None, :]
            hit = (label_points(gt, pts.reshape(-1, 3)) >= 0).reshape(len(pix), -1).any(axis=1)
            assert hit.mean() == (1.0 if want_fg else 0.0) or (want_fg and hit.mean() > 0.97)


def test_capture_is_deterministic_and_seeded() -> None:
    scene = build_scene("balls")
    rig = camera_ring(2, size=(64, 48), center=scene.center, radius=scene.radius)
    realism = Realism(noise_sigma=3.0, drop_rate=0.3, jitter_ms=2.0)

    def run(seed: int) -> list[tuple[str, int, bytes]]:
        frames = capture(
            scene,
            rig,
            frames=3,
            background_frames=1,
            fps=30.0,
            realism=realism,
            rng=np.random.default_rng(seed),
        )
        return [(i.camera, i.stamp_ns, i.image.tobytes()) for f in frames for i in f.images]

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_protocol_reveals_one_articulation_per_slot() -> None:
    duration = 5.0
    scene = build_scene("protocol", duration=duration)
    slot = duration / 10

    def relative(time_s: float) -> dict[str, np.ndarray]:
        gt = scene.ground_truth(time_s, stamp_ns=0)
        by_id = {p.id: p for p in gt.parts}
        return {p.name: by_id[p.parent_id].rotation.T @ p.rotation for p in gt.parts}

    def moved(a: float, b: float) -> set[str]:
        ra, rb = relative(a), relative(b)
        return {n for n in ra if np.abs(ra[n] - rb[n]).max() > 1e-3}

    assert moved(0.0, 0.9 * slot) == set()
    assert moved(0.0, 1.5 * slot) == {"head"}
    assert moved(0.0, 2.99 * slot) == {"left_upper_arm", "right_upper_arm"}
    assert moved(3.0 * slot, 3.5 * slot) == {"left_hand", "right_hand"}
    assert moved(4.0 * slot, 4.5 * slot) == {"left_forearm", "right_forearm"}
    assert moved(5.0 * slot, 5.5 * slot) == {"left_thigh"}
    assert moved(6.0 * slot, 6.5 * slot) == {"right_thigh"}
    assert moved(7.0 * slot, 7.5 * slot) == {"left_thigh"}
    assert moved(8.0 * slot, 8.5 * slot) == {"right_thigh"}
    assert {"left_foot", "left_shank"} <= moved(9.0 * slot, 9.25 * slot)


def test_core_does_not_import_rclpy() -> None:
    code = (
        "import sys, vgd_ros.core.synthetic as s; s.build_scene('dancer'); "
        "print('rclpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _gap(a, b, step: float = 0.006) -> float:
    """Smallest distance between points of two true parts sampled on a ``step`` lattice."""
    from scipy.spatial import cKDTree

    def points(part):
        lo, hi = part.world_bounds()
        axes = [np.arange(lo[i], hi[i] + step, step) for i in range(3)]
        lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return lattice[part.contains(lattice)]

    distance, _ = cKDTree(points(b)).query(points(a))
    return float(distance.min())


def test_standing_figure_is_the_dancer_s_body_with_narrow_gaps() -> None:
    scene = build_scene("standing")
    dancer = build_scene("dancer").ground_truth(0.0, stamp_ns=0)
    frames = [scene.ground_truth(t, stamp_ns=0) for t in (0.0, 1.1, 2.3)]
    for gt in frames:
        # The dancer's 15 parts, ids and kinematic tree: its ground truth is complete.
        assert [(p.id, p.name, p.parent_id) for p in gt.parts] == [
            (p.id, p.name, p.parent_id) for p in dancer.parts
        ]
        assert len(gt.joints) == 14
        top = max(p.world_bounds()[1][2] for p in gt.parts)
        bottom = min(p.world_bounds()[0][2] for p in gt.parts)
        assert 1.70 < top < 1.80
        assert bottom < 0.02
        part = {p.name: p for p in gt.parts}
        # Legs slightly apart, arms hanging close to the body: gaps of a few centimetres.
        assert 0.03 < _gap(part["left_thigh"], part["right_thigh"]) < 0.08
        for side in ("left", "right"):
            assert 0.02 < _gap(part[f"{side}_forearm"], part["torso"]) < 0.06
            assert 0.02 < _gap(part[f"{side}_forearm"], part["pelvis"]) < 0.07
            assert 0.02 < _gap(part[f"{side}_hand"], part[f"{side}_thigh"]) < 0.10
            # Hanging: the hand below the elbow, beside the hips.
            assert part[f"{side}_hand"].position[2] < part[f"{side}_forearm"].position[2]
    # A sequence: it sways, the arms swing.
    first, later = frames[0].parts, frames[1].parts
    assert not np.allclose(first[0].position, later[0].position, atol=0.005)
    assert not np.allclose(first[4].rotation, later[4].rotation, atol=0.02)


def test_texture_contrast_scales_the_room_s_texture() -> None:
    scene = build_scene("standing")
    rig = camera_ring(1, size=(80, 60), center=scene.center, radius=scene.radius)

    def room(contrast: float) -> np.ndarray:
        return Renderer(rig, texture_contrast=contrast, texture_seed=3).background(0)

    flat, default, strong = room(0.0), room(0.25), room(0.6)
    np.testing.assert_array_equal(default, Renderer(rig, texture_seed=3).background(0))
    unclipped = (strong < 254.0) & (np.abs(default - flat) > 2.0)
    ratio = (strong - flat)[unclipped] / (default - flat)[unclipped]
    assert np.median(ratio) == pytest.approx(0.6 / 0.25, rel=0.02)
    with pytest.raises(ValueError, match="texture_contrast must be in"):
        Realism(texture_contrast=1.0)
