"""vgd import: a synth bag exported to images + projection matrices imports back exactly; every
kind of bad input fails with one line naming the file and the value."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vgd_ros.config import IngestSettings
from vgd_ros.conversions.camera import image_to_array, rig_from_msg
from vgd_ros.errors import CalibrationError, DatasetError
from vgd_ros.io.bag import BagReader
from vgd_ros.io.calibration_files import decompose_projection, read_calibration
from vgd_ros.io.importer import import_dataset
from vgd_ros.io.synth_bag import write_scene_bag


def _read_bag(path: Path):
    """(rig, image_kind, background_until, {camera: [images in time order]}, {camera: stamps})."""
    images: dict[str, list[np.ndarray]] = {}
    stamps: dict[str, list[int]] = {}
    rig = kind = until = None
    with BagReader(path) as bag:
        for message, msg in bag.read():
            if message.topic == "rig_calibration":
                rig, kind, until = rig_from_msg(msg)
            elif message.topic.endswith("/image_raw"):
                cam = message.topic.split("/")[0]
                images.setdefault(cam, []).append(image_to_array(msg).copy())
                stamps.setdefault(cam, []).append(message.log_time_ns)
    return rig, kind, until, images, stamps


@pytest.fixture(scope="module")
def synth_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "bag"
    return write_scene_bag(
        "balls", out, cameras=3, frames=2, size=(96, 72), seed=3, background_frames=1
    )


def _export(bag: Path, folder: Path) -> None:
    """Write a bag as <camera>/<frame>.png (+ background/) and calibration.txt with P rows."""
    rig, _, until, images, stamps = _read_bag(bag)
    lines = [f"{len(rig.cameras)}"]
    for cam in rig.cameras:
        P = cam.K @ np.hstack([cam.R, cam.t[:, None]])
        lines.append(" ".join([f"{cam.name}.png", *(repr(float(v)) for v in P.ravel())]))
        for i, (image, stamp) in enumerate(zip(images[cam.name], stamps[cam.name])):
            sub = folder / cam.name / ("background" if stamp < until else "")
            sub.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(sub / f"{i:04d}.png"), image)
    (folder / "calibration.txt").write_text("\n".join(lines) + "\n")


def test_round_trip_projection_matrices(synth_bag: Path, tmp_path: Path) -> None:
    _export(synth_bag, tmp_path / "data")
    out = import_dataset(tmp_path / "data", tmp_path / "imported", fps=30.0).path
    rig0, kind0, until0, images0, stamps0 = _read_bag(synth_bag)
    rig1, kind1, until1, images1, stamps1 = _read_bag(out)
    assert rig1.names == rig0.names
    # camera_ingest rejects a calibration in another frame than its frame_id parameter.
    assert rig1.frame_id == rig0.frame_id == IngestSettings().frame_id
    for a, b in zip(rig0.cameras, rig1.cameras):
        assert (a.width, a.height) == (b.width, b.height)
        np.testing.assert_allclose(b.K, a.K, atol=1e-6)
        np.testing.assert_allclose(b.R, a.R, atol=1e-6)
        np.testing.assert_allclose(b.t, a.t, atol=1e-6)
    assert kind1 == kind0 == 0
    # The same frames are background: the importer's images are at their nominal stamps, so its
    # background_until may be the first object frame's stamp, not half a period before it.
    for name in rig0.names:
        assert [s < until1 for s in stamps1[name]] == [s < until0 for s in stamps0[name]]
    for name in rig0.names:
        assert len(images1[name]) == len(images0[name]) == 3
        for x, y in zip(images0[name], images1[name]):
            np.testing.assert_array_equal(x, y)
        assert stamps1[name] == stamps0[name]


def test_decompose_projection_recovers_k_r_t() -> None:
    rng = np.random.default_rng(1)
    K = np.array([[500.0, 0.5, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]])
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))
    t = rng.normal(size=3)
    P = -2.5 * K @ np.hstack([R, t[:, None]])  # any scale and sign is the same camera
    K1, R1, t1 = decompose_projection(P, where="test")
    np.testing.assert_allclose(K1, K, atol=1e-9)
    np.testing.assert_allclose(R1, R, atol=1e-9)
    np.testing.assert_allclose(t1, t, atol=1e-9)


def _dataset(
    root: Path,
    *,
    cameras=("cam00", "cam01"),
    size=(40, 30),
    frames=2,
    calibration: str | None = None,
) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for name in cameras:
        (root / name).mkdir(exist_ok=True)
        for i in range(frames):
            image = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
            cv2.imwrite(str(root / name / f"{i:03d}.png"), image)
    if calibration is None:
        lines = []
        for i, name in enumerate(cameras):
            K = [50, 0, 20, 0, 50, 15, 0, 0, 1]
            R = [1, 0, 0, 0, 1, 0, 0, 0, 1]
            lines.append(" ".join(map(str, [name, *K, *R, 0.1 * i, 0, 2])))
        calibration = "\n".join(lines)
    (root / "calibration.txt").write_text(calibration + "\n")
    return root


def test_grey_binary_masks_are_detected_as_silhouettes(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    for name in ("cam00", "cam01"):
        for f in (root / name).glob("*.png"):
            mask = np.zeros((30, 40), np.uint8)
            mask[5:20, 10:30] = 255
            cv2.imwrite(str(f), mask)
    _rig, kind, until, images, _ = _read_bag(import_dataset(root, tmp_path / "bag").path)
    assert kind == 1
    assert until == 0
    assert images["cam00"][0].ndim == 2
    assert images["cam00"][0].max() == 255


def test_camera_yaml_opencv_and_ros_styles(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d", calibration="")
    (root / "calibration.txt").unlink()
    (root / "calibration").mkdir()
    (root / "calibration" / "cam00.yaml").write_text(
        "%YAML:1.0\n---\nimage_width: 40\nimage_height: 30\n"
        "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
        "  data: [50., 0., 20., 0., 50., 15., 0., 0., 1.]\n"
        "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n"
        "  data: [-0.1, 0.01, 0., 0., 0.]\n"
        "rotation_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
        "  data: [1., 0., 0., 0., 1., 0., 0., 0., 1.]\n"
        "translation_vector: [0.0, 0.0, 2.0]\n"
    )
    (root / "calibration" / "cam01.yaml").write_text(
        "camera_name: cam01\nimage_width: 40\nimage_height: 30\n"
        "camera_matrix: {rows: 3, cols: 3, data: [50, 0, 20, 0, 50, 15, 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n"
        "rotation_matrix: {rows: 3, cols: 3, data: [0, -1, 0, 1, 0, 0, 0, 0, 1]}\n"
        "translation_vector: {rows: 3, cols: 1, data: [0.1, 0, 2]}\n"
    )
    cal = read_calibration(root / "calibration").cameras
    assert sorted(cal) == ["cam00", "cam01"]
    np.testing.assert_allclose(cal["cam00"].D, [-0.1, 0.01, 0, 0, 0])
    assert cal["cam00"].distortion_model == "plumb_bob"
    assert cal["cam01"].D.size == 0
    rig, *_ = _read_bag(import_dataset(root, tmp_path / "bag").path)
    np.testing.assert_allclose(rig.cameras[1].R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-9)


def test_calibration_names_a_camera_without_images(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    with (root / "calibration.txt").open("a") as f:
        f.write(
            "cam07 "
            + " ".join(
                [
                    "50",
                    "0",
                    "20",
                    "0",
                    "50",
                    "15",
                    "0",
                    "0",
                    "1",
                    "1",
                    "0",
                    "0",
                    "0",
                    "1",
                    "0",
                    "0",
                    "0",
                    "1",
                    "0",
                    "0",
                    "2",
                ]
            )
            + "\n"
        )
    with pytest.raises(DatasetError, match=r"calibration\.txt:3: camera 'cam07' has no image"):
        import_dataset(root, tmp_path / "bag")


def test_image_folder_missing_from_calibration(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    _dataset(
        root,
        cameras=("extra",),
        calibration="cam00 "
        + " ".join(
            [
                "50",
                "0",
                "20",
                "0",
                "50",
                "15",
                "0",
                "0",
                "1",
                "1",
                "0",
                "0",
                "0",
                "1",
                "0",
                "0",
                "0",
                "1",
                "0",
                "0",
                "2",
            ]
        ),
    )
    with pytest.raises(DatasetError, match=r"extra.*camera 'extra' is not in calibration"):
        import_dataset(root, tmp_path / "bag")


def test_image_size_differs_from_calibration(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    text = (root / "calibration.txt").read_text().splitlines()
    text[0] += " 64 48"
    (root / "calibration.txt").write_text("\n".join(text) + "\n")
    with pytest.raises(
        DatasetError,
        match=r"cam00.000\.png' is 40x30 but .*calibration\.txt:1 "
        r"says 64x48",
    ):
        import_dataset(root, tmp_path / "bag")


def test_unreadable_image(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    (root / "cam01" / "001.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"cannot read image '.*cam01/001\.png'"):
        import_dataset(root, tmp_path / "bag")


def test_projection_matrix_of_rank_two(tmp_path: Path) -> None:
    P = ["1", "0", "0", "0", "0", "1", "0", "0", "1", "1", "0", "1"]
    root = _dataset(
        tmp_path / "d", calibration="\n".join(["cam00 " + " ".join(P), "cam01 " + " ".join(P)])
    )
    with pytest.raises(
        CalibrationError,
        match=r"calibration\.txt:1 \('cam00'\): P \[1\.0, .*"
        r"rank 2",
    ):
        import_dataset(root, tmp_path / "bag")


def test_non_finite_matrix(tmp_path: Path) -> None:
    P = ["500", "0", "20", "0", "0", "nan", "15", "0", "0", "0", "1", "2"]
    root = _dataset(tmp_path / "d", cameras=("cam00",), calibration="cam00 " + " ".join(P))
    with pytest.raises(CalibrationError, match=r"calibration\.txt:1 .*nan.*non-finite"):
        import_dataset(root, tmp_path / "bag")


def test_intrinsics_with_non_positive_focal(tmp_path: Path) -> None:
    line = "cam00 -50 0 20 0 50 15 0 0 1 1 0 0 0 1 0 0 0 1 0 0 2"
    root = _dataset(tmp_path / "d", cameras=("cam00",), calibration=line)
    with pytest.raises(
        CalibrationError,
        match=r"calibration\.txt:1: K of camera 'cam00' has "
        r"focal lengths \(-50\.0, 50\.0\)",
    ):
        import_dataset(root, tmp_path / "bag")


def test_wrong_number_of_values(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d", cameras=("cam00",), calibration="cam00 1 2 3")
    with pytest.raises(DatasetError, match=r"calibration\.txt:1: camera 'cam00' has 3 numbers"):
        import_dataset(root, tmp_path / "bag")


def test_bad_input_is_one_line_and_exit_code_2(tmp_path: Path, capsys) -> None:
    from vgd_ros.cli.main import main

    root = _dataset(tmp_path / "d", cameras=("cam00",), calibration="cam00 1 2 x")
    assert main(["import", str(root), "--out", str(tmp_path / "bag"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "'x' is not a number" in err


@pytest.mark.parametrize("renamed", [("cam00", "cam01"), ("cam02",)], ids=["all", "one"])
def test_a_camera_whose_file_names_match_no_other_s_is_refused(tmp_path: Path, renamed) -> None:
    # cam02/cam02_000.png beside cam00/000.png: cam02 would never share an instant.
    cameras = ("cam00", "cam01", "cam02")
    lines = []
    for i, name in enumerate(cameras):
        K, R = [50, 0, 20, 0, 50, 15, 0, 0, 1], [1, 0, 0, 0, 1, 0, 0, 0, 1]
        lines.append(" ".join(map(str, [name, *K, *R, 0.1 * i, 0, 2])))
    root = _dataset(tmp_path / "d", cameras=cameras, calibration="\n".join(lines))
    for name in renamed:
        for f in (root / name).glob("*.png"):
            f.rename(f.with_name(f"{name}_{f.name}"))
    first = renamed[0]
    with pytest.raises(DatasetError, match=rf"camera '{first}'.s image names share none"):
        import_dataset(root, tmp_path / "bag")
    assert not (tmp_path / "bag").exists()


def test_a_file_given_as_the_dataset_folder_is_named_so(tmp_path: Path) -> None:
    root = _dataset(tmp_path / "d")
    with pytest.raises(DatasetError, match=r"calibration\.txt' is a file, not a folder"):
        import_dataset(root / "calibration.txt", tmp_path / "bag")


def test_eval_of_a_capture_without_ground_truth_says_so(tmp_path: Path, capsys) -> None:
    from vgd_ros.cli.main import main

    root = _dataset(tmp_path / "d", frames=22)
    bag, out = tmp_path / "bag", tmp_path / "run"
    assert main(["import", str(root), "--out", str(bag), "--quiet"]) == 0
    assert main(["run", str(bag), "--out", str(out), "--quiet", "--max-frames", "1"]) == 0
    capsys.readouterr()
    assert main(["eval", str(out), "--json", "--no-baselines"]) == 0
    assert f"warning: {str(out)!r} has no ground truth for its frames" in capsys.readouterr().err


def test_a_run_too_short_to_learn_the_background_says_so(tmp_path: Path, capsys) -> None:
    from vgd_ros.cli.main import main

    root = _dataset(tmp_path / "d")  # 2 frames, no background/ folder
    bag = tmp_path / "bag"
    assert main(["import", str(root), "--out", str(bag), "--quiet"]) == 0
    assert main(["run", str(bag), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    assert "the first 20 frames of each camera only teach" in capsys.readouterr().err


def test_an_unsupported_lens_model_is_refused_naming_the_file(tmp_path: Path) -> None:
    root = tmp_path / "d"
    _dataset(root, cameras=("cam00", "cam01"))
    (root / "calibration.txt").unlink()
    folder = root / "calibration"
    folder.mkdir()
    for i, name in enumerate(("cam00", "cam01")):
        model = "equidistant" if name == "cam01" else "plumb_bob"
        (folder / f"{name}.yaml").write_text(
            f"camera_name: {name}\nimage_width: 40\nimage_height: 30\n"
            "camera_matrix: {rows: 3, cols: 3, data: [50, 0, 20, 0, 50, 15, 0, 0, 1]}\n"
            f"distortion_model: {model}\n"
            "distortion_coefficients: {rows: 1, cols: 4, data: [0.1, 0.01, 0, 0]}\n"
            "rotation_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\n"
            f"translation_vector: {{rows: 3, cols: 1, data: [{0.1 * i}, 0, 2]}}\n"
        )
    with pytest.raises(CalibrationError, match=r"cam01\.yaml.*'equidistant' is not supported"):
        import_dataset(root, tmp_path / "bag")
