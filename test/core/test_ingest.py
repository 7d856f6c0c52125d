"""The ingest stage: 8-bit rounding of foreground probabilities, pixels it cannot read."""

from __future__ import annotations

import numpy as np
import pytest

from vgd_ros.core.ingest import (
    IMAGE_KIND_FRAMES,
    IMAGE_KIND_SILHOUETTES,
    IngestParams,
    IngestStage,
    quantize_probability,
)
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.errors import ImageMismatchError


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
