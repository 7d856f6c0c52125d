"""The ingest stage: 8-bit rounding of foreground probabilities, the stamps of its sets."""

from __future__ import annotations

import dataclasses

import numpy as np

from vgd_ros.core.ingest import (
    IMAGE_KIND_SILHOUETTES,
    IngestParams,
    IngestStage,
    quantize_probability,
)
from vgd_ros.core.synthetic.rig import camera_ring


def _reference(probability: np.ndarray) -> np.ndarray:
    """The definition: clip to [0, 1], round P x 255 to a level, back to float32."""
    levels = np.rint(np.clip(probability, 0.0, 1.0) * 255.0).astype(np.uint8)
    return levels.astype(np.float32) / np.float32(255.0)


def test_quantization_matches_its_definition_bit_for_bit_at_every_level_boundary() -> None:
    halfway = (np.arange(256, dtype=np.float32) + np.float32(0.5)) / np.float32(255.0)
    edges = [halfway, np.nextafter(halfway, np.float32(0)), np.nextafter(halfway, np.float32(1))]
    outside = np.array([-2.0, -1e-6, -0.0, 0.0, 1.0, 1.5], dtype=np.float32)
    values = np.concatenate([*edges, outside]).reshape(-1, 6)  # 2D, as images are
    out = quantize_probability(values)
    assert out.dtype == np.float32
    assert out.shape == values.shape
    np.testing.assert_array_equal(out.view(np.uint32), _reference(values).view(np.uint32))


def test_quantized_values_are_the_256_levels_and_nan_reads_as_background() -> None:
    rng = np.random.default_rng(4)
    out = quantize_probability(rng.random((48, 64), dtype=np.float32))
    levels = out * np.float32(255.0)
    np.testing.assert_array_equal(levels, np.rint(levels))
    assert quantize_probability(np.array([[np.nan, 0.5]], np.float32))[0, 0] == 0.0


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
