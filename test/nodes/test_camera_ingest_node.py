"""camera_ingest on bad input: each cause logged once naming field and value, counted, survived.

Most cases call the node's callbacks with constructed messages (DDS adds nothing to them) and
record what it publishes; one case goes end to end through DDS.
"""

from __future__ import annotations

import numpy as np
import pytest
from camera_inputs import (
    HEIGHT,
    SECOND,
    WIDTH,
    calibration,
    mask_image,
    recorded_ingest_node,
    small_rig,
    warnings_about,
)
from vgd_msgs.msg import MultiViewSilhouettes

pytestmark = pytest.mark.ros

FRAME = SECOND // 10  # 10 frames/s


@pytest.fixture
def make_node(ros_context):
    nodes = []

    def make(**overrides):
        node = recorded_ingest_node(ros_context, **overrides)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def feed(node, stamp_ns: int, cameras=("cam00", "cam01", "cam02")) -> None:
    for name in cameras:
        node._on_image(name, mask_image(stamp_ns))


def published_stamps(node) -> list[int]:
    return [m.header.stamp.sec * SECOND + m.header.stamp.nanosec for m in node.publisher.messages]


def test_good_frames_give_silhouettes_of_the_capture_stamp(make_node) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    stage = node.stage
    node._on_calibration(calibration(small_rig()))  # latched again: the stage is kept
    assert node.stage is stage
    feed(node, 5 * FRAME)
    (msg,) = node.publisher.messages
    assert published_stamps(node) == [5 * FRAME]
    assert list(msg.camera_names) == ["cam00", "cam01", "cam02"]
    assert node.problems.counts == {}


def bad_size(stamp):
    return mask_image(stamp, size=(WIDTH + 4, HEIGHT))


def bad_encoding(stamp):
    msg = mask_image(stamp)
    msg.encoding = "yuv422"
    return msg


def bad_length(stamp):
    msg = mask_image(stamp)
    msg.data = msg.data[:-WIDTH]
    return msg


@pytest.mark.parametrize(
    ("make_bad", "cause", "needles"),
    [
        (bad_size, "image:cam01/image_raw.size", ["36x24", f"{WIDTH}x{HEIGHT}", "CameraInfo"]),
        (bad_encoding, "image:cam01/image_raw.encoding", ["'yuv422'", "bgr8, rgb8, mono8"]),
        (bad_length, "image:cam01/image_raw.data", ["736 bytes", f"{HEIGHT} × {WIDTH}"]),
    ],
)
def test_bad_image_is_logged_once_counted_and_survived(
    make_node, capfd, make_bad, cause, needles
) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(3):
        node._on_image("cam00", mask_image(i * FRAME))
        node._on_image("cam01", make_bad(i * FRAME))
        node._on_image("cam02", mask_image(i * FRAME))
    assert node.problems.counts == {cause: 3}
    (line,) = warnings_about(capfd.readouterr().err, "image dropped")
    for needle in needles:
        assert needle in line
    assert node.publisher.messages == []
    feed(node, 3 * FRAME)
    assert published_stamps(node) == [3 * FRAME]


def test_frames_of_another_channel_count_than_the_background_are_a_cause_of_their_own(
    make_node, capfd
) -> None:
    from vgd_ros.conversions.camera import array_to_image, rig_to_msg

    def image(pixels, encoding, stamp_ns):
        return array_to_image(pixels, encoding=encoding, stamp_ns=stamp_ns, frame_id="optical")

    node = make_node()
    # Camera frames (not silhouettes), the background learned from the frames before 1 s.
    node._on_calibration(rig_to_msg(small_rig(), stamp_ns=0, background_until_ns=SECOND))
    grey = np.full((HEIGHT, WIDTH), 90, np.uint8)
    for i in range(3):
        for name in ("cam00", "cam01", "cam02"):
            node._on_image(name, image(grey, "mono8", i * FRAME))
    colour = np.full((HEIGHT, WIDTH, 3), 90, np.uint8)
    for i in range(12, 14):
        node._on_image("cam01", image(colour, "bgr8", i * FRAME))
    assert node.problems.counts == {"image:cam01/image_raw.channels": 2}
    (line,) = warnings_about(capfd.readouterr().err, "image dropped")
    assert f"({HEIGHT}, {WIDTH}, 1)" in line
    assert f"({HEIGHT}, {WIDTH}, 3)" in line


def test_different_causes_of_one_camera_are_each_logged(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    node._on_image("cam00", bad_encoding(0))
    node._on_image("cam00", bad_length(FRAME))
    assert len(warnings_about(capfd.readouterr().err, "image dropped")) == 2


@pytest.mark.parametrize(
    ("k", "needle"),
    [
        ([np.nan, 0, 16, 0, 40, 12, 0, 0, 1], "nan"),
        ([np.inf, 0, 16, 0, 40, 12, 0, 0, 1], "inf"),
        ([0.0] * 9, "0.0"),
    ],
)
def test_bad_intrinsics_reject_the_calibration_until_a_good_one(make_node, capfd, k, needle):
    node = make_node()
    node._on_calibration(calibration(small_rig(), k=k, camera=1))
    other = [*k[:4], 41.0, *k[5:]]  # bad too, in another way
    node._on_calibration(calibration(small_rig(), k=other, camera=1))
    node._on_calibration(calibration(small_rig(), k=k, camera=1))
    assert node.stage is None
    assert sum(node.problems.counts.values()) == 3
    lines = warnings_about(capfd.readouterr().err, "rig_calibration rejected")
    assert len(lines) == 2  # two distinct bad K, each logged once
    assert "'cam01': k " in lines[0]
    assert needle in lines[0]
    feed(node, FRAME)  # ignored: no calibration yet
    node._on_calibration(calibration(small_rig()))
    feed(node, 2 * FRAME)
    assert published_stamps(node) == [2 * FRAME]


def test_camera_missing_from_the_calibration_is_reported_and_the_rest_served(
    make_node, capfd
) -> None:
    node = make_node(**{"ingest.cameras": ["cam00", "cam07", "cam02"]})
    node._on_calibration(calibration(small_rig()))
    node._on_calibration(calibration(small_rig(4)))  # still lacks cam07
    assert node.problems.counts == {"missing:cam07": 2}
    (line,) = warnings_about(capfd.readouterr().err, "cam07")
    assert "ingest.cameras" in line
    assert "camera_names" in line
    feed(node, FRAME, cameras=("cam00", "cam02"))
    assert list(node.publisher.messages[0].camera_names) == ["cam00", "cam02"]


def test_no_served_camera_in_the_calibration_serves_nothing(make_node) -> None:
    node = make_node(**{"ingest.cameras": ["cam07"]})
    node._on_calibration(calibration(small_rig()))
    assert node.stage is None
    assert node.problems.counts == {"missing:cam07": 1}


def test_missing_calibration_is_warned_about_periodically(make_node, spin_until, capfd):
    node = make_node(health_period_s=0.02)
    assert spin_until([node], lambda: node.calibration_warnings >= 3, timeout_s=5.0)
    lines = warnings_about(capfd.readouterr().err, "no valid rig calibration")
    assert len(lines) >= 3  # periodic, not once
    assert "/rig_calibration" in lines[0]
    node._on_calibration(calibration(small_rig()))
    seen = node.calibration_warnings
    spin_until([node], lambda: False, timeout_s=0.2)
    assert node.calibration_warnings == seen


def test_silent_camera_is_reported_and_sets_go_on_without_it(make_node, capfd) -> None:
    node = make_node(**{"ingest.silent_timeout_s": 0.25, "ingest.min_cameras": 2.0})
    node._on_calibration(calibration(small_rig()))
    for i in range(10):
        feed(node, i * FRAME, cameras=("cam00", "cam01"))
        if i in (4, 9):
            node._check_health()  # silent twice: counted twice, logged once
    assert node.problems.counts == {"silent:cam02": 2}
    (line,) = warnings_about(capfd.readouterr().err, "silent")
    assert "cam02/image_raw" in line
    stamps = published_stamps(node)
    assert len(stamps) >= 6  # partial sets once cam02 lags by more than the timeout
    assert all(list(m.camera_names) == ["cam00", "cam01"] for m in node.publisher.messages)
    # cam02 is back: its first image is late for the set already emitted without it, the next
    # ones are in full sets again.
    feed(node, 10 * FRAME)
    feed(node, 11 * FRAME)
    assert published_stamps(node)[-2:] == [10 * FRAME, 11 * FRAME]
    assert list(node.publisher.messages[-1].camera_names) == ["cam00", "cam01", "cam02"]


def test_camera_dropping_30_percent_of_frames_is_reported(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(20):
        cameras = ("cam00", "cam01", "cam02") if i % 10 < 6 else ("cam00", "cam01")
        feed(node, i * FRAME, cameras=cameras)
    node._check_health()
    assert "dropping:cam02" in node.problems.counts
    assert "dropping:cam00" not in node.problems.counts
    (line,) = warnings_about(capfd.readouterr().err, "drops frames")
    assert "12 images on cam02/image_raw" in line
    assert "20 from the busiest" in line
    assert 12 <= len(node.publisher.messages) <= 20


@pytest.mark.parametrize("stamp", [4 * FRAME, 3 * FRAME], ids=["duplicate", "out_of_order"])
def test_stale_stamp_is_dropped_logged_and_counted(make_node, capfd, stamp) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    feed(node, 4 * FRAME)
    node._on_image("cam01", mask_image(stamp))
    node._on_image("cam01", mask_image(stamp))
    # A stamp back is held until the camera's next image shows no other camera went back.
    feed(node, 5 * FRAME)
    assert node.problems.counts == {"stamp:cam01": 2}
    assert node.resets == 0
    (line,) = warnings_about(capfd.readouterr().err, "not later")
    assert f"cam01/image_raw: header.stamp {stamp} ns" in line
    assert f"previous image's {4 * FRAME} ns" in line
    assert published_stamps(node) == [4 * FRAME, 5 * FRAME]


def test_time_jumping_backwards_resets_the_state(make_node) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(30, 33):
        feed(node, i * FRAME)
    node._on_image("cam00", mask_image(33 * FRAME))  # left waiting in the synchronizer
    feed(node, 2 * FRAME)  # the bag looped: 3.1 s earlier
    assert node.resets == 1
    feed(node, 3 * FRAME)
    assert published_stamps(node) == [30 * FRAME, 31 * FRAME, 32 * FRAME, 2 * FRAME, 3 * FRAME]
    assert node.problems.counts == {}


def test_an_image_stamped_before_1970_is_dropped_logged_once_and_survived(
    make_node, capfd
) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    feed(node, 4 * FRAME)
    bad = mask_image(0)
    bad.header.stamp.sec = -5
    node._on_image("cam01", bad)
    node._on_image("cam01", bad)
    assert node.problems.counts == {"stamp-negative:cam01/image_raw": 2}
    assert node.received["cam01"] == 3  # bad images count as received (health, harness)
    assert node.resets == 0
    (line,) = warnings_about(capfd.readouterr().err, "before 1970")
    assert "cam01/image_raw: header.stamp sec -5 nanosec 0 is before 1970" in line
    feed(node, 5 * FRAME)
    assert published_stamps(node) == [4 * FRAME, 5 * FRAME]


def test_a_camera_whose_clock_lags_is_reported_not_taken_for_restarts(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(30, 40):
        feed(node, i * FRAME, cameras=("cam00", "cam01"))
        node._on_image("cam02", mask_image((i - 20) * FRAME))  # 2 s behind the others
    assert node.resets == 0
    assert node.problems.counts == {"stamp-skew:cam02": 10}
    (line,) = warnings_about(capfd.readouterr().err, "behind the newest")
    assert f"cam02/image_raw: header.stamp {10 * FRAME} ns is 2.000 s behind" in line


def test_an_image_of_the_pass_before_a_loop_causes_no_second_reset(make_node) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(30, 33):
        feed(node, i * FRAME)
    node._on_image("cam00", mask_image(2 * FRAME))  # the bag looped on cam00 first: held
    node._on_image("cam01", mask_image(33 * FRAME))  # still in flight from the first pass
    node._on_image("cam01", mask_image(2 * FRAME))  # a second camera looped: the restart
    node._on_image("cam02", mask_image(2 * FRAME))
    assert node.resets == 1
    assert published_stamps(node)[-1] == 2 * FRAME  # the loop's first set is kept, cam00's too
    assert node.problems.counts == {}


def test_end_to_end_through_dds(ros_context, spin_until) -> None:
    """Calibration and images published over DDS: a bad one is counted, the good ones fused."""
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    from vgd_msgs.msg import MultiViewSilhouettes, RigCalibration

    from vgd_ros.nodes.camera_ingest import CameraIngestNode
    from vgd_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

    ingest = CameraIngestNode(context=ros_context)
    source = Node("source", context=ros_context)
    try:
        rig = small_rig()
        received: list[MultiViewSilhouettes] = []
        source.create_subscription(
            MultiViewSilhouettes, "silhouettes", received.append, RELIABLE_QOS
        )
        source.create_publisher(RigCalibration, "rig_calibration", LATCHED_QOS).publish(
            calibration(rig)
        )
        images = {
            n: source.create_publisher(Image, f"{n}/image_raw", SENSOR_QOS) for n in rig.names
        }
        matched = lambda: all(p.get_subscription_count() for p in images.values())  # noqa: E731
        assert spin_until([ingest, source], matched, timeout_s=10.0)
        images["cam01"].publish(bad_encoding(0))
        assert spin_until([ingest, source], lambda: ingest.problems.total == 1, timeout_s=10.0)
        for name, pub in images.items():
            pub.publish(mask_image(FRAME))
            taken = lambda n=name: ingest.stamps.last_ns(n) is not None  # noqa: E731
            assert spin_until([ingest, source], taken, 10.0)
        assert spin_until([ingest, source], lambda: len(received) == 1, timeout_s=10.0)
        assert received[0].header.stamp.nanosec == FRAME
        assert ingest.problems.counts == {"image:cam01/image_raw.encoding": 1}
    finally:
        source.destroy_node()
        ingest.destroy_node()


def _frames_calibration():
    """Camera frames (not silhouettes), the background learned from the frames before 1 s."""
    from vgd_ros.conversions.camera import rig_to_msg

    return rig_to_msg(small_rig(), stamp_ns=0, background_until_ns=SECOND)


def _silhouettes_calibration():
    return calibration(small_rig())


@pytest.mark.parametrize(
    ("make_calibration", "good", "bad", "needles"),
    [
        (
            _frames_calibration,
            (np.full((HEIGHT, WIDTH), 90, np.uint8), "mono8"),
            (np.full((HEIGHT, WIDTH), 0.5, np.float32), "32FC1"),
            ["encoding '32FC1'", "camera frames", "bgr8, rgb8, mono8"],
        ),
        (
            _silhouettes_calibration,
            (np.full((HEIGHT, WIDTH), 200, np.uint8), "mono8"),
            (np.full((HEIGHT, WIDTH, 3), 200, np.uint8), "bgr8"),
            ["encoding 'bgr8'", "silhouettes", "mono8, 32FC1"],
        ),
    ],
    ids=["32FC1_frames", "bgr8_silhouettes"],
)
def test_an_encoding_the_image_kind_cannot_read_is_dropped_and_survived(
    make_node, capfd, make_calibration, good, bad, needles
) -> None:
    from vgd_ros.conversions.camera import array_to_image

    def image(pixels_encoding, stamp_ns):
        pixels, encoding = pixels_encoding
        return array_to_image(pixels, encoding=encoding, stamp_ns=stamp_ns, frame_id="optical")

    node = make_node()
    node._on_calibration(make_calibration())
    for name in ("cam00", "cam01", "cam02"):
        node._on_image(name, image(good, 0))
    for i in (1, 2, 12, 13):  # learning (frames before 1 s), then segmenting
        node._on_image("cam00", image(good, i * FRAME))
        node._on_image("cam01", image(bad, i * FRAME))
        node._on_image("cam02", image(good, i * FRAME))
    assert node.problems.counts == {"image:cam01/image_raw.encoding": 4}
    (line,) = warnings_about(capfd.readouterr().err, "image dropped")
    assert "cam01/image_raw.encoding" in line
    for needle in needles:
        assert needle in line
    for name in ("cam00", "cam01", "cam02"):
        node._on_image(name, image(good, 14 * FRAME))
    assert published_stamps(node)[-1] == 14 * FRAME


def _frame(stamp_ns: int, *, subject: bool, size: tuple[int, int] = (WIDTH, HEIGHT)):
    """A mono8 camera frame: grey background, with the subject a bright square in the middle."""
    from vgd_ros.conversions.camera import array_to_image

    w, h = size
    pixels = np.full((h, w), 90, np.uint8)
    if subject:
        pixels[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = 250
    return array_to_image(pixels, encoding="mono8", stamp_ns=stamp_ns, frame_id="optical")


def _subject_is_foreground(msg) -> bool:
    """Whether every silhouette of a published set shows the subject's square, and only it."""
    for image in msg.silhouettes:
        p = np.frombuffer(image.data, np.uint8).reshape(image.height, image.width)
        h, w = p.shape
        inside = p[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4]
        if not (inside.min() > 200 and p[0].max() < 50):
            return False
    return True


def test_a_resent_calibration_keeps_the_learned_background(make_node, capfd) -> None:
    from vgd_ros.conversions.camera import rig_to_msg

    node = make_node()
    node._on_calibration(rig_to_msg(small_rig(), stamp_ns=0, background_until_ns=SECOND))
    for i in range(3):
        for name in ("cam00", "cam01", "cam02"):
            node._on_image(name, _frame(i * FRAME, subject=False))
    for name in ("cam00", "cam01", "cam02"):
        node._on_image(name, _frame(12 * FRAME, subject=True))
    stage = node.stage
    # The calibration publisher restarted: the same rig, re-latched with a later stamp.
    node._on_calibration(rig_to_msg(small_rig(), stamp_ns=5 * SECOND, background_until_ns=SECOND))
    assert node.stage is not stage
    for name in ("cam00", "cam01", "cam02"):
        node._on_image(name, _frame(13 * FRAME, subject=True))
    assert published_stamps(node) == [12 * FRAME, 13 * FRAME]
    assert all(_subject_is_foreground(m) for m in node.publisher.messages)
    assert node.stage.changed == ()
    assert warnings_about(capfd.readouterr().err, "changed camera") == []
    assert node.problems.counts == {}


def test_a_camera_whose_image_size_changed_starts_afresh_with_a_warning(make_node, capfd) -> None:
    import dataclasses

    from vgd_ros.conversions.camera import rig_to_msg

    node = make_node()
    rig = small_rig()
    node._on_calibration(rig_to_msg(rig, stamp_ns=0, background_until_ns=SECOND))
    for i in range(3):
        for name in ("cam00", "cam01", "cam02"):
            node._on_image(name, _frame(i * FRAME, subject=False))
    for name in ("cam00", "cam01", "cam02"):
        node._on_image(name, _frame(12 * FRAME, subject=True))
    bigger = dataclasses.replace(rig.cameras[1], width=2 * WIDTH, height=2 * HEIGHT)
    moved = dataclasses.replace(rig, cameras=(rig.cameras[0], bigger, rig.cameras[2]))
    node._on_calibration(rig_to_msg(moved, stamp_ns=5 * SECOND, background_until_ns=SECOND))
    assert node.stage.changed == ("cam01",)
    (line,) = warnings_about(capfd.readouterr().err, "changed camera")
    assert "'cam01'" in line
    assert f"{WIDTH}x{HEIGHT} camera frames -> {2 * WIDTH}x{2 * HEIGHT} camera frames" in line
    assert "background_until is past" in line
    assert "next 20 frames (ingest.background.learn_frames)" in line
    # cam01 learns its new background from its next 20 frames; the others go on segmenting.
    for i in range(13, 34):
        node._on_image("cam00", _frame(i * FRAME, subject=True))
        node._on_image("cam01", _frame(i * FRAME, subject=False, size=(2 * WIDTH, 2 * HEIGHT)))
        node._on_image("cam02", _frame(i * FRAME, subject=True))
    node._on_image("cam01", _frame(34 * FRAME, subject=True, size=(2 * WIDTH, 2 * HEIGHT)))
    for name in ("cam00", "cam02"):
        node._on_image(name, _frame(34 * FRAME, subject=True))
    last = node.publisher.messages[-1]
    assert published_stamps(node)[-1] == 34 * FRAME
    assert list(last.camera_names) == ["cam00", "cam01", "cam02"]
    assert _subject_is_foreground(last)
    assert node.problems.counts == {}


def test_a_camera_without_background_frames_is_left_out_with_one_warning(make_node, capfd) -> None:
    node = make_node(**{"ingest.min_cameras": 2.0})
    node._on_calibration(_frames_calibration())
    for i in range(3):
        for name in ("cam00", "cam01"):  # cam02's background frames were dropped
            node._on_image(name, _frame(i * FRAME, subject=False))
    for i in range(12, 16):
        for name in ("cam00", "cam01", "cam02"):
            node._on_image(name, _frame(i * FRAME, subject=True))
    (line,) = warnings_about(capfd.readouterr().err, "has no background")
    assert "'cam02'" in line
    assert "left out of the sets" in line
    assert node.problems.counts == {"no-background:cam02": 4}
    assert node._sync_counters()["no background cam02"] == 4
    node._publish(node.stage, node.stage.flush())
    assert published_stamps(node) == [i * FRAME for i in range(12, 16)]
    for msg in node.publisher.messages:
        assert list(msg.camera_names) == ["cam00", "cam01"]
        assert _subject_is_foreground(msg)


@pytest.mark.parametrize("frame", ["", "map"])
def test_a_calibration_in_another_frame_is_rejected(make_node, capfd, frame) -> None:
    node = make_node()
    msg = calibration(small_rig())
    msg.header.frame_id = frame
    node._on_calibration(msg)
    node._on_calibration(msg)  # re-latched: counted, not logged again
    assert node.stage is None
    assert node.problems.counts == {f"calibration:frame_id:{frame}": 2}
    (line,) = warnings_about(capfd.readouterr().err, "rig_calibration rejected")
    assert f"header.frame_id {frame!r}" in line
    assert "'world'" in line
    node._on_calibration(calibration(small_rig()))  # in 'world': accepted
    feed(node, FRAME)
    assert published_stamps(node) == [FRAME]
    assert node.publisher.messages[0].header.frame_id == "world"


def test_an_empty_frame_id_parameter_accepts_the_calibrations_frame(make_node) -> None:
    node = make_node(frame_id="")
    msg = calibration(small_rig())
    msg.header.frame_id = "map"
    node._on_calibration(msg)
    feed(node, FRAME)
    assert node.publisher.messages[0].header.frame_id == "map"
    assert node.problems.counts == {}


def test_silhouettes_carry_each_camera_s_stamp_and_optical_frame(make_node) -> None:
    node = make_node()
    msg = calibration(small_rig())
    msg.camera_infos[1].header.frame_id = "middle_optical_frame"
    node._on_calibration(msg)
    jitter = {"cam00": 2_000_000, "cam01": -3_000_000, "cam02": 0}
    for k in (1, 2, 3):
        for name, offset in jitter.items():
            node._on_image(name, mask_image(k * FRAME + offset))
    assert published_stamps(node)[:2] == [FRAME + 2_000_000, 2 * FRAME + 2_000_000]
    for k, out in enumerate(node.publisher.messages[:2], start=1):
        expected = [k * FRAME + offset for offset in jitter.values()]
        assert [t.sec * SECOND + t.nanosec for t in out.source_stamps] == expected
        stamps = [i.header.stamp.sec * SECOND + i.header.stamp.nanosec for i in out.silhouettes]
        assert stamps == expected
        assert [i.header.frame_id for i in out.silhouettes] == [
            "cam00_optical",
            "middle_optical_frame",
            "cam02_optical",
        ]


def jittered_frames(node, frames=(1, 2, 3)) -> None:
    jitter = {"cam00": 2_000_000, "cam01": -3_000_000, "cam02": 0}
    for k in frames:
        for name, offset in jitter.items():
            node._on_image(name, mask_image(k * FRAME + offset))


@pytest.mark.parametrize("sim_time", [False, True])
def test_the_last_set_comes_out_once_the_images_stop(make_node, spin_until, sim_time) -> None:
    # Under sim time with no /clock (a bag that ended) the node's clock stands still.
    node = make_node(idle_flush_s=0.1, use_sim_time=sim_time)
    node._on_calibration(calibration(small_rig()))
    jittered_frames(node)
    # The third set waits: a later image could still give it a smaller spread.
    assert len(node.publisher.messages) == 2
    assert spin_until([node], lambda: len(node.publisher.messages) == 3, timeout_s=5.0)
    assert published_stamps(node)[2] == 3 * FRAME + 2_000_000
    # Flushed once: idle on, nothing more comes out; new images go on as before.
    spin_until([node], lambda: False, timeout_s=0.3)
    assert len(node.publisher.messages) == 3
    jittered_frames(node, frames=(4, 5))
    assert published_stamps(node)[3:] == [4 * FRAME + 2_000_000]


def test_idle_flush_zero_never_flushes(make_node, spin_until) -> None:
    node = make_node(idle_flush_s=0.0)
    node._on_calibration(calibration(small_rig()))
    jittered_frames(node)
    spin_until([node], lambda: False, timeout_s=0.3)
    assert len(node.publisher.messages) == 2


def test_whole_numbers_for_float_parameters_are_taken(make_node) -> None:
    # A params file's `idle_flush_s: 2` arrives as an INTEGER parameter.
    node = make_node(idle_flush_s=2, health_period_s=5)
    assert node.settings.idle_flush_s == 2.0
    assert node.settings.health_period_s == 5.0


def test_a_bad_parameter_value_ends_the_executable_with_one_line(capfd) -> None:
    from vgd_ros.nodes.camera_ingest import main

    assert main(["camera_ingest", "--ros-args", "-p", "idle_flush_s:=0.01"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err == ["error: camera_ingest: idle_flush_s must be 0 (never) or >= 0.05, got 0.01"]


def test_images_that_name_another_camera_s_frame_are_reported_once_and_kept(make_node, capfd):
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(3):
        for name in ("cam00", "cam01", "cam02"):
            image = mask_image(i * FRAME)
            image.header.frame_id = "cam02_optical" if name == "cam01" else ""
            node._on_image(name, image)
    assert node.problems.counts == {"frame_id:cam01": 3}
    (line,) = warnings_about(capfd.readouterr().err, "header.frame_id")
    assert "cam01/image_raw.header.frame_id 'cam02_optical' is camera 'cam02'" in line
    assert "swapped" in line
    assert published_stamps(node) == [0, FRAME, 2 * FRAME]  # every image kept


@pytest.mark.parametrize("wild", [0, 3600 * SECOND], ids=["zero", "an-hour-ahead"])
def test_one_image_with_a_wild_stamp_is_dropped_never_a_reset(make_node, capfd, wild) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    feed(node, 30 * FRAME)
    feed(node, 31 * FRAME, cameras=("cam00", "cam02"))
    node._on_image("cam01", mask_image(wild + 31 * FRAME if wild else 0))
    node._on_image("cam01", mask_image(31 * FRAME))
    for i in (32, 33):
        feed(node, i * FRAME)
    assert node.resets == 0
    assert node.problems.counts == {"stamp-wild:cam01": 1}
    assert published_stamps(node) == [30 * FRAME, 31 * FRAME, 32 * FRAME, 33 * FRAME]
    (line,) = warnings_about(capfd.readouterr().err, "wild stamp")
    assert line.split("]: ")[1].startswith("cam01/image_raw: header.stamp ")


def test_the_camera_that_drops_is_blamed_not_those_left_without_a_set(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig(4)))
    for i in range(40):
        everyone = ("cam00", "cam01", "cam02", "cam03")
        feed(node, 30 * SECOND + i * FRAME, cameras=everyone if i % 3 else everyone[:3])
    node._check_health()
    assert set(node.problems.counts) == {"dropping:cam03"}  # and no good camera
    (line,) = warnings_about(capfd.readouterr().err, "drops frames")
    assert "camera 'cam03' drops frames: 26 images" in line
