"""vgd import of the layouts real captures come in: a flat folder of silhouettes beside a
projection-matrix list, and a dome file (K, k1 k2, [R|t] per camera, camera 0 the world, in
decimetres). Silhouettes of two spheres are rendered from a small synthetic ring, written in
each layout, imported, and the calibration compared with the ring; every fault is named."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from vgd_ros.config import load_config
from vgd_ros.conversions.camera import image_to_array, rig_from_msg
from vgd_ros.core.synthetic.render import pixel_rays
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.core.types import CameraModel, Rig
from vgd_ros.errors import BagError, CalibrationError, DatasetError
from vgd_ros.io.bag import BagReader
from vgd_ros.io.bounds import find_bounds
from vgd_ros.io.calibration_files import UP_AXES, up_axis_rotation
from vgd_ros.io.importer import import_dataset

SIZE = (64, 48)
# Off the ring's centre, so that a flipped image is not the same silhouette.
BALLS = (((0.3, -0.2, 0.9), 0.3), ((-0.3, 0.3, 1.4), 0.2))


@pytest.fixture(scope="module")
def rig() -> Rig:
    return camera_ring(8, size=SIZE, center=np.array([0.0, 0.0, 1.0]), radius=0.8)


def _silhouette(cam: CameraModel, supersample: int = 1) -> np.ndarray:
    """uint8 mask of the balls (255 inside); supersampled ones averaged: anti-aliased edges."""
    big = replace(
        cam,
        width=cam.width * supersample,
        height=cam.height * supersample,
        K=np.diag([supersample, supersample, 1.0]) @ cam.K
        + np.array([[0, 0, (supersample - 1) / 2], [0, 0, (supersample - 1) / 2], [0, 0, 0]]),
    )
    rays = pixel_rays(big)
    inside = np.zeros(len(rays), dtype=bool)
    for center, radius in BALLS:
        offset = np.asarray(center) - big.center
        along = rays @ offset
        inside |= (offset @ offset - along**2 <= radius**2) & (along > 0)
    mask = inside.reshape(big.height, big.width).astype(float)
    mask = mask.reshape(cam.height, supersample, cam.width, supersample).mean(axis=(1, 3))
    return np.rint(255 * mask).astype(np.uint8)


def _projection(cam: CameraModel) -> np.ndarray:
    return cam.K @ np.hstack([cam.R, cam.t[:, None]])


def _flat(root: Path, rig: Rig, *, count: int | None = None, typo: str = "") -> Path:
    """dancerNNNN.pbm silhouettes beside a list: the count, then `file P(12)` per line."""
    root.mkdir(parents=True)
    lines = [str(len(rig.cameras) if count is None else count)]
    for i, cam in enumerate(rig.cameras):
        name = f"dancer{i + 1:04d}"
        cv2.imwrite(str(root / f"{name}.pbm"), _silhouette(cam))
        P = _projection(cam).ravel()
        if name == typo:
            # One digit wrong: the first digit of P[0, 3] one higher.
            magnitude = 10 ** np.floor(np.log10(abs(P[3])))
            P[3] += np.sign(P[3]) * magnitude
        lines.append(" ".join([f"{name}.pbm", *(f"{v:.9g}" for v in P)]))
    (root / "dancer_par.txt").write_text("\n".join(lines) + "\n")
    return root


def _dome(root: Path, rig: Rig, *, decimals: int = 6, supersample: int = 1) -> Path:
    """Folders cNN of masks and one dome file: camera 0 the world, lengths in decimetres."""
    root.mkdir(parents=True)
    R0, t0 = rig.cameras[0].R, rig.cameras[0].t
    blocks = []
    for i, cam in enumerate(rig.cameras):
        (root / f"c{i}").mkdir()
        for frame in range(2):
            cv2.imwrite(str(root / f"c{i}" / f"{frame:03d}.png"), _silhouette(cam, supersample))
        R = cam.R @ R0.T
        t = 10.0 * (cam.t - R @ t0)
        rows = [f"{i}", *(" ".join(f"{v:.{decimals}f}" for v in row) for row in cam.K)]
        rows.append("0 0")
        rows += [" ".join(f"{v:.{decimals}f}" for v in [*R[k], t[k]]) for k in range(3)]
        blocks.append("\n".join(rows))
    (root / "calibration.txt").write_text("\n\n".join(blocks) + "\n")
    return root


def _read(path: Path) -> tuple[Rig, int, dict[str, list[np.ndarray]]]:
    images: dict[str, list[np.ndarray]] = {}
    rig = kind = None
    with BagReader(path) as bag:
        for message, msg in bag.read():
            if message.topic == "rig_calibration":
                rig, kind, _ = rig_from_msg(msg)
            elif message.topic.endswith("/image_raw"):
                images.setdefault(message.topic.split("/")[0], []).append(image_to_array(msg))
    return rig, kind, images


def _assert_same_cameras(imported: Rig, rig: Rig, *, atol: float) -> None:
    for a, b in zip(rig.cameras, imported.cameras):
        np.testing.assert_allclose(b.K, a.K, atol=atol * 1e3)
        np.testing.assert_allclose(b.R, a.R, atol=atol)
        np.testing.assert_allclose(b.center, a.center, atol=atol)


def test_flat_projection_list_imports_as_it_is(rig: Rig, tmp_path: Path) -> None:
    root = _flat(tmp_path / "flat", rig)
    result = import_dataset(root, tmp_path / "bag")
    imported, kind, images = _read(result.path)
    assert imported.names == tuple(f"dancer{i:04d}" for i in range(1, 9))
    _assert_same_cameras(imported, rig, atol=1e-6)
    assert kind == 1
    assert all(len(v) == 1 for v in images.values())
    assert result.notes[0].startswith("images: silhouettes: grey images, 100.0 % of pixels")
    assert "--no-silhouettes" in result.notes[0]
    assert "calibration: dancer_par.txt (the one .txt file of the folder)" in result.notes
    assert not result.outside_default_grid
    lo, hi = result.subject_box
    assert np.all(lo <= [0.0, -0.5, 0.6])
    assert np.all(hi >= [0.6, 0.5, 1.6])


def test_a_typo_in_one_projection_matrix_names_the_camera(rig: Rig, tmp_path: Path) -> None:
    root = _flat(tmp_path / "flat", rig, typo="dancer0004")
    with pytest.raises(DatasetError, match=r"camera 'dancer0004' \d+ % of the other cameras"):
        import_dataset(root, tmp_path / "bag")
    assert not (tmp_path / "bag").exists()
    result = import_dataset(root, tmp_path / "bag", exclude_cameras=["dancer0004"])
    assert "dancer0004" not in _read(result.path)[0].names


def test_a_flipped_image_axis_is_named(rig: Rig, tmp_path: Path) -> None:
    root = _flat(tmp_path / "flat", rig)
    flipped = root / "dancer0006.pbm"
    cv2.imwrite(str(flipped), cv2.imread(str(flipped), cv2.IMREAD_UNCHANGED)[::-1])
    with pytest.raises(DatasetError, match=r"camera 'dancer0006' .* flipped image axis"):
        import_dataset(root, tmp_path / "bag")


def test_a_camera_turned_away_is_named(rig: Rig, tmp_path: Path) -> None:
    cams = list(rig.cameras)
    turn = np.diag([-1.0, 1.0, -1.0])  # half a turn about the image's y axis
    cams[2] = replace(cams[2], R=turn @ cams[2].R, t=-(turn @ cams[2].R) @ cams[2].center)
    root = _flat(tmp_path / "flat", Rig("world", tuple(cams)))
    with pytest.raises(DatasetError, match=r"camera 'dancer0003' sees none .* behind it"):
        import_dataset(root, tmp_path / "bag")


def test_a_missing_listed_image_is_named(rig: Rig, tmp_path: Path) -> None:
    root = _flat(tmp_path / "flat", rig)
    (root / "dancer0005.pbm").unlink()
    with pytest.raises(
        DatasetError,
        match=r"dancer_par\.txt:6: camera 'dancer0005': image 'dancer0005\.pbm' does not exist"
        r".*--exclude-camera dancer0005",
    ):
        import_dataset(root, tmp_path / "bag")


def test_a_count_line_that_disagrees_is_named(rig: Rig, tmp_path: Path) -> None:
    root = _flat(tmp_path / "flat", rig, count=9)
    with pytest.raises(DatasetError, match=r"dancer_par\.txt:1: the count line says 9 cameras"):
        import_dataset(root, tmp_path / "bag")


def test_dome_file_in_decimetres_from_camera_zero(rig: Rig, tmp_path: Path) -> None:
    root = _dome(tmp_path / "dome", rig)
    R0, t0 = rig.cameras[0].R, rig.cameras[0].t
    # The file's world is camera 0's optical frame: X = R0ᵀ X0 − R0ᵀ t0 gives the ring's world.
    back = [*R0.T.ravel(), *(-R0.T @ t0)]
    result = import_dataset(root, tmp_path / "bag", scale=0.1, world_transform=back)
    imported, kind, images = _read(result.path)
    assert imported.names == rig.names
    _assert_same_cameras(imported, rig, atol=1e-5)
    assert kind == 1
    assert all(len(v) == 2 for v in images.values())
    assert "world: lengths x 0.1 (to metres), the world transform applied" in result.notes
    assert (
        "dome cameras read the folders of their number: cam00 <- c0, cam01 <- c1, cam02 <- c2, ..."
    ) in result.notes
    repaired = [n for n in result.notes if "re-orthonormalized" in n]
    assert len(repaired) == 1
    assert "largest deviation |R Rt - I| was" in repaired[0]
    assert not result.outside_default_grid


def test_dome_file_as_it_is_says_the_world_is_on_its_side(rig: Rig, tmp_path: Path) -> None:
    result = import_dataset(_dome(tmp_path / "dome", rig), tmp_path / "bag", scale=0.1)
    assert any(n.endswith("not +z (REP 103 is z up; 3D views would show the scene on its side):"
                          " --up-axis -y") for n in result.notes)  # fmt: skip
    # Camera 0 is the world's origin: the subject is metres away from the default cube.
    assert result.outside_default_grid
    turned = import_dataset(tmp_path / "dome", tmp_path / "bag2", scale=0.1, up_axis="-y").path
    cams = _read(turned)[0].cameras
    assert np.mean([-c.R[1] for c in cams], axis=0)[2] > 0.9  # image up is world up


def test_anti_aliased_masks_are_silhouettes_and_colour_frames_are_not(
    rig: Rig, tmp_path: Path
) -> None:
    result = import_dataset(
        _dome(tmp_path / "dome", rig, supersample=4), tmp_path / "b", scale=0.1
    )
    assert result.notes[0].startswith("images: silhouettes: grey images, ")
    assert "grey levels taken as probabilities" in result.notes[0]
    assert _read(result.path)[1] == 1
    frames = tmp_path / "frames"
    _dome(frames, rig)
    for f in frames.glob("c*/*.png"):
        grey = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(f), np.dstack([grey // 2, grey, np.full_like(grey, 90)]))
    result = import_dataset(frames, tmp_path / "f", scale=0.1)
    assert result.notes[0] == (
        "images: camera frames: colour images (c0/000.png); --silhouettes if they are not"
    )
    assert _read(result.path)[1] == 0


def test_a_camera_missing_an_instant_is_named(rig: Rig, tmp_path: Path) -> None:
    root = _dome(tmp_path / "dome", rig)
    (root / "c5" / "001.png").unlink()
    result = import_dataset(root, tmp_path / "bag", scale=0.1)
    assert (
        "warning: camera 'cam05' has no image for 1 of 2 instants (001): they are fused without "
        "it (--exclude-camera cam05 leaves it out everywhere)"
    ) in result.notes


def test_a_rotation_beyond_rounding_says_what_to_do(rig: Rig, tmp_path: Path) -> None:
    root = _dome(tmp_path / "dome", rig)
    text = (root / "calibration.txt").read_text().splitlines()
    row = text.index("2") + 5  # camera 2's first [R|t] row
    values = text[row].split()
    values[0] = f"{float(values[0]) + 0.02:.6f}"
    text[row] = " ".join(values)
    (root / "calibration.txt").write_text("\n".join(text) + "\n")
    with pytest.raises(
        CalibrationError,
        match=r"calibration\.txt:\d+: R .* of camera 'cam02' is not a rotation \(\|R Rt - I\| "
        r"reaches 0\.0\d+, more than the 0\.001 .*correct that camera's rotation",
    ):
        import_dataset(root, tmp_path / "bag")


@pytest.mark.parametrize("axis", UP_AXES)
def test_up_axis_rotation_turns_that_axis_to_z(axis: str) -> None:
    A = up_axis_rotation(axis)
    up = np.zeros(3)
    up["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    np.testing.assert_allclose(A @ up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(A) == pytest.approx(1.0)


def test_dome_imports_then_runs_in_the_bounds_vgd_bounds_finds(
    rig: Rig, tmp_path: Path, capsys
) -> None:
    from vgd_ros.cli.main import main

    root = _dome(tmp_path / "dome", rig)
    bag = tmp_path / "bag"
    assert main(["import", str(root), "--out", str(bag), "--scale", "0.1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "the subject lies outside the default grid (subject within [" in printed
    assert f"vgd bounds {bag} --voxel 0.03 finds its bounds" in printed
    # In the default grid the run finds nothing, and says where to look.
    assert main(["run", str(bag), "--out", str(tmp_path / "run0"), "--quiet"]) == 0
    assert f"grid bounds miss the objects (`vgd bounds {bag} --voxel" in capsys.readouterr().err
    assert main(["bounds", str(bag), "--voxel", "0.03"]) == 0
    params = tmp_path / "bag-bounds.yaml"
    config = load_config(params)
    # The subject (two balls) in camera 0's frame, metres: about 2.9 to 4 m in front of it.
    assert config.fusion.resolution == 0.03
    assert 2.5 < config.fusion.grid_min[2] < 2.95
    assert 4.0 < config.fusion.grid_max[2] < 4.4
    capsys.readouterr()
    run = ["run", str(bag), "--config", str(params), "--out", str(tmp_path / "run"), "--quiet"]
    assert main(run) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 2
    assert report["empty_frames"] == 0


def test_bounds_of_a_bag_without_a_subject_say_so(rig: Rig, tmp_path: Path) -> None:
    root = _dome(tmp_path / "dome", rig)
    for f in root.glob("c*/*.png"):
        cv2.imwrite(str(f), np.zeros(SIZE[::-1], np.uint8))
    bag = import_dataset(root, tmp_path / "bag", scale=0.1, silhouettes=True).path
    with pytest.raises(BagError, match=r"no instant's silhouettes locate a subject"):
        find_bounds(bag, load_config(), voxel=0.03, margin=0.1)


def test_camera_frames_from_a_camera_turned_away_are_named(rig: Rig, tmp_path: Path) -> None:
    cams = list(rig.cameras)
    turn = np.diag([-1.0, 1.0, -1.0])
    cams[4] = replace(cams[4], R=turn @ cams[4].R, t=-(turn @ cams[4].R) @ cams[4].center)
    root = _flat(tmp_path / "flat", Rig("world", tuple(cams)))
    for f in root.glob("*.pbm"):
        grey = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(
            str(f.with_suffix(".png")), np.dstack([grey // 2, grey, np.full_like(grey, 90)])
        )
        f.unlink()
    listing = root / "dancer_par.txt"
    listing.write_text(listing.read_text().replace(".pbm", ".png"))
    with pytest.raises(
        DatasetError, match=r"camera 'dancer0005' does not look where the others do: .* behind it"
    ):
        import_dataset(root, tmp_path / "bag")


def test_an_excluded_camera_s_folder_is_left_alone(rig: Rig, tmp_path: Path) -> None:
    root = _dome(tmp_path / "dome", rig)
    result = import_dataset(root, tmp_path / "bag", scale=0.1, exclude_cameras=["cam03"])
    imported = _read(result.path)[0]
    assert imported.names == tuple(n for n in rig.names if n != "cam03")
    with pytest.raises(DatasetError, match=r"--exclude-camera cam3: no such camera in .*cam00"):
        import_dataset(root, tmp_path / "bag2", scale=0.1, exclude_cameras=["cam3"])
