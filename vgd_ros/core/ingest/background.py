"""Per-camera background models that turn images into foreground probabilities.

``method="gaussian"``: a per-pixel, per-channel Gaussian (mean and variance learned from
background frames, as in Kakadiaris & Metaxas). Mild lighting changes are absorbed by a per-frame
global gain per channel: the median over pixels of image / background mean, which foreground
covering less than half of the image does not move. The foreground probability of a pixel is a
logistic of its Mahalanobis distance d to the gain-compensated background::

    d^2 = sum_c (x_c - g_c mu_c)^2 / (g_c^2 var_c + min_sigma^2)
    f   = 1 / (1 + exp(-slope * (d - d_half)))

With the defaults (``d_half`` = 3.5, ``slope`` = 2) a background pixel of a 3-channel image has
d > 3.5 with probability 0.7 % (chi-square, 3 degrees of freedom), and f reaches 0.95 at d = 5.

``method="mog2"`` / ``"knn"``: OpenCV's ``createBackgroundSubtractorMOG2`` / ``KNN``, fed the
gain-compensated image too. Their labels map to probabilities: foreground (255) → 1, shadow (127)
→ ``shadow_probability``, background (0) → 0. The fusion's P_D / P_FA already express how much a
binary detector is trusted.

Silhouettes travel as mono8 images, P × 255 rounded to 256 levels, and that is what the models
return (:meth:`BackgroundModel.foreground_levels`): the level of the probability, bit for bit
what rounding :meth:`BackgroundModel.foreground_probability` to 8 bits gives, without the float32
image in between. ``silhouette_to_levels`` passes an input that is already a silhouette (mono8
mask, or grey probability) through as its levels.

References:
    I. A. Kakadiaris and D. Metaxas, "Model-based estimation of 3D human motion", IEEE TPAMI
    22(12), 2000 (background model). Z. Zivkovic, "Improved adaptive Gaussian mixture model for
    background subtraction", ICPR 2004 (MOG2); Z. Zivkovic and F. van der Heijden, "Efficient
    adaptive density estimation per image pixel for the task of background subtraction", Pattern
    Recognition Letters 27(7), 2006 (KNN). J.-S. Franco and E. Boyer, ICCV 2005 (the fusion
    that consumes these probabilities).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from vgd_ros.errors import ImageMismatchError

__all__ = [
    "BackgroundModel",
    "BackgroundParams",
    "as_image",
    "probability_levels",
    "silhouette_to_levels",
]

_METHODS = ("gaussian", "mog2", "knn")
# The gain is estimated on every 4th pixel of every 4th row: 1/16 of the pixels is plenty for a
# median and keeps it well under a millisecond at 640x480.
_GAIN_STRIDE = 4
# The lower quartile of |x| for x ~ N(0, 1): the frame's noise sigma is its quartile over this.
_QUARTILE_OF_HALF_NORMAL = np.float32(0.31863936)
# Frames whose squared grey levels a uint32 sum holds (255² each) without overflowing.
_UINT32_FRAMES = (2**32 - 1) // 255**2
# Background means darker than this (grey levels) carry too little signal to estimate a gain.
_GAIN_MIN_MEAN = 10.0
# The largest grey level: a pixel there is clipped, so its ratio to the background understates
# a brightening, and the level expected of the background is clipped alike.
_SATURATED = np.float32(255.0)


@numba.njit(cache=True, error_model="numpy")
def _scaled_distance(
    x0: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    mean: np.ndarray,
    var: np.ndarray,
    gain: np.ndarray,
    floor: np.ndarray,
    d_half: np.float32,
    half_slope: np.float32,
    out: np.ndarray,
) -> None:
    """``out = (d - d_half) * half_slope``, d the Mahalanobis distance of each pixel.

    The image comes as its channel planes ``x0, x1, x2`` (flat uint8; one channel: ``x0``, the
    others unused), the model as planes too (``mean``, ``var``: (C, H·W) float32), so that each
    loop reads contiguous memory and the compiler runs it on vector registers (10x faster than
    the loop over interleaved pixels). The float32 operations and their order are those of the
    numpy formulation ``d2 += diff * diff / (g**2 * var + floor)`` (``floor`` per channel) with
    ``diff = x - min(g * mean, 255)``, channel after channel, so the result is bit-identical to
    it (no fastmath: nothing is reassociated or fused; the divisor is positive, so numpy's
    error model changes no value). The expected level is clipped as the sensor clips: a
    background already near white that brightens reads 255, not g · mean, and stays background.
    """
    zero = np.float32(0.0)
    g0 = gain[0]
    s0 = g0 * g0
    if mean.shape[0] == 1:
        for i in range(out.size):
            a = np.float32(x0[i]) - min(g0 * mean[0, i], _SATURATED)
            d2 = zero + a * a / (s0 * var[0, i] + floor[0])
            out[i] = (np.sqrt(d2) - d_half) * half_slope
        return
    g1, g2 = gain[1], gain[2]
    s1, s2 = g1 * g1, g2 * g2
    for i in range(out.size):
        a = np.float32(x0[i]) - min(g0 * mean[0, i], _SATURATED)
        d2 = zero + a * a / (s0 * var[0, i] + floor[0])
        b = np.float32(x1[i]) - min(g1 * mean[1, i], _SATURATED)
        d2 = d2 + b * b / (s1 * var[1, i] + floor[1])
        c = np.float32(x2[i]) - min(g2 * mean[2, i], _SATURATED)
        d2 = d2 + c * c / (s2 * var[2, i] + floor[2])
        out[i] = (np.sqrt(d2) - d_half) * half_slope


@numba.njit(cache=True)
def _tanh_levels(t: np.ndarray, out: np.ndarray) -> None:
    """``out = rint(clip((t * 0.5 + 0.5) * 255, 0, 255))`` as uint8, NaN as 0: the mono8 level of
    the logistic ``t / 2 + 1/2`` whose ``tanh`` is ``t``.

    The float32 operations and their order are those of :meth:`BackgroundModel.
    foreground_probability` (``t * 0.5``, then ``+ 0.5``) followed by :func:`probability_levels`,
    so the level is bit-identical to rounding the probability image; one pass instead of four,
    and no float32 image is written.
    """
    half = np.float32(0.5)
    for i in range(t.size):
        out[i] = _level(t[i] * half + half)


@numba.njit(cache=True, inline="always")
def _level(probability: np.float32) -> np.uint8:
    """``rint(clip(P, 0, 1) * 255)`` of a float32 probability, NaN as 0."""
    scale = np.float32(255.0)
    q = min(np.rint(probability * scale), scale)
    if not q > 0:  # negative, -0.0 or NaN: level 0, as clipping first gives
        q = np.float32(0.0)
    return np.uint8(q)


@numba.njit(cache=True)
def _probability_levels(probability: np.ndarray, out: np.ndarray) -> None:
    for i in range(probability.size):
        out[i] = _level(probability[i])


def probability_levels(probability: np.ndarray) -> np.ndarray:
    """Foreground probabilities as the 256 levels of a mono8 silhouette: uint8
    ``rint(clip(P, 0, 1) * 255)``, NaN as 0, of the same shape (float32 arithmetic)."""
    probability = np.ascontiguousarray(probability, dtype=np.float32)
    out = np.empty(probability.shape, np.uint8)
    _probability_levels(probability.reshape(-1), out.reshape(-1))
    return out


# Value buckets of the median's selection: enough that the ratios of a frame, crowded around its
# gain, spread over many of them.
_MEDIAN_BUCKETS = 16384


@numba.njit(cache=True, error_model="numpy")
def _order_statistics(values: np.ndarray, lower: int, upper: int) -> tuple[float, float]:
    """The order statistics of ranks ``lower <= upper`` (0-based) of finite ``values``: what
    ``np.sort(values)[[lower, upper]]`` gives, bit for bit.

    Exact: the values are counted into buckets of equal width between their minimum and maximum
    (bucketing is monotone, so ranks carry over), and only the one or two buckets holding the
    two ranks are sorted. Twice as fast as ``np.partition`` on the gain's ratios, which crowd
    around one value with many ties.
    """
    lo = values[0]
    hi = values[0]
    for v in values:
        lo = min(lo, v)
        hi = max(hi, v)
    if hi == lo:
        return lo, lo
    scale = (_MEDIAN_BUCKETS - 1) / (np.float64(hi) - np.float64(lo))
    counts = _bucket_counts(values, lo, scale)
    first, rank_in_first = _bucket_of_rank(counts, lower)
    last, rank_in_last = _bucket_of_rank(counts, upper)
    members = _bucket_members(values, lo, scale, first, last, counts[first : last + 1].sum())
    members.sort()
    return members[rank_in_first], members[counts[first:last].sum() + rank_in_last]


@numba.njit(cache=True, error_model="numpy")
def _middle_pair(values: np.ndarray) -> tuple[float, float]:
    """The order statistics of ranks ⌈n/2⌉ - 1 and ⌊n/2⌋ (0-based) of finite ``values``: the two
    a median of an even count averages (the same one twice for an odd count)."""
    upper = values.size // 2
    return _order_statistics(values, upper - 1 if values.size % 2 == 0 else upper, upper)


# The selection's passes are functions of their own: written inline in one function, the pass
# that collects the members took 8 times as long (0.14 ms of the gain's 0.18 per channel).
@numba.njit(cache=True, error_model="numpy")
def _bucket(value: np.float32, lo: np.float32, scale: float) -> int:
    return int((np.float64(value) - lo) * scale)


@numba.njit(cache=True, error_model="numpy")
def _bucket_counts(values: np.ndarray, lo: np.float32, scale: float) -> np.ndarray:
    counts = np.zeros(_MEDIAN_BUCKETS, np.int64)
    for v in values:
        counts[_bucket(v, lo, scale)] += 1
    return counts


@numba.njit(cache=True)
def _bucket_of_rank(counts: np.ndarray, rank: int) -> tuple[int, int]:
    """The bucket holding the value of ``rank`` (0-based), and the rank within it."""
    below = 0
    for b in range(counts.size):
        if rank < below + counts[b]:
            return b, rank - below
        below += counts[b]
    return counts.size - 1, rank - below  # not reached: rank < the count of values


@numba.njit(cache=True, error_model="numpy")
def _bucket_members(
    values: np.ndarray, lo: np.float32, scale: float, first: int, last: int, count: int
) -> np.ndarray:
    members = np.empty(count, values.dtype)
    j = 0
    for v in values:
        b = _bucket(v, lo, scale)
        if first <= b <= last:
            members[j] = v
            j += 1
    return members


def median_of_finite(values: np.ndarray) -> np.floating:
    """``np.median`` of a non-empty 1-D float array without NaN or infinity, bit for bit (the
    two middle values averaged by ``np.mean``, as ``np.median`` does), in a fraction of the time
    on crowded values."""
    low, high = _middle_pair(values)
    if values.size % 2:
        return values.dtype.type(high)
    return np.mean(np.array([low, high], dtype=values.dtype))


@dataclass(frozen=True)
class BackgroundParams:
    """Parameters of :class:`BackgroundModel`.

    Attributes:
        method: ``"gaussian"``, ``"mog2"`` or ``"knn"``.
        learn_frames: frames that :meth:`BackgroundModel.update` learns before it segments.
        gain_compensation: estimate and undo a global per-channel gain on every frame.
        max_gain_change: the estimated gain is clipped to [1 / this, this].
        d_half: Mahalanobis distance at which f = 0.5 (gaussian).
        slope: logistic slope per unit of distance (gaussian).
        min_sigma: noise floor added in quadrature to the learned standard deviation, grey
            levels (gaussian); covers quantisation and the noise that a few frames underestimate.
        frame_noise: estimate on every frame, per channel, the noise that the learned variance
            does not explain, and raise the floor to it (gaussian). The estimate is robust: the
            lower quartile of |image - gain · mean| over the gain's pixels, as a Gaussian's
            sigma (the quartile / 0.3186), squared, minus the median learned variance.
            Our choice, not in Kakadiaris & Metaxas: with one background frame the learned
            variance is 0 while the difference of two noisy frames has twice the sensor's
            variance, so at 5 grey levels of noise ``min_sigma`` alone called most pixels
            foreground and the grid filled with noise. The lower quartile still holds with the
            foreground covering half of the image.
        var_threshold: MOG2's ``varThreshold`` (squared Mahalanobis distance).
        dist2_threshold: KNN's ``dist2Threshold`` (squared distance, grey levels²).
        detect_shadows: let MOG2 / KNN label shadows.
        shadow_probability: probability given to shadow pixels (mog2, knn).
        learning_rate: OpenCV learning rate while segmenting (mog2, knn); 0 freezes the model
            as the gaussian one is, -1 lets OpenCV adapt.
    """

    method: str = "gaussian"
    learn_frames: int = 20
    gain_compensation: bool = True
    max_gain_change: float = 2.0
    d_half: float = 3.5
    slope: float = 2.0
    min_sigma: float = 3.0
    frame_noise: bool = True
    var_threshold: float = 16.0
    dist2_threshold: float = 400.0
    detect_shadows: bool = True
    shadow_probability: float = 0.0
    learning_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.method not in _METHODS:
            raise ValueError(f"method must be one of {_METHODS}, got {self.method!r}")
        positive = ("learn_frames", "d_half", "slope", "var_threshold", "dist2_threshold")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.max_gain_change >= 1.0:
            raise ValueError(f"max_gain_change must be >= 1, got {self.max_gain_change!r}")
        if not self.min_sigma > 0:
            raise ValueError(f"min_sigma must be > 0, got {self.min_sigma!r}")
        if not 0.0 <= self.shadow_probability <= 1.0:
            raise ValueError(
                f"shadow_probability must be in [0, 1], got {self.shadow_probability!r}"
            )
        if not (self.learning_rate == -1 or 0.0 <= self.learning_rate <= 1.0):
            raise ValueError(f"learning_rate must be -1 or in [0, 1], got {self.learning_rate!r}")


def as_image(image: np.ndarray) -> np.ndarray:
    """Check a bgr8 / rgb8 / mono8 image: (H, W, 3), (H, W, 1) or (H, W) uint8 → (H, W, C).

    The channel order does not matter to the models (it only has to stay the same).

    Raises:
        ImageMismatchError: (cause ``"encoding"``) another dtype or shape.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise ImageMismatchError(
            f"image must be uint8 (bgr8, rgb8 or mono8), got dtype {a.dtype}", "encoding"
        )
    if a.ndim == 2:
        return a[:, :, None]
    if a.ndim == 3 and a.shape[2] in (1, 3):
        return a
    raise ImageMismatchError(
        f"image must have shape (H, W), (H, W, 1) or (H, W, 3), got {a.shape!r}", "encoding"
    )


def silhouette_to_levels(mask: np.ndarray) -> np.ndarray:
    """A silhouette as mono8 levels (P(foreground) × 255), uint8 (H, W), a copy.

    uint8 values already are levels; float input is taken as a probability (see
    :func:`probability_levels`).

    Raises:
        ImageMismatchError: (cause ``"encoding"``) more than one channel, or another dtype.
    """
    a = np.asarray(mask)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        raise ImageMismatchError(
            f"mask must have shape (H, W) or (H, W, 1), got {a.shape!r}", "encoding"
        )
    if a.dtype == np.uint8:
        # A copy: the image may be a view of a message buffer that the queue outlives.
        return np.array(a, order="C")
    if np.issubdtype(a.dtype, np.floating):
        return probability_levels(a)
    raise ImageMismatchError(f"mask must be uint8 or float, got dtype {a.dtype}", "encoding")


class BackgroundModel:
    """Background model of one camera: learn background frames, then segment.

    Args:
        params: model parameters.

    Every pixel's mean is learned whatever the method (the gain compensation needs it); the
    variance only for ``"gaussian"``. Not thread-safe.
    """

    def __init__(self, params: BackgroundParams | None = None) -> None:
        self._params = params if params is not None else BackgroundParams()
        self._n = 0
        self._sum: np.ndarray | None = None
        self._sumsq: np.ndarray | None = None
        self._subtractor: cv2.BackgroundSubtractor | None = None
        # Mean and variance as float32 channel planes (C, H, W), for the compiled distance.
        self._cache: tuple[np.ndarray, np.ndarray] | None = None
        self._gain_cache: list[tuple[np.ndarray, np.ndarray, np.float32]] | None = None
        p = self._params
        if p.method == "mog2":
            self._subtractor = cv2.createBackgroundSubtractorMOG2(
                history=max(p.learn_frames, 2),
                varThreshold=p.var_threshold,
                detectShadows=p.detect_shadows,
            )
        elif p.method == "knn":
            self._subtractor = cv2.createBackgroundSubtractorKNN(
                history=max(p.learn_frames, 2),
                dist2Threshold=p.dist2_threshold,
                detectShadows=p.detect_shadows,
            )

    @property
    def params(self) -> BackgroundParams:
        return self._params

    @property
    def n_learned(self) -> int:
        """Number of background frames learned so far."""
        return self._n

    @property
    def mean(self) -> np.ndarray:
        """Per-pixel background mean, float32 (H, W, C), grey levels."""
        if self._sum is None:
            raise ValueError("mean is undefined before learn() has seen a frame (n_learned=0)")
        return (self._sum / self._n).astype(np.float32)

    def learn(self, image: np.ndarray) -> None:
        """Add one background frame (no foreground in it) to the model."""
        img = as_image(image)
        if self._sum is None:
            # Integer sums: exact, as float64 ones were (the statistics are the same), and ten
            # times faster to add to (0.6 ms a 640x480 bgr8 frame instead of 6).
            self._sum = np.zeros(img.shape, dtype=np.uint32)
            self._sumsq = np.zeros(img.shape, dtype=np.uint32)
        elif img.shape != self._sum.shape:
            raise _shape_mismatch(self._sum.shape, img.shape)
        assert self._sumsq is not None
        if self._n == _UINT32_FRAMES:
            # One more frame could overflow a sum of squares: wider sums from here on.
            self._sum = self._sum.astype(np.uint64)
            self._sumsq = self._sumsq.astype(np.uint64)
        np.add(self._sum, img, out=self._sum)
        np.add(self._sumsq, np.square(img, dtype=self._sumsq.dtype), out=self._sumsq)
        self._n += 1
        if self._subtractor is not None:
            # Learn at the rate of a cumulative mean, so every learning frame weighs the same.
            self._subtractor.apply(img, learningRate=1.0 / self._n)
        self._cache = None
        self._gain_cache = None

    def update(self, image: np.ndarray) -> np.ndarray | None:
        """Learn the first ``learn_frames`` frames (returns None), then segment: the frame's
        :meth:`foreground_levels`."""
        if self._n < self._params.learn_frames:
            self.learn(image)
            return None
        return self.foreground_levels(image)

    def gain(self, image: np.ndarray) -> np.ndarray:
        """Per-channel global gain of ``image`` relative to the background mean, shape (C,)."""
        img = as_image(image)
        if self._sum is None:
            raise ValueError("gain is undefined before learn() has seen a frame (n_learned=0)")
        if img.shape != self._sum.shape:
            raise _shape_mismatch(self._sum.shape, img.shape)
        return self._gain_of(self._samples(img))

    def _samples(self, img: np.ndarray) -> list[np.ndarray]:
        """Per channel, the frame's grey levels at the pixels that estimate the gain and the
        noise (see :meth:`_gain_reference`), float32."""
        s = _GAIN_STRIDE
        return [
            img[::s, ::s, c][where].astype(np.float32)
            for c, (where, _, _) in enumerate(self._gain_reference())
        ]

    def _gain_of(self, samples: list[np.ndarray]) -> np.ndarray:
        g = np.ones(len(samples), dtype=np.float32)
        for c, (sub, (_, ref, _)) in enumerate(zip(samples, self._gain_reference())):
            unclipped = sub < _SATURATED
            if np.any(unclipped):
                g[c] = median_of_finite(sub[unclipped] / ref[unclipped])
        m = self._params.max_gain_change
        return np.clip(g, 1.0 / m, m)

    def _gain_reference(self) -> list[tuple[np.ndarray, np.ndarray, np.float32]]:
        """Per channel: which subsampled pixels estimate the gain (and the frame's noise), their
        background means and the median of their learned variances."""
        if self._gain_cache is None:
            mean, var = self._stats()
            s = _GAIN_STRIDE
            self._gain_cache = []
            for c in range(mean.shape[0]):
                ref = mean[c, ::s, ::s]
                where = ref > _GAIN_MIN_MEAN
                learned = var[c, ::s, ::s][where]
                median_var = np.float32(np.median(learned)) if learned.size else np.float32(0)
                self._gain_cache.append((where, ref[where], median_var))
        return self._gain_cache

    def noise_floor(self, image: np.ndarray, gain: np.ndarray) -> np.ndarray:
        """Per-channel variance floor of the distance (``BackgroundParams.min_sigma`` and, with
        ``frame_noise``, this frame's unexplained noise), float32 (C,), grey levels²."""
        img = as_image(image)
        return self._noise_floor_of(self._samples(img) if self._params.frame_noise else [], gain)

    def _noise_floor_of(self, samples: list[np.ndarray], gain: np.ndarray) -> np.ndarray:
        p = self._params
        floor = np.full(len(self._gain_reference()), p.min_sigma**2, dtype=np.float32)
        if not p.frame_noise:
            return floor
        for c, (sub, (_, ref, median_var)) in enumerate(zip(samples, self._gain_reference())):
            if sub.size < 4:
                continue
            spread = np.abs(sub - np.minimum(gain[c] * ref, _SATURATED))
            # The value np.partition(spread, k)[k] gives, exactly, in a fraction of its time.
            k = sub.size // 4
            quartile = spread.dtype.type(_order_statistics(spread, k, k)[0])
            noise_var = (quartile / _QUARTILE_OF_HALF_NORMAL) ** 2
            floor[c] = max(floor[c], noise_var - gain[c] * gain[c] * median_var)
        return floor

    def _stats(self) -> tuple[np.ndarray, np.ndarray]:
        """Background mean and variance as float32 channel planes (C, H, W), computed once after
        learning changes."""
        if self._cache is None:
            assert self._sum is not None
            assert self._sumsq is not None
            mean = self._sum / self._n
            var = np.maximum(self._sumsq / self._n - mean * mean, 0.0)
            self._cache = tuple(
                np.ascontiguousarray(np.moveaxis(a, 2, 0), dtype=np.float32) for a in (mean, var)
            )
        return self._cache

    def foreground_probability(self, image: np.ndarray) -> np.ndarray:
        """P(foreground) of every pixel of ``image``, float32 (H, W) in [0, 1].

        Args:
            image: bgr8 / rgb8 / mono8 frame of the learned size and channel count.
        """
        img, g, samples = self._checked(image, "foreground_probability")
        if self._subtractor is not None:
            labels = self._labels(img, g)
            out = (labels == 255).astype(np.float32)
            if self._params.shadow_probability > 0:
                out[labels == 127] = self._params.shadow_probability
            return out
        z = self._tanh_of_distance(img, g, samples)
        z *= np.float32(0.5)
        z += np.float32(0.5)
        return z

    def foreground_levels(self, image: np.ndarray) -> np.ndarray:
        """P(foreground) × 255 of every pixel of ``image`` rounded to a mono8 level, uint8 (H, W):
        bit for bit ``probability_levels(foreground_probability(image))``, in about half the time
        (no float32 image is written).

        Args:
            image: bgr8 / rgb8 / mono8 frame of the learned size and channel count.
        """
        img, g, samples = self._checked(image, "foreground_levels")
        if self._subtractor is not None:
            labels = self._labels(img, g)
            out = np.where(labels == 255, np.uint8(255), np.uint8(0))
            shadow = self._params.shadow_probability
            if shadow > 0:
                out[labels == 127] = probability_levels(np.float32(shadow))
            return out
        t = self._tanh_of_distance(img, g, samples)
        out = np.empty(t.shape, np.uint8)
        _tanh_levels(t.reshape(-1), out.reshape(-1))
        return out

    def _checked(self, image: np.ndarray, caller: str) -> tuple[np.ndarray, np.ndarray, list]:
        """The image as (H, W, C) after the checks the segmentation needs, its gain and the
        gain's samples of it (which the noise floor reads too)."""
        if self._n == 0:
            raise ValueError(f"{caller} needs a learned model, got n_learned=0")
        img = as_image(image)
        if img.shape != self._sum.shape:
            # The compiled distance indexes the model with the image's shape: check it here.
            raise _shape_mismatch(self._sum.shape, img.shape)
        p = self._params
        samples = self._samples(img) if p.gain_compensation or p.frame_noise else []
        if p.gain_compensation:
            return img, self._gain_of(samples), samples
        return img, np.ones(img.shape[2], np.float32), samples

    def _labels(self, img: np.ndarray, g: np.ndarray) -> np.ndarray:
        """OpenCV's labels of the frame (255 foreground, 127 shadow, 0 background)."""
        # OpenCV models have no gain input: bring the frame back to the background's level.
        level = np.clip(np.rint(img.astype(np.float32) / g), 0, 255).astype(np.uint8)
        return self._subtractor.apply(level, learningRate=self._params.learning_rate)

    def _tanh_of_distance(self, img: np.ndarray, g: np.ndarray, samples: list) -> np.ndarray:
        """``tanh((d - d_half) * slope / 2)``, float32 (H, W): the logistic of the distance is
        half of it plus a half (via tanh so that no exp overflows)."""
        p = self._params
        mean, var = self._stats()
        channels = mean.shape[0]
        # Contiguous channel planes (OpenCV's split is a fraction of the distance's time).
        # One channel: a copy, writable whatever the image's buffer (a message's is read-only),
        # so that the kernel has one compiled signature.
        planes = cv2.split(img) if channels == 3 else (np.array(img[:, :, 0], order="C"),) * 3
        z = np.empty(img.shape[:2], dtype=np.float32)
        _scaled_distance(
            *(plane.reshape(-1) for plane in planes), mean.reshape(channels, -1),
            var.reshape(channels, -1), g.astype(np.float32), self._noise_floor_of(samples, g),
            np.float32(p.d_half), np.float32(0.5 * p.slope), z.reshape(-1),
        )  # fmt: skip
        return np.tanh(z, out=z)


def _shape_mismatch(learned: tuple[int, ...], got: tuple[int, ...]) -> ImageMismatchError:
    cause = "size" if got[:2] != learned[:2] else "channels"
    return ImageMismatchError(f"image shape must be {learned!r}, got {got!r}", cause)
