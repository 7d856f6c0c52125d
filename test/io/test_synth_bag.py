"""vgd synth bags: deterministic, valid rosbag2 MCAP (DESIGN §8), ground truth matches images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from vgd_ros.conversions.camera import image_to_array, rig_from_msg, time_to_ns
from vgd_ros.conversions.ground_truth import ground_truth_from_msg, ground_truth_to_msg
from vgd_ros.core.synthetic import (
    EPOCH_NS,
    build_scene,
    camera_ring,
    frame_stamp_ns,
    ground_truth_labels,
)
from vgd_ros.core.types import GridGeometry
from vgd_ros.errors import BagError, ConfigError
from vgd_ros.io.bag import BagReader
from vgd_ros.io.synth_bag import write_scene_bag

SMALL = {"cameras": 4, "frames": 3, "size": (160, 120), "background_frames": 2}
EXACT = {"noise_sigma": 0.0, "gain_drift": 0.0}


@pytest.fixture(scope="module")
def dancer_bag(tmp_path_factory) -> Path:
    return write_scene_bag(
        "dancer", tmp_path_factory.mktemp("b") / "dancer", seed=1, **SMALL, **EXACT
    )


def _raw(path: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(path) as bag:
        return [(m.topic, m.log_time_ns, m.raw) for m in bag.messages()]


def test_same_seed_gives_identical_message_bytes(tmp_path: Path) -> None:
    a = write_scene_bag("child_ball", tmp_path / "a", seed=4, jitter_ms=1.0, **SMALL)
    b = write_scene_bag("child_ball", tmp_path / "b", seed=4, jitter_ms=1.0, **SMALL)
    c = write_scene_bag("child_ball", tmp_path / "c", seed=5, jitter_ms=1.0, **SMALL)
    ra, rb, rc = _raw(a), _raw(b), _raw(c)
    assert len(ra) == 1 + 5 * (4 * 2 + 1)
    assert ra == rb
    assert ra != rc


def test_bag_is_valid_rosbag2_mcap(dancer_bag: Path) -> None:
    text = (dancer_bag / "metadata.yaml").read_text()
    meta = yaml.safe_load(text)["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    expected = {"rig_calibration", "ground_truth"} | {
        f"cam{i:02d}/{kind}" for i in range(4) for kind in ("image_raw", "camera_info")
    }
    assert set(topics) == expected
    for t in topics.values():
        assert t["topic_metadata"]["serialization_format"] == "cdr"
        assert t["topic_metadata"]["offered_qos_profiles"]
    latched = topics["rig_calibration"]["topic_metadata"]["offered_qos_profiles"][0]
    assert latched["durability"] == "transient_local"
    assert latched["reliability"] == "reliable"
    assert latched["depth"] == 1
    sensor = topics["cam00/image_raw"]["topic_metadata"]["offered_qos_profiles"][0]
    assert sensor["reliability"] == "best_effort"

    from rosbags.highlevel import AnyReader

    with AnyReader([dancer_bag]) as reader:
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "cam00/image_raw":
                assert msg.encoding == "bgr8"
                assert (msg.width, msg.height) == (160, 120)
    assert counts["rig_calibration"] == 1
    assert counts["ground_truth"] == counts["cam03/camera_info"] == 5

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = dancer_bag.glob("*.mcap")
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = list(reader.iter_decoded_messages())
    assert len(decoded) == sum(counts.values())
    gts = [m for _, ch, _, m in decoded if ch.topic == "ground_truth"]
    assert [g.background_only for g in gts] == [True, True, False, False, False]
    assert len(gts[-1].parts) == 15


def test_stamps_background_until_and_ground_truth(dancer_bag: Path) -> None:
    with BagReader(dancer_bag) as bag:
        items = list(bag.read())
    assert items[0][0].topic == "rig_calibration"
    assert items[0][0].log_time_ns == EPOCH_NS
    rig, kind, until = rig_from_msg(items[0][1])
    assert kind == 0
    assert until == frame_stamp_ns(2, 30.0) - round(1e9 / 30 / 2)
    assert rig.names == ("cam00", "cam01", "cam02", "cam03")
    for cam in rig.cameras:  # REP 103 optical frames on a ring looking at the centre
        assert 1.5 <= cam.center[2] <= 2.5
        centre_depth = (cam.R @ np.array([0.0, 0.0, 0.95]) + cam.t)[2]
        assert centre_depth > 2.0
        assert cam.R[1] @ np.array([0.0, 0.0, 1.0]) < 0  # image y points down
    gts = [(m.log_time_ns, msg) for m, msg in items if m.topic == "ground_truth"]
    for i, (log, msg) in enumerate(gts):
        assert log == time_to_ns(msg.header.stamp) == frame_stamp_ns(i, 30.0)
        assert msg.background_only == (log < until)
        assert msg.header.frame_id == "world"
        assert msg.scene == "dancer"
    for m, msg in items:
        if m.topic.endswith(("/image_raw", "/camera_info")):
            assert m.log_time_ns == time_to_ns(msg.header.stamp)
            assert msg.header.frame_id == m.topic.split("/")[0] + "_optical"


def test_ground_truth_agrees_with_the_images(dancer_bag: Path) -> None:
    with BagReader(dancer_bag) as bag:
        items = list(bag.read())
    rig, _, until = rig_from_msg(items[0][1])
    images: dict[tuple[str, int], np.ndarray] = {}
    for m, msg in items:
        if m.topic.endswith("/image_raw"):
            images[(m.topic.split("/")[0], m.log_time_ns)] = image_to_array(msg).astype(int)
    background = {cam.name: images[(cam.name, EPOCH_NS)] for cam in rig.cameras}
    geometry = GridGeometry(np.array([-1.0, -1.0, 0.0]), 0.03, (67, 67, 62))
    last = [msg for m, msg in items if m.topic == "ground_truth"][-1]
    truth = ground_truth_from_msg(last)
    labels = ground_truth_labels(truth, geometry)
    points = geometry.centers(np.argwhere(labels >= 0))
    assert len(points) > 500
    stamp = time_to_ns(last.header.stamp)
    assert stamp > until
    from scipy import ndimage

    for cam in rig.cameras:
        # Without noise or gain drift a pixel differs from the empty room exactly where a part is.
        fg = np.any(images[(cam.name, stamp)] != background[cam.name], axis=2)
        grown = ndimage.binary_dilation(fg, structure=np.ones((3, 3)))
        uv, _ = cam.project(points)
        u, v = np.rint(uv).astype(int).T
        assert grown[v, u].all()
        assert fg[v, u].mean() > 0.95


def test_ground_truth_message_round_trip() -> None:
    gt = build_scene("dog_man").ground_truth(0.3, stamp_ns=EPOCH_NS + 5)
    back = ground_truth_from_msg(ground_truth_to_msg(gt))
    assert back.stamp_ns == gt.stamp_ns
    assert back.scene == "dog_man"
    assert [p.name for p in back.parts] == [p.name for p in gt.parts]
    assert [p.parent_id for p in back.parts] == [p.parent_id for p in gt.parts]
    for a, b in zip(gt.parts, back.parts):
        np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-12)
        np.testing.assert_allclose(b.position, a.position, atol=0)
        np.testing.assert_allclose(b.shape.radii, a.shape.radii, atol=0)
        assert (b.shape.kind, b.shape.half_length) == (a.shape.kind, a.shape.half_length)
    geometry = GridGeometry(np.array([-2.0, -2.0, 0.0]), 0.05, (80, 80, 40))
    np.testing.assert_array_equal(
        ground_truth_labels(back, geometry), ground_truth_labels(gt, geometry)
    )


def test_realism_options(tmp_path: Path) -> None:
    path = write_scene_bag(
        "balls",
        tmp_path / "r",
        seed=2,
        cameras=3,
        frames=6,
        size=(64, 48),
        background_frames=0,
        drop_rate=0.3,
        jitter_ms=3.0,
        distortion_k1=-0.1,
        calib_rotation_deg=0.5,
        calib_translation_m=0.01,
    )
    with BagReader(path) as bag:
        topics = bag.topics()
        items = list(bag.read())
    counts = [topics[f"cam{i:02d}/image_raw"].count for i in range(3)]
    assert sum(counts) < 18  # some frames dropped
    assert [topics[f"cam{i:02d}/camera_info"].count for i in range(3)] == counts
    assert topics["ground_truth"].count == 6
    nominal = {frame_stamp_ns(i, 30.0) for i in range(6)}
    stamps = [m.log_time_ns for m, _ in items if m.topic.endswith("/image_raw")]
    assert any(s not in nominal for s in stamps)
    assert all(min(abs(s - n) for n in nominal) <= 1e9 / 30 / 4 for s in stamps)
    rig, _, until = rig_from_msg(items[0][1])
    assert until == 0
    scene = build_scene("balls")
    true = camera_ring(3, size=(64, 48), center=scene.center, radius=scene.radius)
    for published, actual in zip(rig.cameras, true.cameras):
        assert published.distortion_model == "plumb_bob"
        assert published.D[0] == pytest.approx(-0.1)
        assert 0 < np.abs(published.R - actual.R).max() < 0.1
        assert 0 < np.linalg.norm(published.center - actual.center) < 0.1


def test_background_until_separates_jittered_background_and_object_images(
    tmp_path: Path,
) -> None:
    path = write_scene_bag(
        "balls", tmp_path / "j", cameras=4, frames=2, size=(32, 24), background_frames=2,
        jitter_ms=20.0,
    )  # fmt: skip
    with BagReader(path) as bag:
        items = list(bag.read())
    _, _, until = rig_from_msg(items[0][1])
    first_object = frame_stamp_ns(2, 30.0)
    stamps = [m.log_time_ns for m, _ in items if m.topic.endswith("/image_raw")]
    objects = [s for s in stamps if s > (frame_stamp_ns(1, 30.0) + first_object) // 2]
    background = [s for s in stamps if s not in objects]
    assert len(objects) == len(background) == 8
    assert min(objects) < first_object  # jitter put a camera's object frame before its slot
    assert max(background) < until < min(objects)


def test_bad_options_raise(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown scene 'disco'"):
        write_scene_bag("disco", tmp_path / "x")
    with pytest.raises(ConfigError, match="unknown realism option 'fog'"):
        write_scene_bag("balls", tmp_path / "x", fog=1.0)
    with pytest.raises(ConfigError, match="drop_rate must be in"):
        write_scene_bag("balls", tmp_path / "x", drop_rate=1.5)
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists"):
        write_scene_bag("balls", tmp_path / "exists", **SMALL)


def test_cli_synth_writes_a_bag(tmp_path: Path, capsys) -> None:
    from vgd_ros.cli.main import main

    out = tmp_path / "cli"
    assert (
        main(
            [
                "synth",
                "balls",
                "--out",
                str(out),
                "--cameras",
                "2",
                "--frames",
                "2",
                "--size",
                "48x32",
                "--background-frames",
                "1",
                "--seed",
                "3",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    assert "3/3" in captured.err  # progress bar on stderr
    with BagReader(out) as bag:
        assert bag.topics()["ground_truth"].count == 3
    assert main(["synth", "balls", "--out", str(out), "--quiet"]) == 2
    assert "exists" in capsys.readouterr().err


def _capture_of(path: Path) -> tuple[tuple[int, int], list[int], int, np.ndarray]:
    """(width, height), the ground-truth stamps, the background-only frames and cam00's images."""
    with BagReader(path) as bag:
        truth = [ground_truth_from_msg(msg) for _, msg in bag.read(["ground_truth"])]
        images = np.array([image_to_array(msg) for _, msg in bag.read(["cam00/image_raw"])])
    size = (images.shape[2], images.shape[1])
    return size, [t.stamp_ns for t in truth], sum(t.background_only for t in truth), images


def test_cli_synth_hard_sets_the_hard_capture_and_explicit_flags_win(tmp_path: Path) -> None:
    from vgd_ros.cli.main import main

    common = ["synth", "balls", "--cameras", "1", "--frames", "2", "--gain-drift", "0", "--quiet"]
    assert main([*common, "--out", str(tmp_path / "hard"), "--hard"]) == 0
    size, stamps, background, images = _capture_of(tmp_path / "hard")
    assert (size, background, np.diff(stamps).tolist()) == ((320, 240), 1, [100_000_000] * 2)
    # Sensor noise sigma 5: the difference of two frames of a static pixel has sigma 5·√2; the
    # median absolute deviation estimates it without the pixels the balls moved over.
    still = np.diff(images[:2].astype(float), axis=0).ravel()
    sigma = 1.4826 * np.median(np.abs(still - np.median(still)))
    assert 5.0 * np.sqrt(2) * 0.9 < sigma < 5.0 * np.sqrt(2) * 1.1
    explicit = ["--size", "64x48", "--fps", "20", "--background-frames", "2", "--noise", "0"]
    assert main([*common, "--out", str(tmp_path / "mine"), "--hard", *explicit]) == 0
    size, stamps, background, images = _capture_of(tmp_path / "mine")
    assert (size, background, np.diff(stamps).tolist()) == ((64, 48), 2, [50_000_000] * 3)
    np.testing.assert_array_equal(images[0], images[1])  # two noiseless background frames


def test_hard_preset_keeps_the_texture_and_background_flags_given() -> None:
    from vgd_ros.cli.main import build_parser
    from vgd_ros.cli.synth import capture_options
    from vgd_ros.io.synth_bag import HARD_CAPTURE

    def options(*flags: str) -> dict:
        return capture_options(
            build_parser("synth").parse_args(["synth", "dancer", "--out", "x", *flags])
        )

    assert options() == {}  # the writer's own defaults
    assert options("--hard") == HARD_CAPTURE
    assert HARD_CAPTURE["texture_contrast"] > 0.25  # stronger than the default room
    assert options("--hard", "--texture-contrast", "0.1", "--plain-background") == {
        **HARD_CAPTURE,
        "texture_contrast": 0.1,
        "textured_background": False,
    }
    assert options("--noise", "3") == {"noise_sigma": 3.0}
