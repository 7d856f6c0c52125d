"""occupancy_fusion on bad input: each cause logged once naming field and value, counted, survived.

The callbacks get constructed messages and the publishers are recorders; every grid published is
compared with the core fusion's on the same silhouettes, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from camera_inputs import (
    HEIGHT,
    SECOND,
    WIDTH,
    Recorder,
    calibration,
    mask_image,
    small_rig,
    warnings_about,
)
from rclpy.parameter import Parameter
from vgd_msgs.msg import OccupancyGrid3D

from vgd_ros.config import FusionSettings
from vgd_ros.core.fusion.occupancy import OccupancyFusion
from vgd_ros.core.types import Silhouettes

pytestmark = pytest.mark.ros

FRAME = SECOND // 10
# A coarse grid around the rig's capture volume keeps the tables small. A threshold one view
# can reach, so that sets of part of the 3 cameras are fused (at the default 0.9 no set of
# fewer than 4 can fill a voxel and a partial one is left out as thin).
GRID = {
    "grid_min": [-1.0, -1.0, 0.0],
    "grid_max": [1.0, 1.0, 2.0],
    "resolution": 0.25,
    "fusion.threshold": 0.6,
}


@pytest.fixture
def make_node(ros_context):
    from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

    nodes = []

    def make(**overrides):
        params = [Parameter(n, value=v) for n, v in {**GRID, **overrides}.items()]
        node = OccupancyFusionNode(context=ros_context, parameter_overrides=params)
        node.grid_pub = Recorder(OccupancyGrid3D)
        node.cloud_pub = Recorder()
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def silhouettes_msg(stamp_ns: int, names=("cam00", "cam01", "cam02")):
    from vgd_msgs.msg import MultiViewSilhouettes

    msg = MultiViewSilhouettes()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, SECOND)
    msg.header.frame_id = "world"
    msg.camera_names = list(names)
    msg.silhouettes = [mask_image(stamp_ns) for _ in names]
    msg.source_stamps = [msg.header.stamp for _ in names]
    return msg


def expected_grid(names: tuple[str, ...]) -> np.ndarray:
    """What the core fusion gives for ``names``' silhouettes (the mask images)."""
    settings = FusionSettings(
        grid_min=tuple(GRID["grid_min"]), grid_max=tuple(GRID["grid_max"]), resolution=0.25
    )  # the probabilities do not depend on the threshold
    fusion = OccupancyFusion(small_rig(), settings.geometry(), settings.fusion)
    image = np.frombuffer(bytes(mask_image(0).data), np.uint8).reshape(HEIGHT, WIDTH)
    probability = image.astype(np.float32) / np.float32(255)
    sil = Silhouettes(0, names, tuple(probability for _ in names))
    return fusion.update(sil).probability.ravel(order="F")


def grid_stamps(node) -> list[int]:
    return [m.header.stamp.sec * SECOND + m.header.stamp.nanosec for m in node.grid_pub.messages]


def last_grid(node) -> np.ndarray:
    return np.frombuffer(node.grid_pub.messages[-1].probability, np.float32)


def test_good_set_gives_the_core_grid_at_the_capture_stamp(make_node) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    node._on_silhouettes("silhouettes", silhouettes_msg(3 * FRAME))
    assert grid_stamps(node) == [3 * FRAME]
    assert len(node.cloud_pub.messages) == 1
    want = expected_grid(("cam00", "cam01", "cam02"))
    assert np.any(want > 0.5)
    np.testing.assert_array_equal(last_grid(node), want)
    assert node.problems.counts == {}


def test_mono8_levels_fuse_as_their_probabilities_without_the_float_round_trip() -> None:
    from vgd_ros.conversions.camera import array_to_image, silhouettes_from_msg

    msg = silhouettes_msg(0)
    levels = np.arange(HEIGHT * WIDTH, dtype=np.int64).reshape(HEIGHT, WIDTH) % 256
    msg.silhouettes = [
        array_to_image(np.roll(levels, 37 * k).astype(np.uint8), encoding="mono8", stamp_ns=0,
                       frame_id="optical")
        for k in range(3)
    ]  # fmt: skip
    as_levels = silhouettes_from_msg(msg, levels=True)
    as_floats = silhouettes_from_msg(msg)
    assert all(p.dtype == np.uint8 for p in as_levels.probabilities)
    assert all(p.dtype == np.float32 for p in as_floats.probabilities)
    np.testing.assert_array_equal(as_levels.probabilities[1], np.roll(levels, 37))
    settings = FusionSettings(
        grid_min=tuple(GRID["grid_min"]), grid_max=tuple(GRID["grid_max"]), resolution=0.25
    )  # the probabilities do not depend on the threshold
    fusion = OccupancyFusion(small_rig(), settings.geometry())
    np.testing.assert_array_equal(
        fusion.update(as_levels).probability, fusion.update(as_floats).probability
    )


def test_image_size_differing_from_camera_info_leaves_that_camera_out(make_node, capfd):
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(2):
        msg = silhouettes_msg(i * FRAME)
        msg.silhouettes[1] = mask_image(i * FRAME, size=(WIDTH, HEIGHT + 2))
        node._on_silhouettes("silhouettes", msg)
    assert node.problems.counts == {"size:cam01": 2}
    (line,) = warnings_about(capfd.readouterr().err, "differs")
    assert f"silhouettes['cam01'].width x height {WIDTH}x{HEIGHT + 2}" in line
    assert f"CameraInfo's {WIDTH}x{HEIGHT}" in line
    assert grid_stamps(node) == [0, FRAME]
    np.testing.assert_array_equal(last_grid(node), expected_grid(("cam00", "cam02")))


def rgb_silhouette(msg):
    msg.silhouettes[0].encoding = "rgb8"
    msg.silhouettes[0].width //= 3
    return "silhouettes['cam00'].encoding", ["'rgb8'", "mono8 or 32FC1"]


def unknown_encoding(msg):
    msg.silhouettes[0].encoding = "16UC1"
    return "silhouettes['cam00'].encoding", ["'16UC1'", "bgr8, rgb8, mono8"]


def short_data(msg):
    msg.silhouettes[0].data = bytes(msg.silhouettes[0].data)[:-1]
    return "silhouettes['cam00'].data", [f"{WIDTH * HEIGHT - 1} bytes", f"{HEIGHT} × {WIDTH}"]


@pytest.mark.parametrize("spoil", [rgb_silhouette, unknown_encoding, short_data])
def test_undecodable_silhouettes_are_logged_once_and_skipped(make_node, capfd, spoil) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    for i in range(3):
        msg = silhouettes_msg(i * FRAME)
        field, needles = spoil(msg)
        node._on_silhouettes("silhouettes", msg)
    assert node.problems.counts == {f"silhouettes:silhouettes:{field}": 3}
    (line,) = warnings_about(capfd.readouterr().err, field)
    for needle in needles:
        assert needle in line
    assert grid_stamps(node) == []
    node._on_silhouettes("silhouettes", silhouettes_msg(3 * FRAME))
    assert grid_stamps(node) == [3 * FRAME]


@pytest.mark.parametrize("k", [[np.nan, 0, 16, 0, 40, 12, 0, 0, 1], [0.0] * 9])
def test_bad_intrinsics_reject_the_calibration_until_a_good_one(make_node, capfd, k) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig(), k=k, camera=2))
    node._on_calibration(calibration(small_rig(), k=k, camera=2))
    assert node.fusion is None
    assert sum(node.problems.counts.values()) == 2
    (line,) = warnings_about(capfd.readouterr().err, "rig_calibration rejected")
    assert "'cam02': k " in line
    node._on_silhouettes("silhouettes", silhouettes_msg(FRAME))  # no calibration yet
    node._on_calibration(calibration(small_rig()))
    node._on_silhouettes("silhouettes", silhouettes_msg(2 * FRAME))
    assert grid_stamps(node) == [2 * FRAME]


def test_a_valid_calibration_stays_in_use_after_a_bad_one(make_node) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    fusion = node.fusion
    node._on_calibration(calibration(small_rig()))  # latched again: tables are not rebuilt
    assert node.fusion is fusion
    node._on_calibration(calibration(small_rig(), k=[0.0] * 9))
    assert node.fusion is fusion
    node._on_silhouettes("silhouettes", silhouettes_msg(FRAME))
    assert grid_stamps(node) == [FRAME]


def test_camera_missing_from_the_calibration_is_left_out(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    names = ("cam00", "cam09", "cam01", "cam02")
    node._on_silhouettes("silhouettes", silhouettes_msg(FRAME, names))
    node._on_silhouettes("silhouettes", silhouettes_msg(2 * FRAME, names))
    assert node.problems.counts == {"unknown:cam09": 2}
    (line,) = warnings_about(capfd.readouterr().err, "cam09")
    assert "silhouettes.camera_names has 'cam09'" in line
    assert "rig_calibration.camera_names" in line
    np.testing.assert_array_equal(last_grid(node), expected_grid(("cam00", "cam01", "cam02")))


def test_missing_calibration_is_warned_about_periodically(make_node, spin_until, capfd):
    node = make_node(health_period_s=0.02)
    assert spin_until([node], lambda: node.calibration_warnings >= 3, timeout_s=5.0)
    assert len(warnings_about(capfd.readouterr().err, "no valid rig calibration")) >= 3
    node._on_calibration(calibration(small_rig()))
    seen = node.calibration_warnings
    spin_until([node], lambda: False, timeout_s=0.2)
    assert node.calibration_warnings == seen


def test_a_duplicate_set_is_dropped_logged_and_counted(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    node._on_silhouettes("silhouettes", silhouettes_msg(4 * FRAME))
    node._on_silhouettes("silhouettes", silhouettes_msg(4 * FRAME))
    node._on_silhouettes("silhouettes", silhouettes_msg(4 * FRAME))
    assert node.problems.counts == {"stamp:silhouettes": 2}
    (line,) = warnings_about(capfd.readouterr().err, "not later")
    assert f"silhouettes: header.stamp {4 * FRAME} ns" in line
    assert f"previous set's {4 * FRAME} ns" in line
    node._on_silhouettes("silhouettes", silhouettes_msg(5 * FRAME))
    assert grid_stamps(node) == [4 * FRAME, 5 * FRAME]
    assert node.resets == 0


def test_a_set_stamped_before_the_previous_one_is_a_restart_at_once(make_node) -> None:
    # camera_ingest puts its sets in order: one back (a loop of 0.63 s) is the source's restart.
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    stamps = [i * FRAME for i in range(30, 40)] + [round((i + 0.7) * FRAME) for i in range(32, 36)]
    for stamp in stamps:
        node._on_silhouettes("silhouettes", silhouettes_msg(stamp))
    assert node.resets == 1
    assert grid_stamps(node) == stamps
    assert node.problems.counts == {}


def test_a_short_loop_of_two_inputs_restarts_once_and_fuses_every_set(make_node) -> None:
    node = make_node(inputs=["left", "right"])
    node._on_calibration(calibration(small_rig()))
    left, right = ("cam00", "cam01"), ("cam02",)
    for i in range(30, 40):
        node._on_silhouettes("left", silhouettes_msg(i * FRAME, left))
        node._on_silhouettes("right", silhouettes_msg(i * FRAME, right))
    node._on_silhouettes("left", silhouettes_msg(40 * FRAME, left))
    # The bag loops 0.63 s back; right's last set of the pass before arrives after left's first.
    node._on_silhouettes("left", silhouettes_msg(round(34.7 * FRAME), left))
    node._on_silhouettes("right", silhouettes_msg(40 * FRAME, right))
    for i in range(35, 38):
        node._on_silhouettes("right", silhouettes_msg(round((i - 0.3) * FRAME), right))
        node._on_silhouettes("left", silhouettes_msg(round((i + 0.7) * FRAME), left))
    assert node.resets == 1
    # Instant 40 comes out at the restart, from left alone (right's is late for the new pass).
    looped = [round((i + 0.7) * FRAME) for i in range(34, 37)]
    assert grid_stamps(node) == [i * FRAME for i in range(30, 41)] + looped


def test_a_set_stamped_before_1970_is_logged_once_and_skipped(make_node, capfd) -> None:
    node = make_node()
    node._on_calibration(calibration(small_rig()))
    node._on_silhouettes("silhouettes", silhouettes_msg(4 * FRAME))
    bad = silhouettes_msg(4 * FRAME)
    bad.header.stamp.sec = -5
    node._on_silhouettes("silhouettes", bad)
    node._on_silhouettes("silhouettes", bad)
    assert node.problems.counts == {"stamp-negative:silhouettes": 2}
    assert node.resets == 0
    (line,) = warnings_about(capfd.readouterr().err, "before 1970")
    assert "silhouettes: header.stamp sec -5 nanosec 400000000 is before 1970" in line
    node._on_silhouettes("silhouettes", silhouettes_msg(5 * FRAME))
    assert grid_stamps(node) == [4 * FRAME, 5 * FRAME]


def test_time_jumping_backwards_resets_the_synchronizer(make_node) -> None:
    node = make_node(inputs=["left", "right"])
    node._on_calibration(calibration(small_rig()))
    left, right = ("cam00", "cam01"), ("cam02",)
    for i in (30, 31):
        node._on_silhouettes("left", silhouettes_msg(i * FRAME, left))
        node._on_silhouettes("right", silhouettes_msg(i * FRAME, right))
    node._on_silhouettes("left", silhouettes_msg(32 * FRAME, left))  # waits for "right"
    node._on_silhouettes("right", silhouettes_msg(2 * FRAME, right))  # the bag looped
    assert node.resets == 1
    node._on_silhouettes("left", silhouettes_msg(2 * FRAME, left))
    # The pass before ends with left's set 32, fused without right's, which never comes.
    assert grid_stamps(node) == [30 * FRAME, 31 * FRAME, 32 * FRAME, 2 * FRAME]
    np.testing.assert_array_equal(last_grid(node), expected_grid(("cam00", "cam01", "cam02")))
    assert node.problems.counts == {}


def test_silent_input_is_reported_and_the_others_fused(make_node, capfd) -> None:
    node = make_node(inputs=["left", "right"], silent_timeout_s=0.25)
    node._on_calibration(calibration(small_rig()))
    for i in range(10):
        node._on_silhouettes("left", silhouettes_msg(i * FRAME, ("cam00", "cam01")))
    node._check_health()
    assert node.problems.counts == {"silent:right": 1}
    (line,) = warnings_about(capfd.readouterr().err, "silent")
    assert "input 'right'" in line
    assert len(grid_stamps(node)) >= 6  # once "right" lags by more than the timeout
    np.testing.assert_array_equal(last_grid(node), expected_grid(("cam00", "cam01")))


@pytest.mark.parametrize("frame", ["", "map"])
def test_a_calibration_in_another_frame_is_rejected(make_node, capfd, frame) -> None:
    node = make_node()
    msg = calibration(small_rig())
    msg.header.frame_id = frame
    node._on_calibration(msg)
    node._on_calibration(msg)  # re-latched: counted, not logged again
    assert node.fusion is None
    assert node.problems.counts == {f"calibration:frame_id:{frame}": 2}
    (line,) = warnings_about(capfd.readouterr().err, "rig_calibration rejected")
    assert f"header.frame_id {frame!r}" in line
    assert "'world'" in line
    node._on_calibration(calibration(small_rig()))  # in 'world': accepted
    node._on_silhouettes("silhouettes", silhouettes_msg(FRAME))
    assert grid_stamps(node) == [FRAME]
    assert node.grid_pub.messages[0].header.frame_id == "world"


def test_an_empty_frame_id_parameter_accepts_the_calibrations_frame(make_node) -> None:
    node = make_node(frame_id="")
    msg = calibration(small_rig())
    msg.header.frame_id = "map"
    node._on_calibration(msg)
    node._on_silhouettes("silhouettes", silhouettes_msg(FRAME))
    assert node.grid_pub.messages[0].header.frame_id == "map"
    assert node.problems.counts == {}


def test_a_partial_set_too_thin_to_fill_a_voxel_is_left_out_and_counted(make_node) -> None:
    node = make_node(**{"fusion.threshold": 0.9})  # four views needed; the rig has three
    node._on_calibration(calibration(small_rig()))
    node._on_silhouettes("silhouettes", silhouettes_msg(1 * FRAME, ("cam00", "cam01")))
    assert grid_stamps(node) == []
    assert node._sync_counters()["thin sets"] == 1
    # A whole set of a rig smaller than the fusion needs is still fused (its grid is empty).
    node._on_silhouettes("silhouettes", silhouettes_msg(2 * FRAME))
    assert grid_stamps(node) == [2 * FRAME]


@pytest.mark.parametrize(("threshold", "warned"), [(0.9, True), (0.85, False)])
def test_a_rig_too_small_for_the_threshold_is_said_once(make_node, capfd, threshold, warned):
    node = make_node(**{"fusion.threshold": threshold})
    for _ in range(2):  # a re-sent calibration says nothing new
        node._on_calibration(calibration(small_rig()))
    lines = warnings_about(capfd.readouterr().err, "the rig has 3 cameras")
    assert len(lines) == warned
    if warned:
        assert "needs the votes of 4" in lines[0]
        assert "at most P = 0.886" in lines[0]
