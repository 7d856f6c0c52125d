"""The ingest stage: foreground probabilities as mono8 levels, pixels it cannot read, the
stamps of its sets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vgd_ros.core.ingest.background import probability_levels, silhouette_to_levels
from vgd_ros.core.ingest.silhouettes import (
    IMAGE_KIND_FRAMES,
    IMAGE_KIND_SILHOUETTES,
    IngestParams,
    IngestStage,
)
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.errors import ImageMismatchError


def _reference(probability: np.ndarray) -> np.ndarray:
    """The definition: clip to [0, 1], round P x 255 to a level."""
    return np.rint(np.clip(probability, 0.0, 1.0) * 255.0).astype(np.uint8)


def test_levels_match_their_definition_at_every_level_boundary() -> None:
    halfway = (np.arange(256, dtype=np.float32) + np.float32(0.5)) / np.float32(255.0)
    edges = [halfway, np.nextafter(halfway, np.float32(0)), np.nextafter(halfway, np.float32(1))]
    outside = np.array([-2.0, -1e-6, -0.0, 0.0, 1.0, 1.5], dtype=np.float32)
    values = np.concatenate([*edges, outside]).reshape(-1, 6)  # 2D, as images are
    out = probability_levels(values)
    assert out.dtype == np.uint8
    assert out.shape == values.shape
    np.testing.assert_array_equal(out, _reference(values))


def test_nan_reads_as_background() -> None:
    assert probability_levels(np.array([[np.nan, 0.5]], np.float32)).tolist() == [[0, 128]]


def test_silhouettes_pass_through_as_their_levels() -> None:
    every = np.arange(256, dtype=np.uint8).reshape(16, 16)
    np.testing.assert_array_equal(silhouette_to_levels(every), every)
    # A float silhouette: its levels, as the old float32 round trip (P / 255, then rounded) gave.
    np.testing.assert_array_equal(
        silhouette_to_levels(every.astype(np.float32) / np.float32(255.0)), every
    )
    np.testing.assert_array_equal(
        silhouette_to_levels(np.array([[-0.5, 0.25], [1.5, 1.0]])), [[0, 64], [255, 255]]
    )
    assert silhouette_to_levels(every[:, :, None]).shape == (16, 16)
    with pytest.raises(ImageMismatchError, match="mask"):
        silhouette_to_levels(np.zeros((2, 2, 3), np.uint8))


def _stage(image_kind: int) -> IngestStage:
    rig = camera_ring(2, size=(8, 6), center=np.zeros(3), radius=1.0)
    return IngestStage(rig, IngestParams(), image_kind=image_kind)


@pytest.mark.parametrize(
    ("image_kind", "pixels", "needle"),
    [
        (IMAGE_KIND_FRAMES, np.zeros((6, 8), np.float32), "bgr8, rgb8, mono8"),
        (IMAGE_KIND_SILHOUETTES, np.zeros((6, 8, 3), np.uint8), "mono8, 32FC1"),
    ],
    ids=["float_frames", "colour_silhouettes"],
)
def test_pixels_the_image_kind_cannot_read_raise_a_typed_error(image_kind, pixels, needle):
    stage = _stage(image_kind)
    with pytest.raises(ImageMismatchError, match=needle) as caught:
        stage.add_image("cam00", 0, pixels)
    assert caught.value.cause == "encoding"
    assert "'cam00'" in str(caught.value)


def _subject(value: int, size=(8, 6)) -> np.ndarray:
    """A grey frame (value 90) with a bright square of ``value`` in the middle."""
    w, h = size
    pixels = np.full((h, w), 90, np.uint8)
    pixels[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = value
    return pixels


def _learned_stage() -> IngestStage:
    """Two cameras in frame mode whose background was learned from the frames before 100 ns."""
    rig = camera_ring(2, size=(8, 6), center=np.zeros(3), radius=1.0)
    stage = IngestStage(rig, IngestParams(), background_until_ns=100)
    for stamp in (0, 50):
        for name in rig.names:
            assert stage.add_image(name, stamp, _subject(90)) == []
    return stage


def test_a_stage_built_on_its_predecessor_keeps_the_background_and_the_queued_images() -> None:
    old = _learned_stage()
    assert old.add_image("cam00", 200, _subject(250)) == []  # waits for cam01 at 200
    new = IngestStage(old.rig, old.params, background_until_ns=100, previous=old)
    assert new.changed == ()
    (silhouettes,) = new.add_image("cam01", 200, _subject(250))
    for p in silhouettes.probabilities:
        assert p.dtype == np.uint8  # levels, P x 255
        assert p[2:4, 2:6].min() > 0.9 * 255  # the subject is foreground, not background
        assert p[0].max() < 0.1 * 255
    fresh = IngestStage(old.rig, old.params, background_until_ns=100)
    assert fresh.add_image("cam00", 300, _subject(250)) == []  # learning again: the defect
    assert "next 20 frames" in fresh.background_source(newest_stamp_ns=300)


def test_a_camera_of_another_size_or_image_kind_starts_afresh() -> None:
    old = _learned_stage()
    cam0, cam1 = old.rig.cameras
    bigger = dataclasses.replace(cam1, width=16, height=12)
    rig = dataclasses.replace(old.rig, cameras=(cam0, bigger))
    resized = IngestStage(rig, old.params, background_until_ns=100, previous=old)
    assert resized.changed == ("cam01",)
    assert resized._models["cam00"] is old._models["cam00"]
    assert resized._models["cam01"].n_learned == 0
    assert resized.add_image("cam01", 200, _subject(250, size=(16, 12))) == []  # learning
    assert resized.without_background == {}  # a changed camera learns, as its warning says
    text = resized.background_source(newest_stamp_ns=200)
    assert text.startswith("background_until is past, so its background is learned from its")
    assert "stamped before" in resized.background_source(newest_stamp_ns=50)
    silhouettes = IngestStage(old.rig, old.params, image_kind=IMAGE_KIND_SILHOUETTES, previous=old)
    assert silhouettes.changed == ("cam00", "cam01")


def test_a_camera_whose_background_frames_were_lost_is_left_out_of_the_sets() -> None:
    rig = camera_ring(4, size=(8, 6), center=np.zeros(3), radius=1.0)
    stage = IngestStage(rig, IngestParams(), background_until_ns=100)
    for stamp in (0, 50):
        for name in rig.names[:3]:  # cam03's background frames never arrive
            assert stage.add_image(name, stamp, _subject(90)) == []
    sets = []
    for stamp in (200, 300, 400, 500):
        for name in rig.names:
            sets += stage.add_image(name, stamp, _subject(250))
    sets += stage.flush()
    assert [s.stamp_ns for s in sets] == [200, 300, 400, 500]
    assert stage.without_background == {"cam03": 4}
    for silhouettes in sets:
        assert silhouettes.names == ("cam00", "cam01", "cam02")
        for p in silhouettes.probabilities:
            assert p[2:4, 2:6].min() > 0.9 * 255  # the subject stays foreground in the others
    # Without any camera's background frames, every camera learns from its first frames.
    none_learned = IngestStage(rig, IngestParams(), background_until_ns=100)
    assert none_learned.add_image("cam00", 200, _subject(250)) == []
    assert none_learned.without_background == {}


def test_sets_carry_each_camera_s_source_stamp_and_optical_frame() -> None:
    rig = camera_ring(3, size=(32, 24), center=np.array([0.0, 0.0, 1.0]), radius=1.0)
    cameras = list(rig.cameras)
    cameras[1] = dataclasses.replace(cameras[1], frame_id="middle_optical_frame")
    stage = IngestStage(
        dataclasses.replace(rig, cameras=tuple(cameras)),
        IngestParams(),
        image_kind=IMAGE_KIND_SILHOUETTES,
    )
    mask = np.zeros((24, 32), np.uint8)
    period = 100_000_000
    jitter = {"cam00": 2_000_000, "cam01": -3_000_000, "cam02": 0}
    sets = []
    for k in (1, 2):
        for name, offset in jitter.items():
            sets += stage.add_image(name, k * period + offset, mask)
    sets += stage.flush()
    assert [s.stamp_ns for s in sets] == [period + 2_000_000, 2 * period + 2_000_000]
    for k, s in enumerate(sets, start=1):
        assert s.names == ("cam00", "cam01", "cam02")
        assert s.source_stamps_ns == tuple(k * period + offset for offset in jitter.values())
        assert s.frame_ids == ("cam00_optical", "middle_optical_frame", "cam02_optical")
