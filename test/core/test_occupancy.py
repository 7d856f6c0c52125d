"""Tests of the Franco-Boyer occupancy fusion on an analytically rendered sphere."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from vgd_ros.core.fusion.occupancy import FusionParams, OccupancyFusion, grid_from_bounds
from vgd_ros.core.types import CameraModel, GridGeometry, Rig, Silhouettes

WIDTH, HEIGHT = 320, 240
RADIUS = 0.3  # sphere radius, metres, centred at the origin
PLUMB_BOB = np.array([-0.25, 0.08, 0.001, -0.001, 0.0])


def look_at(
    name: str, center: np.ndarray, target: np.ndarray, D: np.ndarray | None = None
) -> CameraModel:
    """A camera at ``center`` whose optical axis points at ``target`` (world z up)."""
    z = (target - center) / np.linalg.norm(target - center)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[260.0, 0.0, WIDTH / 2 - 0.5], [0.0, 260.0, HEIGHT / 2 - 0.5], [0, 0, 1]])
    d = np.zeros(0) if D is None else D
    return CameraModel(
        name, WIDTH, HEIGHT, K, d, "plumb_bob" if d.size else "", R, -R @ np.asarray(center)
    )


def ring(n: int = 8, D: np.ndarray | None = None, aside: float = 0.0) -> Rig:
    """n cameras on a circle of radius 2.5 m aiming at the origin, or ``aside`` metres beside it
    (so the sphere appears off-centre, where the lens distortion is strong)."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        c = np.array([2.5 * np.cos(a), 2.5 * np.sin(a), 0.8 + 0.2 * (i % 2)])
        target = aside * np.array([-np.sin(a), np.cos(a), 0.0])
        cams.append(look_at(f"cam{i}", c, target, D))
    return Rig("world", tuple(cams))


def render_sphere(cam: CameraModel, radius: float = RADIUS) -> np.ndarray:
    """Binary silhouette: 1 where the pixel's ray (through the lens distortion) hits the sphere."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    pix = np.stack([u.ravel(), v.ravel()], axis=1)[:, None, :]
    # The default 5 iterations of cv2.undistortPoints do not converge near the image border.
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    dist = cam.D if cam.D.size else np.zeros(5)
    norm = cv2.undistortPoints(pix, cam.K, dist, R=None, P=None, criteria=crit)[:, 0, :]
    rays = np.column_stack([norm, np.ones(len(norm))]) @ cam.R  # optical → world directions
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    c = cam.center
    along = rays @ -c  # ray parameter of the point closest to the sphere centre
    dist2 = c @ c - along**2
    hit = (dist2 < radius**2) & (along > 0)
    return hit.reshape(cam.height, cam.width).astype(np.float32)


def silhouettes(rig: Rig, radius: float = RADIUS) -> Silhouettes:
    return Silhouettes(7, rig.names, tuple(render_sphere(c, radius) for c in rig.cameras))


GEOMETRY = grid_from_bounds([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], 0.025)  # 40^3


def radii(geometry: GridGeometry) -> np.ndarray:
    c = geometry.all_centers()
    return np.linalg.norm(c, axis=1).reshape(geometry.shape, order="F")


@pytest.fixture(scope="module")
def rig() -> Rig:
    return ring()


@pytest.fixture(scope="module")
def fusion(rig: Rig) -> OccupancyFusion:
    return OccupancyFusion(rig, GEOMETRY)


@pytest.fixture(scope="module")
def sphere(rig: Rig) -> Silhouettes:
    return silhouettes(rig)


def test_grid_from_bounds_tiles_the_box() -> None:
    g = grid_from_bounds([0.0, -1.0, 2.0], [1.0, 1.0, 2.3], 0.1)
    assert g.shape == (10, 20, 3)
    np.testing.assert_allclose(g.origin, [0.05, -0.95, 2.05])
    assert g.resolution == 0.1
    with pytest.raises(ValueError, match="resolution"):
        grid_from_bounds([0, 0, 0], [1, 1, 1], 0.0)
    with pytest.raises(ValueError, match="hi must exceed lo"):
        grid_from_bounds([0, 0, 0], [1, 0, 1], 0.1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("p_detection", 1.0),
        ("p_false_alarm", 0.0),
        ("p_false_alarm", 0.995),
        ("p_false_alarm", 1e-8),  # float32 terms would cancel to log(0)
        ("p_detection", 1 - 1e-8),
        ("threshold", 0.0),
        ("outside_view", "carve"),
        ("min_views", -1),
        ("chunk_voxels", 0),
    ],
)
def test_bad_params_raise_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        FusionParams(**{field: value})


def test_sphere_inside_full_outside_carved(fusion: OccupancyFusion, sphere: Silhouettes) -> None:
    grid = fusion.update(sphere)
    p = grid.probability
    assert p.dtype == np.float32
    assert p.shape == GEOMETRY.shape
    assert p.flags.f_contiguous
    assert grid.stamp_ns == 7
    r = radii(GEOMETRY)
    inside = r < RADIUS - GEOMETRY.resolution
    assert inside.sum() > 5000
    assert p[inside].min() > 0.95
    far = r > 2 * RADIUS
    assert np.quantile(p[far], 0.99) < 0.05
    # Just outside the sphere, inside the silhouette of some camera but outside most.
    shell = (r > RADIUS + GEOMETRY.resolution) & (r < RADIUS + 3 * GEOMETRY.resolution)
    fg_views = np.zeros(GEOMETRY.shape, dtype=int)
    for cam, img in zip(fusion.rig.cameras, sphere.probabilities, strict=True):
        uv, _ = cam.project(GEOMETRY.all_centers())
        u, v = np.floor(uv + 0.5).astype(int).T
        fg_views += img[v, u].reshape(GEOMETRY.shape, order="F") > 0.5
    touched = shell & (fg_views >= 1) & (fg_views <= 3)
    assert touched.sum() > 500
    assert p[touched].max() < 0.2
    # With binary views and the default rates, a background view vetoes: the visual hull.
    np.testing.assert_array_equal(grid.occupied, fg_views == 8)
    iou = np.sum(grid.occupied & (r <= RADIUS)) / np.sum(grid.occupied | (r <= RADIUS))
    assert iou > 0.9  # 0.95 measured: the hull of 8 views is a little larger than the sphere
    # With P_D = 1 - P_FA, the threshold is a vote: 0.99 keeps k - m >= 3, 6 of 8 foreground.
    vote = FusionParams(p_detection=0.9, p_false_alarm=0.1, threshold=0.99)
    voted = OccupancyFusion(fusion.rig, GEOMETRY, vote).update(sphere)
    np.testing.assert_array_equal(voted.occupied, fg_views >= 6)


def test_matches_the_product_formula_per_voxel(rig: Rig) -> None:
    geometry = grid_from_bounds([-0.4, -0.4, -0.4], [0.4, 0.4, 0.4], 0.1)
    rng = np.random.default_rng(3)
    # Probabilities on the 8-bit levels the fusion reads (k / 255, as the messages decode).
    images = tuple(
        rng.integers(0, 256, (HEIGHT, WIDTH)).astype(np.float32) / np.float32(255)
        for _ in rig.cameras
    )
    params = FusionParams(p_detection=0.8, p_false_alarm=0.3, min_views=0)
    got = OccupancyFusion(rig, geometry, params).update(Silhouettes(0, rig.names, images))
    pts = geometry.all_centers()
    occ = np.ones(len(pts))
    emp = np.ones(len(pts))
    for cam, img in zip(rig.cameras, images, strict=True):
        uv, _ = cam.project(pts)
        u, v = np.floor(uv + 0.5).astype(int).T
        f = img[v, u].astype(float)
        occ *= 0.8 * f + 0.2 * (1 - f)
        emp *= 0.3 * f + 0.7 * (1 - f)
    want = (occ / (occ + emp)).reshape(geometry.shape, order="F")
    np.testing.assert_allclose(got.probability, want, atol=2e-6)


def test_camera_looking_away_contributes_nothing(
    rig: Rig, fusion: OccupancyFusion, sphere: Silhouettes
) -> None:
    away = look_at("away", np.array([3.0, 0.0, 1.0]), np.array([6.0, 0.0, 1.0]))
    rig9 = Rig("world", (*rig.cameras, away))
    full = np.ones((HEIGHT, WIDTH), dtype=np.float32)
    sil9 = Silhouettes(7, (*sphere.names, "away"), (*sphere.probabilities, full))
    ignored = OccupancyFusion(rig9, GEOMETRY).update(sil9).probability
    np.testing.assert_array_equal(ignored, fusion.update(sphere).probability)
    # Treated as background instead, it adds a background term log((1-P_D) / (1-P_FA)) everywhere.
    carve = OccupancyFusion(rig9, GEOMETRY, FusionParams(outside_view="empty"))
    delta = carve.log_odds(sil9) - fusion.log_odds(sphere)
    p = FusionParams()
    background = np.log((1 - p.p_detection) / (1 - p.p_false_alarm))
    np.testing.assert_allclose(delta, background, atol=1e-5)


def test_rig_camera_missing_from_the_set_contributes_nothing(
    rig: Rig, sphere: Silhouettes
) -> None:
    seven = Rig("world", rig.cameras[1:])
    partial = Silhouettes(7, sphere.names[1:], sphere.probabilities[1:])
    got = OccupancyFusion(rig, GEOMETRY).update(partial).probability
    np.testing.assert_array_equal(
        got, OccupancyFusion(seven, GEOMETRY).update(partial).probability
    )
    with pytest.raises(ValueError, match=r"silhouettes\.names"):
        OccupancyFusion(rig, GEOMETRY).update(
            Silhouettes(0, ("other",), (sphere.probabilities[0],))
        )


def test_min_views_empties_voxels_seen_by_too_few_cameras(sphere: Silhouettes) -> None:
    geometry = grid_from_bounds([-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], 0.05)
    lone = look_at("cam0", np.array([0.0, -2.5, 0.0]), np.zeros(3))
    rig1 = Rig("world", (lone,))
    sil = Silhouettes(0, ("cam0",), (np.ones((HEIGHT, WIDTH), dtype=np.float32),))
    assert not np.any(OccupancyFusion(rig1, geometry).update(sil).probability)
    one_view = OccupancyFusion(rig1, geometry, FusionParams(min_views=1)).update(sil)
    p = FusionParams()
    alone = p.p_detection / (p.p_detection + p.p_false_alarm)  # one foreground view, prior 1/2
    np.testing.assert_allclose(one_view.probability[one_view.probability > 0], alone, rtol=1e-6)


def test_distortion_is_honoured() -> None:
    plain = ring(aside=1.1)
    plain_fusion = OccupancyFusion(plain, GEOMETRY)
    want = plain_fusion.update(silhouettes(plain)).occupied
    distorted = ring(D=PLUMB_BOB, aside=1.1)
    sil_d = silhouettes(distorted)
    dist_fusion = OccupancyFusion(distorted, GEOMETRY)
    got = dist_fusion.update(sil_d).occupied
    # The sphere sits near the image border, so the grid's corners leave some fields of view
    # (differently with and without distortion): compare where all cameras see the voxel.
    both = (plain_fusion.view_count == 8) & (dist_fusion.view_count == 8)
    assert want[both].sum() > 5000
    # The distorted image is coarser near the border: nearest-pixel rounding differs there.
    assert np.mean((got != want)[both]) < 0.012
    # Ignoring the distortion on the same images is visibly wrong.
    naive = plain_fusion.update(sil_d).occupied
    assert np.mean((naive != want)[both]) > 4 * np.mean((got != want)[both])


def test_fold_back_of_strong_distortion_is_not_seen() -> None:
    # k1 = -0.3 folds back beyond a normalised radius of 1/sqrt(0.9) ~ 1.05: a point at 60 deg
    # off-axis would land inside the image.
    cam = look_at("c", np.array([0.0, -2.0, 0.0]), np.zeros(3), np.array([-0.3, 0, 0, 0, 0]))
    geometry = GridGeometry(np.array([2.0 * np.tan(np.radians(60)), 0.0, 0.0]), 0.1, (1, 1, 1))
    uv, depth = cam.project(geometry.all_centers())
    assert depth[0] > 0
    assert 0 <= uv[0, 0] < WIDTH
    assert 0 <= uv[0, 1] < HEIGHT
    fusion = OccupancyFusion(Rig("w", (cam,)), geometry, FusionParams(min_views=0))
    assert fusion.view_count.sum() == 0


@pytest.mark.parametrize(
    ("D", "x_over_z"),
    [
        (np.array([0.0, 0, 0, 0.01, 0]), -33.5),  # tangential only: the radial part is linear
        (np.array([0.1, -1e-4, 0, 0, 0]), -31.78),  # folds back at r ~ 32, far out
    ],
    ids=["tangential", "far_fold"],
)
def test_points_far_off_axis_that_the_lens_maps_into_the_image_are_not_seen(D, x_over_z) -> None:
    cam = look_at("c", np.array([0.0, -2.0, 0.0]), np.zeros(3), D)
    # A point 87-88 degrees off the optical axis, in the camera's own frame.
    in_camera = np.array([x_over_z, 0.0, 1.0])
    world = cam.R.T @ (in_camera - cam.t)
    uv, depth = cam.project(world[None])
    assert depth[0] > 0
    assert 0 <= uv[0, 0] < WIDTH
    assert 0 <= uv[0, 1] < HEIGHT
    geometry = GridGeometry(world, 0.01, (1, 1, 1))
    fusion = OccupancyFusion(Rig("w", (cam,)), geometry, FusionParams(min_views=0))
    assert fusion.view_count.sum() == 0
    # The image itself is still seen: a point on the axis.
    on_axis = GridGeometry(cam.R.T @ (np.array([0.0, 0.0, 1.0]) - cam.t), 0.01, (1, 1, 1))
    assert (
        OccupancyFusion(Rig("w", (cam,)), on_axis, FusionParams(min_views=0)).view_count[0, 0, 0]
        == 1
    )


def test_deterministic_and_accepts_mono8(
    rig: Rig, fusion: OccupancyFusion, sphere: Silhouettes
) -> None:
    a = fusion.update(sphere).probability
    b = OccupancyFusion(rig, GEOMETRY).update(sphere).probability
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, fusion.update(sphere).probability)
    mono8 = tuple((p * 255).astype(np.uint8) for p in sphere.probabilities)
    c = fusion.update(dataclasses.replace(sphere, probabilities=mono8)).probability
    np.testing.assert_allclose(c, a, atol=1e-6)
    lo = fusion.log_odds(sphere)
    np.testing.assert_allclose(1 / (1 + np.exp(-lo)), a, atol=1e-6)


def test_chunk_size_does_not_change_the_result(rig: Rig, sphere: Silhouettes) -> None:
    a = OccupancyFusion(rig, GEOMETRY, FusionParams(chunk_voxels=1000)).update(sphere)
    b = OccupancyFusion(rig, GEOMETRY, FusionParams(chunk_voxels=1 << 20)).update(sphere)
    np.testing.assert_array_equal(a.probability, b.probability)


def test_float_input_is_read_to_8_bits(rig: Rig) -> None:
    geometry = grid_from_bounds([-0.4, -0.4, -0.4], [0.4, 0.4, 0.4], 0.05)
    fusion = OccupancyFusion(rig, geometry)
    rng = np.random.default_rng(5)
    images = [rng.random((HEIGHT, WIDTH), dtype=np.float32) for _ in rig.cameras]
    images[0][:10] = np.nan  # NaN reads as background, values outside [0, 1] are clipped
    images[1][:10] = -3.0
    images[2][:10] = 7.0
    levels = [np.rint(np.clip(np.nan_to_num(im), 0, 1) * 255) for im in images]
    as_uint8 = Silhouettes(0, rig.names, tuple(lv.astype(np.uint8) for lv in levels))
    as_levels = Silhouettes(0, rig.names, tuple(np.float32(lv) / np.float32(255) for lv in levels))
    got = fusion.update(Silhouettes(0, rig.names, tuple(images))).probability
    assert np.all(np.isfinite(got))
    np.testing.assert_array_equal(got, fusion.update(as_uint8).probability)
    np.testing.assert_array_equal(got, fusion.update(as_levels).probability)
    float64 = Silhouettes(0, rig.names, tuple(im.astype(np.float64) for im in images))
    np.testing.assert_array_equal(got, fusion.update(float64).probability)


@pytest.mark.parametrize("n_cameras", [1, 3, 4, 6, 8])
@pytest.mark.parametrize("outside_view", ["ignore", "empty"])
def test_compiled_kernel_is_bit_identical_to_numpy(n_cameras: int, outside_view: str) -> None:
    # Camera counts around the kernel's groups of four; a missing camera; odd chunk sizes.
    rig = ring(8, aside=0.6)
    geometry = grid_from_bounds([-1.6, -1.6, -1.6], [1.6, 1.6, 1.6], 0.1)
    rng = np.random.default_rng(n_cameras)
    # Smooth, high-contrast images with values beyond [0, 1] (clipped).
    images = tuple(
        (cv2.GaussianBlur(rng.random((HEIGHT, WIDTH), dtype=np.float32), (0, 0), 3) - 0.5) * 12
        + 0.5
        for _ in range(n_cameras)
    )
    sil = Silhouettes(0, rig.names[8 - n_cameras :], images)
    base = FusionParams(outside_view=outside_view, min_views=3, chunk_voxels=5000)
    numpy_path = OccupancyFusion(rig, geometry, dataclasses.replace(base, compiled=False))
    compiled = OccupancyFusion(rig, geometry, base)
    want = numpy_path.update(sil).probability
    assert len(np.unique(want)) > 100  # not all saturated
    weak = compiled.view_count < 3
    assert 0 < weak.sum() < weak.size / 2
    assert np.all(want[weak] == 0)
    got = compiled.update(sil).probability
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    np.testing.assert_array_equal(
        compiled.log_odds(sil).view(np.uint32), numpy_path.log_odds(sil).view(np.uint32)
    )
    mono8 = dataclasses.replace(sil, probabilities=tuple(np.uint8(im * 200) for im in images))
    np.testing.assert_array_equal(
        compiled.update(mono8).probability, numpy_path.update(mono8).probability
    )


@pytest.mark.parametrize("chunk_voxels", [777, 2049, 1 << 20])
def test_compiled_kernel_is_bit_identical_on_odd_grids_and_chunks(chunk_voxels: int) -> None:
    # The kernel reads the entries of two voxels at once: odd voxel counts and odd chunk starts
    # take its single-voxel path; five cameras take its one-camera pass after a group of four.
    rig = ring(8, aside=0.6)
    geometry = grid_from_bounds([-1.6, -1.5, -1.45], [1.7, 1.6, 1.45], 0.1)
    assert geometry.shape == (33, 31, 29)
    rng = np.random.default_rng(11)
    images = tuple(
        cv2.GaussianBlur(rng.random((HEIGHT, WIDTH), dtype=np.float32), (0, 0), 3)
        for _ in range(5)
    )
    sil = Silhouettes(0, rig.names[:5], images)
    base = FusionParams(min_views=3, chunk_voxels=chunk_voxels)
    numpy_path = OccupancyFusion(rig, geometry, dataclasses.replace(base, compiled=False))
    compiled = OccupancyFusion(rig, geometry, base)
    assert 0 < (compiled.view_count < 3).sum() < compiled.view_count.size / 2
    assert np.any(compiled.view_count < 8)  # some voxels outside some view
    np.testing.assert_array_equal(
        compiled.log_odds(sil).view(np.uint32), numpy_path.log_odds(sil).view(np.uint32)
    )
    np.testing.assert_array_equal(
        compiled.update(sil).probability.view(np.uint32),
        numpy_path.update(sil).probability.view(np.uint32),
    )


def test_images_beyond_the_table_entry_pixel_range_raise() -> None:
    cam = ring(1).cameras[0]
    big = dataclasses.replace(cam, width=4096, height=2048)  # 2^23 pixels
    with pytest.raises(ValueError, match="at most 8388607 pixels"):
        OccupancyFusion(Rig("world", (big,)), GEOMETRY)


def test_wrong_image_shape_raises(fusion: OccupancyFusion, sphere: Silhouettes) -> None:
    bad = (np.zeros((10, 10), np.float32), *sphere.probabilities[1:])
    with pytest.raises(ValueError, match="shape"):
        fusion.update(dataclasses.replace(sphere, probabilities=bad))


@pytest.mark.parametrize(
    ("params", "cameras"),
    [
        (FusionParams(), 4),  # 0.68 a view against the 2.2 of 0.9: four views
        (FusionParams(threshold=0.8), 3),
        (FusionParams(p_detection=0.9, p_false_alarm=0.1, threshold=0.99), 3),
        (FusionParams(threshold=0.5), 1),
    ],
)
def test_min_cameras_is_the_fewest_views_that_can_fill_a_voxel(
    rig: Rig, sphere: Silhouettes, params: FusionParams, cameras: int
) -> None:
    fusion = OccupancyFusion(rig, GEOMETRY, params)
    assert fusion.min_cameras == cameras

    def first(k: int) -> Silhouettes:
        return Silhouettes(sphere.stamp_ns, sphere.names[:k], sphere.probabilities[:k])

    # A voxel every present camera sees as foreground: occupied with min_cameras of them,
    # never with one fewer.
    assert fusion.update(first(cameras)).occupied.any()
    # The most those views can give a voxel: the grid's own maximum, at the threshold or above.
    grid = fusion.update(first(cameras))
    assert float(grid.probability.max()) == pytest.approx(
        fusion.max_probability(cameras), abs=1e-5
    )
    assert fusion.max_probability(cameras) >= params.threshold
    if cameras > 1:
        assert not fusion.update(first(cameras - 1)).occupied.any()
        assert fusion.max_probability(cameras - 1) < params.threshold
