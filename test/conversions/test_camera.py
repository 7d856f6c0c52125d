"""Camera conversions: per-camera stamps and optical frames survive the round trips."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from vgd_ros.conversions.camera import (
    rig_from_msg,
    rig_to_msg,
    silhouettes_from_msg,
    silhouettes_to_msg,
    time_to_ns,
)
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.core.types import Silhouettes
from vgd_ros.errors import MessageError

pytestmark = pytest.mark.ros


def test_the_calibration_s_optical_frame_ids_are_kept() -> None:
    rig = camera_ring(2, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    assert [i.header.frame_id for i in msg.camera_infos] == ["cam00_optical", "cam01_optical"]
    msg.camera_infos[1].header.frame_id = "left_camera_optical_frame"
    back, _, _ = rig_from_msg(msg)
    assert [c.frame_id for c in back.cameras] == ["cam00_optical", "left_camera_optical_frame"]
    again = rig_to_msg(back, stamp_ns=0)
    assert again.camera_infos[1].header.frame_id == "left_camera_optical_frame"


def _silhouettes(**fields) -> Silhouettes:
    rng = np.random.default_rng(0)
    images = tuple(np.float32(rng.integers(0, 256, (6, 8))) / np.float32(255) for _ in range(2))
    return Silhouettes(stamp_ns=1_000_300, names=("a", "b"), probabilities=images, **fields)


def test_silhouettes_keep_each_camera_s_source_stamp_and_optical_frame() -> None:
    silhouettes = _silhouettes(source_stamps_ns=(999_000, 1_000_300), frame_ids=("a_opt", "b_opt"))
    msg = silhouettes_to_msg(silhouettes, frame_id="world")
    assert time_to_ns(msg.header.stamp) == 1_000_300
    assert msg.header.frame_id == "world"
    assert [time_to_ns(t) for t in msg.source_stamps] == [999_000, 1_000_300]
    assert [time_to_ns(i.header.stamp) for i in msg.silhouettes] == [999_000, 1_000_300]
    assert [i.header.frame_id for i in msg.silhouettes] == ["a_opt", "b_opt"]
    back = silhouettes_from_msg(msg)
    assert back.stamp_ns == 1_000_300
    assert back.source_stamps_ns == (999_000, 1_000_300)
    assert back.frame_ids == ("a_opt", "b_opt")
    for got, sent in zip(back.probabilities, silhouettes.probabilities, strict=True):
        np.testing.assert_array_equal(got, sent)


@pytest.mark.parametrize("missing", ["source_stamps_ns", "frame_ids"])
def test_silhouettes_without_source_stamps_or_frames_are_not_invented(missing: str) -> None:
    full = _silhouettes(source_stamps_ns=(1, 2), frame_ids=("a_opt", "b_opt"))
    with pytest.raises(MessageError, match=missing):
        silhouettes_to_msg(dataclasses.replace(full, **{missing: ()}), frame_id="world")


def test_a_message_whose_source_stamps_do_not_match_its_cameras_is_refused() -> None:
    msg = silhouettes_to_msg(
        _silhouettes(source_stamps_ns=(1, 2), frame_ids=("a_opt", "b_opt")), frame_id="world"
    )
    msg.source_stamps = msg.source_stamps[:1]
    with pytest.raises(MessageError, match="source_stamps has 1 stamps for 2 cameras"):
        silhouettes_from_msg(msg)


def test_silhouettes_with_one_stamp_too_many_raise() -> None:
    with pytest.raises(ValueError, match="source_stamps_ns"):
        _silhouettes(source_stamps_ns=(1, 2, 3))


def test_a_message_from_a_producer_without_source_stamps_is_read_with_none() -> None:
    msg = silhouettes_to_msg(
        _silhouettes(source_stamps_ns=(1, 2), frame_ids=("a_opt", "b_opt")), frame_id="world"
    )
    msg.source_stamps = []
    back = silhouettes_from_msg(msg)
    assert back.source_stamps_ns == ()
    assert back.names == tuple(msg.camera_names)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (
            lambda i: (setattr(i, "distortion_model", "equidistant"), setattr(i, "d", [0.1] * 4)),
            "not supported (supported",
        ),
        (lambda i: setattr(i, "d", [0.1, 0, 0, 0, 0, 0, 0, 0, 0.2]), "5 coefficients, d has 9"),
        (lambda i: (setattr(i, "distortion_model", ""), setattr(i, "d", [0.1])), "is empty but d"),
        (lambda i: setattr(i, "binning_x", 2), "binning 2x0 is not supported"),
        (lambda i: setattr(i.roi, "width", 16), "roi 16x0+0+0 is not supported"),
    ],
    ids=["fisheye", "plumb_bob-9", "empty-model", "binning", "roi"],
)
def test_a_lens_or_image_the_projection_does_not_model_is_refused(edit, needle) -> None:
    from vgd_ros.errors import CalibrationError

    rig = camera_ring(2, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    edit(msg.camera_infos[1])
    with pytest.raises(CalibrationError, match=rf"camera 'cam01': .*{re.escape(needle)}"):
        rig_from_msg(msg)


def test_fewer_plumb_bob_coefficients_and_a_full_roi_are_taken() -> None:
    rig = camera_ring(1, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    info = msg.camera_infos[0]
    info.d = [-0.1, 0.01, 0.0, 0.0]  # k1, k2, p1, p2: k3 zero
    info.roi.width, info.roi.height = 32, 24
    (camera,) = rig_from_msg(msg)[0].cameras
    assert camera.D.tolist() == [-0.1, 0.01, 0.0, 0.0]


def test_a_pinhole_under_any_name_and_an_old_8_coefficient_plumb_bob_are_taken() -> None:
    rig = camera_ring(2, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    msg.camera_infos[0].distortion_model, msg.camera_infos[0].d = "equidistant", [0.0] * 4
    # Imported before the lens models were checked: 8 OpenCV coefficients labelled plumb_bob.
    msg.camera_infos[1].d = [0.1, 0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0]
    pinhole, rational = rig_from_msg(msg)[0].cameras
    assert not np.any(pinhole.D)
    assert rational.distortion_model == "rational_polynomial"
    assert rational.D.tolist() == [0.1, 0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0]


@pytest.mark.parametrize("name", ["cam 01", "1cam", "", "cam/", "/cam", "a//b", "~/cam", "{node}"])
def test_a_camera_name_that_is_no_topic_name_refuses_the_calibration_naming_it(name) -> None:
    from vgd_ros.errors import CalibrationError

    msg = rig_to_msg(camera_ring(2, size=(32, 24), center=np.zeros(3), radius=1.0), stamp_ns=0)
    msg.camera_names = [name, "cam01"]
    with pytest.raises(CalibrationError, match=rf"camera {re.escape(repr(name))}: camera_names"):
        rig_from_msg(msg)


@pytest.mark.parametrize("name", ["cam00", "_c", "left/cam_1", "Cam__X", "a/b/c"])
def test_a_camera_name_taken_is_one_rclpy_subscribes_to(name) -> None:
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    from vgd_ros.conversions.camera import check_camera_name

    check_camera_name(name)
    validate_full_topic_name(expand_topic_name(f"{name}/image_raw", "node", "/"))


def _set(field: str, index: int, value: float):
    def edit(info) -> None:
        values = list(getattr(info, field))
        values[index] = value
        setattr(info, field, values)

    return edit


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (_set("k", 2, 5000.0), "k's principal point (5000, 11.5) lies outside the 32x24 image"),
        (_set("k", 5, -3.0), "k's principal point (15.5, -3) lies outside"),
        (lambda i: setattr(i, "r", list(2 * np.eye(3).ravel())), "is not a rotation"),
        (_set("r", 4, np.nan), "is not a rotation"),
        (_set("p", 3, np.nan), "0.0, 15.5, nan, 0.0"),
    ],
    ids=["cx-5000", "cy-negative", "r-2I", "r-nan", "p-nan"],
)
def test_an_impossible_principal_point_or_rectification_is_refused(edit, needle) -> None:
    # These were accepted silently: r and p are not used, but what they hold must be what
    # they claim.
    from vgd_ros.errors import CalibrationError

    rig = camera_ring(2, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    edit(msg.camera_infos[1])
    with pytest.raises(CalibrationError, match=rf"camera 'cam01': .*{re.escape(needle)}"):
        rig_from_msg(msg)


def test_an_unset_rectification_is_taken() -> None:
    rig = camera_ring(2, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    msg.camera_infos[0].r = [0.0] * 9
    msg.camera_infos[0].p = [0.0] * 12
    assert rig_from_msg(msg)[0].names == ("cam00", "cam01")


def test_a_huge_quaternion_component_is_refused_without_an_overflow() -> None:
    # Found by the fuzz: its norm overflowed (a RuntimeWarning) before the refusal.
    from vgd_ros.errors import CalibrationError

    rig = camera_ring(2, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    msg = rig_to_msg(rig, stamp_ns=0)
    msg.camera_poses[0].orientation.w = 1e300
    with pytest.raises(CalibrationError, match=r"camera 'cam00': orientation .* unit quaternion"):
        rig_from_msg(msg)
