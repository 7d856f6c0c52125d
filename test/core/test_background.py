"""Tests of the background models on synthetic frames with a known foreground."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vgd_ros.core.ingest.background import (
    BackgroundModel,
    BackgroundParams,
    as_image,
    probability_levels,
)
from vgd_ros.errors import ImageMismatchError

H, W = 120, 160
NOISE = 3.0  # sensor noise, grey levels


def texture(rng: np.random.Generator, channels: int) -> np.ndarray:
    """Smooth random texture uniformly spread over [40, 210] grey levels, float (H, W, C)."""
    t = cv2.GaussianBlur(rng.random((H, W, channels)).astype(np.float32), (0, 0), 3)
    t = t.reshape(H, W, channels)
    # Ranks make the blurred values uniform again (blurring concentrates them at the mean).
    ranks = np.argsort(np.argsort(t, axis=None)).reshape(t.shape) / t.size
    return 40 + 170 * ranks


def frame(base: np.ndarray, rng: np.random.Generator, gain: float = 1.0) -> np.ndarray:
    img = gain * base + rng.normal(0, NOISE, base.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def scene(channels: int, seed: int = 0) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Background frames, a test frame (foreground ellipse, gain 1.1), the true mask."""
    rng = np.random.default_rng(seed)
    bg = texture(rng, channels)
    learn = [frame(bg, rng) for _ in range(20)]
    mask = np.zeros((H, W), np.uint8)
    cv2.ellipse(mask, (80, 60), (30, 45), 20, 0, 360, 1, -1)
    fg = texture(rng, channels)
    test = np.where(mask[:, :, None] > 0, fg, bg)
    img = frame(test, rng, gain=1.1)
    return learn, img.reshape((H, W) if channels == 1 else (H, W, channels)), mask > 0


def precision_recall(prob: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    found = prob >= 0.5
    tp = np.sum(found & truth)
    return tp / max(found.sum(), 1), tp / truth.sum()


def trained(params: BackgroundParams, learn: list[np.ndarray]) -> BackgroundModel:
    model = BackgroundModel(params)
    for img in learn:
        model.learn(img)
    return model


# Thresholds: independent textures spanning 170 grey levels coincide within the ~3.5 sigma
# tolerance in all three channels for well under 1 % of the pixels, and a background pixel
# exceeds 3.5 sigma with probability 0.7 % (chi-square, 3 dof): 0.95 leaves margin for both.
@pytest.mark.parametrize(
    ("method", "channels", "min_precision", "min_recall"),
    [
        ("gaussian", 3, 0.95, 0.95),
        # One channel: a foreground grey level falls within the tolerance (about +-15) of the
        # background's for about 2 * 15 / 170 = 18 % of the pixels.
        ("gaussian", 1, 0.95, 0.75),
        ("mog2", 3, 0.95, 0.95),
        ("knn", 3, 0.95, 0.95),
    ],
)
def test_foreground_is_found_under_a_gain_change(
    method: str, channels: int, min_precision: float, min_recall: float
) -> None:
    learn, img, truth = scene(channels)
    model = trained(BackgroundParams(method=method), learn)
    prob = model.foreground_probability(img)
    assert prob.dtype == np.float32
    assert prob.shape == (H, W)
    assert prob.min() >= 0.0
    assert prob.max() <= 1.0
    precision, recall = precision_recall(prob, truth)
    assert precision >= min_precision
    assert recall >= min_recall


def test_gain_compensation_is_what_absorbs_the_lighting_change() -> None:
    learn, img, truth = scene(3)
    model = trained(BackgroundParams(), learn)
    np.testing.assert_allclose(model.gain(img), 1.1, atol=0.01)
    # Without the frame's noise estimate too: that would take the uncompensated gain for noise.
    off = trained(BackgroundParams(gain_compensation=False, frame_noise=False), learn)
    assert precision_recall(off.foreground_probability(img), truth)[0] < 0.8


@pytest.mark.parametrize("channels", [1, 3])
def test_one_noisy_background_frame_is_enough_with_the_frame_noise(channels: int) -> None:
    # One background frame learns no variance, and the difference of two frames with 6 grey
    # levels of noise has twice their variance: the floor of min_sigma alone calls much of the
    # background foreground, the frame's own noise estimate keeps it background.
    rng = np.random.default_rng(4)
    bg = texture(rng, channels)
    mask = np.zeros((H, W), bool)
    mask[30:90, 50:110] = True
    fg = texture(rng, channels)
    noisy = [
        np.clip(np.rint(b + rng.normal(0, 6.0, b.shape)), 0, 255).astype(np.uint8)
        for b in (bg, np.where(mask[:, :, None], fg, bg))
    ]
    plain = trained(BackgroundParams(frame_noise=False), noisy[:1])
    robust = trained(BackgroundParams(), noisy[:1])
    false_plain = np.mean(plain.foreground_probability(noisy[1])[~mask] >= 0.5)
    false_robust = np.mean(robust.foreground_probability(noisy[1])[~mask] >= 0.5)
    assert false_plain > 0.15
    assert false_robust < 0.02
    recall = precision_recall(robust.foreground_probability(noisy[1]), mask)[1]
    assert recall > (0.95 if channels == 3 else 0.6)


def test_the_frame_noise_leaves_a_well_learned_model_as_it_was() -> None:
    # Twenty frames learn the noise: the frame's estimate explains nothing more, and the floor
    # stays min_sigma.
    learn, img, _ = scene(3, seed=2)
    model = trained(BackgroundParams(), learn)
    g = model.gain(img)
    np.testing.assert_array_equal(
        model.noise_floor(img, g), np.full(3, np.float32(model.params.min_sigma**2))
    )


def test_update_learns_then_segments_deterministically() -> None:
    learn, img, _ = scene(3, seed=4)
    model = BackgroundModel(BackgroundParams(learn_frames=len(learn)))
    assert all(model.update(x) is None for x in learn)
    assert model.n_learned == len(learn)
    a = model.update(img)
    b = trained(BackgroundParams(), learn).foreground_levels(img)
    assert a is not None
    np.testing.assert_array_equal(a, b)


def test_background_frame_is_mostly_background() -> None:
    learn, _, _ = scene(3, seed=5)
    model = trained(BackgroundParams(), learn[:-1])
    assert np.mean(model.foreground_probability(learn[-1]) >= 0.5) < 0.01


@pytest.mark.parametrize("gain_compensation", [True, False])
def test_an_image_of_another_shape_than_the_model_is_refused(gain_compensation: bool) -> None:
    model = BackgroundModel(BackgroundParams(gain_compensation=gain_compensation))
    model.learn(np.full((4, 5), 100, np.uint8))
    for wrong, cause in ((np.full((4, 5, 3), 100, np.uint8), "channels"),
                         (np.full((6, 5), 100, np.uint8), "size")):  # fmt: skip
        with pytest.raises(ImageMismatchError, match="image shape must be") as raised:
            model.foreground_probability(wrong)
        assert raised.value.cause == cause


def test_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="uint8"):
        as_image(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match="shape"):
        as_image(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(ValueError, match="method"):
        BackgroundParams(method="median")
    with pytest.raises(ValueError, match="min_sigma"):
        BackgroundParams(min_sigma=0.0)
    model = BackgroundModel()
    with pytest.raises(ValueError, match="n_learned"):
        model.foreground_probability(np.zeros((4, 4), np.uint8))
    model.learn(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        model.learn(np.zeros((4, 5, 3), np.uint8))


@pytest.mark.parametrize("channels", [1, 3])
def test_compiled_distance_equals_the_numpy_formulation(channels: int) -> None:
    learn, img, _ = scene(channels, seed=6)
    model = trained(BackgroundParams(), learn)
    # A strided view, as an image message with row padding gives it.
    padded = np.zeros((H, W + 7, channels), np.uint8)
    padded[:, :W] = img.reshape(H, W, channels)
    view = padded[:, :W]
    got = model.foreground_probability(view)
    p = model.params
    x = view.astype(np.float32)
    mean, var = model._stats()  # the learned float32 statistics the kernel reads, per channel
    g = model.gain(view)
    d2 = np.zeros((H, W), np.float32)
    for c in range(channels):
        diff = x[:, :, c] - np.minimum(g[c] * mean[c], np.float32(255))
        d2 += diff * diff / ((g[c] * g[c]) * var[c] + model.noise_floor(view, g)[c])
    z = (np.sqrt(d2) - np.float32(p.d_half)) * np.float32(0.5 * p.slope)
    want = np.tanh(z) * np.float32(0.5) + np.float32(0.5)
    assert 0.05 < np.mean(want > 0.5) < 0.5
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    ("method", "channels", "shadow"),
    # Not knn: two knn models trained alike label a few pixels differently (its sampling).
    [("gaussian", 3, 0.0), ("gaussian", 1, 0.0), ("mog2", 3, 0.3), ("mog2", 3, 0.0)],
)
def test_levels_are_the_rounded_probabilities_bit_for_bit(method, channels, shadow) -> None:
    learn, img, _ = scene(channels, seed=7)
    params = BackgroundParams(method=method, shadow_probability=shadow)
    model = trained(params, learn)
    levels = model.foreground_levels(img)
    want = probability_levels(trained(params, learn).foreground_probability(img))
    assert levels.dtype == np.uint8
    assert levels.shape == (H, W)
    assert method != "gaussian" or len(np.unique(levels)) > 64  # tails and steep middle alike
    np.testing.assert_array_equal(levels, want)


def test_the_level_of_a_tanh_is_that_of_its_probability_at_every_rounding_boundary() -> None:
    from vgd_ros.core.ingest.background import _tanh_levels

    # tanh values whose probability t / 2 + 1/2 lands on each level's halfway point, and the
    # float32 neighbours on either side: where a different operation order would round the
    # other way.
    halfway = (np.arange(256, dtype=np.float32) + np.float32(0.5)) / np.float32(255.0)
    t = halfway * np.float32(2.0) - np.float32(1.0)
    near = [np.nextafter(t, np.float32(s * 2)) for s in (-1, 1)]
    near += [np.nextafter(n, np.float32(s * 2)) for n, s in zip(near, (-1, 1))]
    t = np.concatenate([t, *near, np.float32([-1.0, 1.0, -0.0, np.nan])])
    got = np.empty(t.size, np.uint8)
    _tanh_levels(t, got)
    p = t * np.float32(0.5)
    p += np.float32(0.5)
    np.testing.assert_array_equal(got, probability_levels(p))


def test_a_saturated_background_that_brightens_stays_background() -> None:
    # A near-white wall over a quarter of the view; the light then rises by 15 %: the wall
    # reads 255, as the sensor clips, and must not turn into foreground.
    rng = np.random.default_rng(3)
    base = np.full((H, W, 1), 120.0)
    base[: H // 2, : W // 2] = 250.0
    model = trained(BackgroundParams(), [frame(base, rng) for _ in range(20)])
    brighter = frame(base, rng, gain=1.15)
    assert np.mean(brighter[: H // 2, : W // 2] == 255) > 0.9
    p = model.foreground_probability(brighter)
    assert model.gain(brighter)[0] == pytest.approx(1.15, abs=0.02)
    assert np.mean(p[: H // 2, : W // 2] > 0.5) < 0.01
    assert np.mean(p[H // 2 :, :] > 0.5) < 0.01


def _median_cases() -> list[np.ndarray]:
    rng = np.random.default_rng(11)
    cases = [rng.random(n, dtype=np.float32) for n in (1, 2, 3, 4, 101, 19200, 19201)]
    # The gain's ratios: grey levels over background means, crowded around 1 with many ties.
    levels = rng.integers(0, 255, 5000).astype(np.float32)
    cases.append(levels / np.clip(levels + rng.integers(-2, 3, 5000), 11, 255).astype(np.float32))
    cases += [
        np.full(6, 0.75, np.float32),  # all equal
        np.array([1, 1, 1, 2], np.float32),  # the middle pair in one bucket
        np.array([0.0, 1e-40, 3.0, 1e30], np.float32),  # far apart, a subnormal
        np.round(rng.random(1000) * 10) / 7,  # float64, few distinct values
    ]
    return cases


@pytest.mark.parametrize("values", _median_cases(), ids=lambda v: f"{v.dtype}x{v.size}")
def test_median_of_finite_is_numpys_median_bit_for_bit(values: np.ndarray) -> None:
    from vgd_ros.core.ingest.background import median_of_finite

    got, want = median_of_finite(values), np.median(values)
    assert got.dtype == want.dtype
    assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize("values", _median_cases(), ids=lambda v: f"{v.dtype}x{v.size}")
def test_order_statistics_are_numpys_partition_bit_for_bit(values: np.ndarray) -> None:
    from vgd_ros.core.ingest.background import _order_statistics

    # The noise floor's lower quartile of absolute differences: crowded near 0, many ties.
    spread = np.abs(values - np.median(values)).astype(values.dtype)
    for data in (values, spread):
        for k in sorted({0, data.size // 4, data.size // 2, data.size - 1}):
            got, _ = _order_statistics(data, k, k)
            assert data.dtype.type(got).tobytes() == np.partition(data, k)[k].tobytes()


def test_learned_statistics_are_those_of_float64_sums() -> None:
    learn, _, _ = scene(3, seed=8)
    model = trained(BackgroundParams(), learn)
    x = np.array(learn, dtype=np.float64)
    mean = x.sum(axis=0) / len(learn)
    var = np.maximum((x * x).sum(axis=0) / len(learn) - mean * mean, 0.0)
    got_mean, got_var = model._stats()
    np.testing.assert_array_equal(got_mean, np.moveaxis(mean, 2, 0).astype(np.float32))
    np.testing.assert_array_equal(got_var, np.moveaxis(var, 2, 0).astype(np.float32))


def test_sums_widen_before_a_frame_could_overflow_them() -> None:
    from vgd_ros.core.ingest import background

    model = BackgroundModel()
    white = np.full((2, 3), 255, np.uint8)
    model.learn(white)
    # As if the model had learned that many white frames (learning them all takes minutes).
    n = background._UINT32_FRAMES
    model._sum[...] = 255 * n
    model._sumsq[...] = 255 * 255 * n
    model._n = n
    model.learn(white)
    assert model._sumsq.dtype == np.uint64
    assert int(model._sumsq[0, 0, 0]) == 255 * 255 * (n + 1)  # no wrap around
    np.testing.assert_array_equal(model.mean, np.full((2, 3, 1), 255, np.float32))
