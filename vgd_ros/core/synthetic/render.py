"""Rendering a synthetic scene into the images of a camera rig, with optional realism.

Every pixel's viewing ray (through the pixel centre, undistorted with the camera's own lens
model, so distortion is rendered exactly as :meth:`CameraModel.project` maps points) is cast
against the solids of the parts whose projected bounding box contains the pixel; the nearest hit
gives the part and its Lambertian shade. Pixels hitting no part show the static background: a
room (textured floor at z = 0 and walls) ray-cast once per camera, or a plain grey.

Realism (:class:`Realism`) adds Gaussian sensor noise, a slow global gain drift (lighting),
lens distortion, per-camera dropped frames and capture-stamp jitter. The published calibration
error is applied by the caller (:func:`~vgd_ros.core.synthetic.rig.perturb_rig`): rendering
always uses the true rig.
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from vgd_ros.core.synthetic.scenes import Scene
from vgd_ros.core.synthetic.skeleton import GroundTruthFrame
from vgd_ros.core.types import CameraModel, Rig

__all__ = [
    "EPOCH_NS",
    "CaptureFrame",
    "CapturedImage",
    "Realism",
    "Renderer",
    "capture",
    "frame_stamp_ns",
    "part_color",
    "pixel_rays",
]

#: Stamp of the first frame of every synthetic capture (fixed, so output is deterministic).
EPOCH_NS = 1_700_000_000 * 1_000_000_000

_LIGHT = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
_ROOM_HEIGHT = 3.5  # metres
_PLAIN_GREY = 110.0


@dataclass(frozen=True)
class Realism:
    """Realism options of a synthetic capture (all random draws come from the capture's seed).

    Attributes:
        noise_sigma: standard deviation of additive Gaussian pixel noise, grey levels (0-255).
        textured_background: render a textured room; otherwise a plain grey background.
        texture_contrast: relative amplitude of the room's texture (0.25: each surface's
            brightness varies by up to ±25 %), in [0, 1).
        gain_drift: relative change of the global gain from the first to the last frame
            (0.03: the last frame is 3 % brighter), a slow lighting change.
        distortion_k1: plumb_bob k1 of every lens (0: none); CameraInfo carries it.
        calib_rotation_deg: σ of each rotation-vector component of the error applied to the
            published camera orientations, degrees.
        calib_translation_m: σ per axis of the error of the published camera positions, metres.
        drop_rate: probability that a camera drops a given frame (no image, no camera_info).
        jitter_ms: σ of each camera's capture-stamp jitter around the nominal frame time,
            milliseconds (clipped to a quarter of the frame period); the image shows the scene
            at its own jittered stamp.
    """

    noise_sigma: float = 2.0
    textured_background: bool = True
    texture_contrast: float = 0.25
    gain_drift: float = 0.03
    distortion_k1: float = 0.0
    calib_rotation_deg: float = 0.0
    calib_translation_m: float = 0.0
    drop_rate: float = 0.0
    jitter_ms: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_sigma", "calib_rotation_deg", "calib_translation_m", "jitter_ms"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0 <= self.texture_contrast < 1:
            raise ValueError(f"texture_contrast must be in [0, 1), got {self.texture_contrast!r}")
        if not 0 <= self.drop_rate < 1:
            raise ValueError(f"drop_rate must be in [0, 1), got {self.drop_rate!r}")
        if not (math.isfinite(self.gain_drift) and abs(self.gain_drift) < 1):
            raise ValueError(f"gain_drift must be in (-1, 1), got {self.gain_drift!r}")
        if not (math.isfinite(self.distortion_k1) and abs(self.distortion_k1) <= 0.5):
            raise ValueError(f"distortion_k1 must be in [-0.5, 0.5], got {self.distortion_k1!r}")


def part_color(part_id: int) -> np.ndarray:
    """Distinct BGR colour (3,) in [0, 255] of a part: golden-ratio hue steps."""
    r, g, b = colorsys.hsv_to_rgb((part_id * 0.618034 + 0.1) % 1.0, 0.7, 0.95)
    return np.array([b, g, r]) * 255.0


def frame_stamp_ns(index: int, fps: float) -> int:
    """Nominal capture stamp of frame ``index`` at ``fps`` frames per second, nanoseconds."""
    return EPOCH_NS + round(index * 1e9 / fps)


def pixel_rays(cam: CameraModel) -> np.ndarray:
    """Unit viewing rays of every pixel centre in the world frame, shape (H*W, 3), row-major.

    Distorted pixel coordinates are undistorted by fixed-point iteration of the camera's own
    distortion model (the inverse of :meth:`CameraModel.project`), so rendering and projection
    agree to ~1e-9 px for mild lenses.
    """
    v, u = np.mgrid[0 : cam.height, 0 : cam.width].astype(float)
    K = cam.K
    yd = (v.ravel() - K[1, 2]) / K[1, 1]
    xd = (u.ravel() - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    d = np.zeros(8)
    d[: min(8, len(cam.D))] = np.asarray(cam.D, dtype=float)[:8]
    x, y = xd.copy(), yd.copy()
    if np.any(d):
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        for _ in range(30):
            r2 = x * x + y * y
            radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x, y = (xd - dx) / radial, (yd - dy) / radial
    rays_cam = np.stack([x, y, np.ones_like(x)], axis=1)
    rays = rays_cam @ cam.R  # optical → world: R^T applied to each row
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _texture(u: np.ndarray, v: np.ndarray, rng: np.random.Generator, terms: int = 6) -> np.ndarray:
    """Smooth procedural texture in [-1, 1] of surface coordinates (metres): random sinusoids."""
    out = np.zeros_like(u)
    for _ in range(terms):
        freq = rng.uniform(1.0, 9.0)
        angle = rng.uniform(0, math.pi)
        phase = rng.uniform(0, 2 * math.pi)
        out += np.sin(freq * (u * math.cos(angle) + v * math.sin(angle)) + phase)
    return out / terms


class Renderer:
    """Renders ground-truth frames into one image per camera of a (true) rig.

    Args:
        rig: the true rig (what the images are rendered with).
        textured_background: a textured room behind the objects, else plain grey.
        texture_seed: seed of the room's procedural texture (the same room for every camera).
        texture_contrast: relative amplitude of the room's texture.
    """

    def __init__(
        self,
        rig: Rig,
        *,
        textured_background: bool = True,
        texture_seed: int = 0,
        texture_contrast: float = 0.25,
    ) -> None:
        self.rig = rig
        self._rays = [pixel_rays(cam) for cam in rig.cameras]
        self._backgrounds = [
            self._background(cam, rays, textured_background, texture_seed, texture_contrast)
            for cam, rays in zip(rig.cameras, self._rays)
        ]

    def background(self, index: int) -> np.ndarray:
        """The static background of camera ``index``, float32 (H, W, 3) BGR in [0, 255]."""
        return self._backgrounds[index]

    def render(self, index: int, truth: GroundTruthFrame) -> tuple[np.ndarray, np.ndarray]:
        """Render camera ``index``.

        Returns:
            ``(image, labels)``: float32 (H, W, 3) BGR in [0, 255] before gain and noise, and the
            int32 (H, W) id of the part seen at each pixel (-1: background).
        """
        cam = self.rig.cameras[index]
        h, w = cam.height, cam.width
        rays = self._rays[index]
        origin = cam.center
        depth = np.full(h * w, np.inf)
        labels = np.full(h * w, -1, dtype=np.int32)
        shade = np.zeros((h * w, 3), dtype=np.float32)
        for part in truth.parts:
            box = self._pixel_box(cam, part.world_bounds())
            if box is None:
                continue
            u0, u1, v0, v1 = box
            cols = np.arange(u0, u1)
            pix = (np.arange(v0, v1)[:, None] * w + cols[None, :]).ravel()
            d_body = rays[pix] @ part.rotation
            o_body = np.broadcast_to((origin - part.position) @ part.rotation, d_body.shape)
            t, normals = part.shape.ray_cast(o_body, d_body)
            nearer = t < depth[pix]
            if not np.any(nearer):
                continue
            pix, t, normals = pix[nearer], t[nearer], normals[nearer]
            depth[pix] = t
            labels[pix] = part.id
            n_world = normals @ part.rotation.T
            # Lambertian under a fixed overhead light, plus a weaker headlight so surfaces
            # turned away from the main light stay distinguishable from the background.
            lambert = np.clip(n_world @ _LIGHT, 0.0, None)
            head = np.abs(np.einsum("ij,ij->i", n_world, rays[pix]))
            intensity = 0.2 + 0.5 * lambert + 0.3 * head
            shade[pix] = (intensity[:, None] * part_color(part.id)[None, :]).astype(np.float32)
        image = self._backgrounds[index].reshape(-1, 3).copy()
        fg = labels >= 0
        image[fg] = shade[fg]
        return image.reshape(h, w, 3), labels.reshape(h, w)

    @staticmethod
    def _pixel_box(
        cam: CameraModel, bounds: tuple[np.ndarray, np.ndarray]
    ) -> tuple[int, int, int, int] | None:
        """Pixel range ``(u0, u1, v0, v1)`` (exclusive ends) containing a world box's image."""
        lo, hi = bounds
        # A 3x3x3 lattice on the box rather than its 8 corners: with lens distortion straight
        # edges project to curves that may bulge outside the corners' bounding box.
        grid = np.stack(
            np.meshgrid(*[np.linspace(lo[i], hi[i], 3) for i in range(3)], indexing="ij"), axis=-1
        ).reshape(-1, 3)
        uv, z = cam.project(grid)
        if np.any(z <= 1e-3):
            return 0, cam.width, 0, cam.height
        pad = 2 + 0.02 * max(cam.width, cam.height) * bool(len(cam.D) and np.any(cam.D))
        u0 = max(0, math.floor(uv[:, 0].min() - pad))
        u1 = min(cam.width, math.ceil(uv[:, 0].max() + pad) + 1)
        v0 = max(0, math.floor(uv[:, 1].min() - pad))
        v1 = min(cam.height, math.ceil(uv[:, 1].max() + pad) + 1)
        if u0 >= u1 or v0 >= v1:
            return None
        return u0, u1, v0, v1

    @staticmethod
    def _background(
        cam: CameraModel, rays: np.ndarray, textured: bool, seed: int, contrast: float
    ) -> np.ndarray:
        h, w = cam.height, cam.width
        if not textured:
            return np.full((h, w, 3), _PLAIN_GREY, dtype=np.float32)
        origin = cam.center
        half = max(5.0, float(np.max(np.abs(origin[:2]))) + 1.0)
        # Nearest of: floor z = 0, ceiling, four walls |x| = half, |y| = half.
        best = np.full(len(rays), np.inf)
        surface = np.zeros(len(rays), dtype=np.int8)
        planes = [
            (2, 0.0, 0),
            (2, _ROOM_HEIGHT, 1),
            (0, half, 2),
            (0, -half, 3),
            (1, half, 4),
            (1, -half, 5),
        ]
        for axis, value, sid in planes:
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (value - origin[axis]) / rays[:, axis]
            t = np.where(np.isfinite(t) & (t > 0), t, np.inf)
            closer = t < best
            best[closer] = t[closer]
            surface[closer] = sid
        points = origin + best[:, None] * rays
        # Every camera sees the same room: textures depend on world coordinates only.
        rng = np.random.default_rng([seed, 0x7E57])
        colors = np.zeros((len(rays), 3))
        base = {
            0: (95, 110, 120),
            1: (200, 200, 200),
            2: (150, 120, 90),
            3: (90, 140, 120),
            4: (120, 100, 160),
            5: (140, 150, 100),
        }
        coords = {0: (0, 1), 1: (0, 1), 2: (1, 2), 3: (1, 2), 4: (0, 2), 5: (0, 2)}
        for sid in range(6):
            sel = surface == sid
            a, b = coords[sid]
            tex = _texture(points[sel, a], points[sel, b], rng)
            value = 1.0 + contrast * tex
            if sid == 0:
                checker = (np.floor(points[sel, 0] / 0.5) + np.floor(points[sel, 1] / 0.5)) % 2
                value = value * (0.8 + 0.3 * checker)
            colors[sel] = np.array(base[sid])[None, :] * value[:, None]
        return np.clip(colors, 0, 255).astype(np.float32).reshape(h, w, 3)


@dataclass(frozen=True)
class CapturedImage:
    """One camera's image of a frame.

    Attributes:
        camera: camera name.
        stamp_ns: capture stamp (nominal frame stamp plus this camera's jitter), nanoseconds.
        image: uint8 (H, W, 3) BGR.
    """

    camera: str
    stamp_ns: int
    image: np.ndarray


@dataclass(frozen=True)
class CaptureFrame:
    """One frame of a capture: the ground truth and the images (dropped ones left out)."""

    index: int
    stamp_ns: int
    ground_truth: GroundTruthFrame
    images: tuple[CapturedImage, ...]


def capture(
    scene: Scene,
    rig: Rig,
    *,
    frames: int,
    background_frames: int,
    fps: float,
    realism: Realism,
    rng: np.random.Generator,
) -> Iterator[CaptureFrame]:
    """Render a capture: ``background_frames`` frames of the empty room, then ``frames``
    frames with the scene's objects (animation time 0 at the first of them).

    Args:
        scene: the scene.
        rig: the true rig the images are rendered with.
        frames, background_frames: numbers of frames.
        fps: frame rate, frames per second.
        realism: realism options (``calib_*`` are not used here).
        rng: the source of every random draw (noise, drops, jitter, room texture).

    Yields:
        One :class:`CaptureFrame` per frame, in time order.
    """
    if fps <= 0 or not math.isfinite(fps):
        raise ValueError(f"fps must be positive, got {fps!r}")
    renderer = Renderer(
        rig,
        textured_background=realism.textured_background,
        texture_seed=int(rng.integers(2**31)),
        texture_contrast=realism.texture_contrast,
    )
    total = frames + background_frames
    period_ns = 1e9 / fps
    max_jitter_ns = period_ns / 4
    for index in range(total):
        stamp = frame_stamp_ns(index, fps)
        background_only = index < background_frames
        time_s = (index - background_frames) / fps
        truth = scene.ground_truth(time_s, stamp_ns=stamp, background_only=background_only)
        gain = 1.0 + realism.gain_drift * index / max(1, total - 1)
        images = []
        for ci, cam in enumerate(rig.cameras):
            jitter = 0
            if realism.jitter_ms > 0:
                jitter = round(
                    float(
                        np.clip(
                            rng.normal(0.0, realism.jitter_ms * 1e6), -max_jitter_ns, max_jitter_ns
                        )
                    )
                )
            dropped = realism.drop_rate > 0 and rng.random() < realism.drop_rate
            if dropped:
                continue
            seen = truth
            if jitter and not background_only:
                seen = scene.ground_truth(time_s + jitter * 1e-9, stamp_ns=stamp + jitter)
            pixels, _ = renderer.render(ci, seen)
            if gain != 1.0:
                pixels = pixels * np.float32(gain)
            if realism.noise_sigma > 0:
                noise = rng.standard_normal(pixels.shape, dtype=np.float32)
                pixels = pixels + noise * np.float32(realism.noise_sigma)
            image = np.clip(np.rint(pixels), 0, 255).astype(np.uint8)
            images.append(CapturedImage(cam.name, stamp + jitter, image))
        yield CaptureFrame(index, stamp, truth, tuple(images))
