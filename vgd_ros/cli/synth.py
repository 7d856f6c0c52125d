"""``vgd synth SCENE --out BAG``: render a synthetic multi-camera capture with ground truth."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vgd_ros.core.synthetic.scenes import SCENES
from vgd_ros.errors import ConfigError


def text_progress(label: str, *, stream=None, width: int = 30) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` that draws a one-line text bar on ``stream`` (stderr)."""
    out = sys.stderr if stream is None else stream

    def progress(done: int, total: int) -> None:
        filled = width * done // max(total, 1)
        end = "\n" if done >= total else ""
        out.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}{end}")
        out.flush()

    return progress


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", choices=SCENES, help="scene to render")
    parser.add_argument("--out", type=Path, required=True, help="bag folder to write")
    parser.add_argument(
        "--cameras", type=int, default=None, help="number of cameras (default: 8, 16 for dog_man)"
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames with the objects in view (default: the scene's, >= 30)",
    )
    parser.add_argument(
        "--background-frames",
        type=int,
        default=None,
        help="empty-room frames before the objects enter (default 5; --hard: 1)",
    )
    parser.add_argument(
        "--fps", type=float, default=None, help="frame rate (default 30; --hard: 10)"
    )
    parser.add_argument(
        "--size",
        type=_size,
        default=None,
        help="image size WxH in pixels (default 640x480; --hard: 320x240)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    realism = parser.add_argument_group("realism")
    realism.add_argument(
        "--hard",
        action="store_true",
        help="hard-capture conditions, for any scene: the room's texture at contrast 0.6, "
        "sensor noise sigma 5, one background frame, 320x240, 10 frames/s; a flag given "
        "explicitly (--size, --fps, --background-frames, --noise, --texture-contrast, "
        "--plain-background) wins over the preset",
    )
    realism.add_argument(
        "--noise",
        type=float,
        default=None,
        help="Gaussian pixel noise sigma, grey levels (default 2; --hard: 5)",
    )
    realism.add_argument(
        "--plain-background",
        action="store_true",
        help="plain grey background instead of the textured room",
    )
    realism.add_argument(
        "--texture-contrast",
        type=float,
        default=None,
        metavar="C",
        help="relative brightness amplitude of the room's texture, in [0, 1) "
        "(default 0.25; --hard: 0.6)",
    )
    realism.add_argument(
        "--gain-drift",
        type=float,
        default=0.03,
        help="relative brightness change over the capture (default 0.03)",
    )
    realism.add_argument(
        "--distortion",
        type=float,
        default=0.0,
        metavar="K1",
        help="plumb_bob radial distortion k1 of every lens (default 0)",
    )
    realism.add_argument(
        "--calib-rot-error",
        type=float,
        default=0.0,
        metavar="DEG",
        help="sigma of the published orientation error, degrees (default 0)",
    )
    realism.add_argument(
        "--calib-trans-error",
        type=float,
        default=0.0,
        metavar="M",
        help="sigma of the published position error, metres (default 0)",
    )
    realism.add_argument(
        "--drop-rate",
        type=float,
        default=0.0,
        help="probability that a camera drops a frame (default 0)",
    )
    realism.add_argument(
        "--jitter-ms",
        type=float,
        default=0.0,
        help="sigma of per-camera stamp jitter, milliseconds (default 0)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.cameras is not None and args.cameras < 1:
        raise ConfigError(f"--cameras must be >= 1, got {args.cameras!r}")
    progress = None if args.quiet else text_progress(f"synth {args.scene}")
    try:
        path = _write(args, progress)
    except ConfigError as err:
        # The bag writer names its keyword arguments; the user gave flags.
        text = str(err)
        for name, flag in _FLAGS.items():
            if text.startswith(f"{name} "):
                raise ConfigError(flag + text[len(name) :]) from None
        raise
    print(f"wrote {path}")
    return 0


# write_scene_bag's keyword → the flag that sets it.
_FLAGS = {
    "seed": "--seed",
    "fps": "--fps",
    "frames": "--frames",
    "background_frames": "--background-frames",
    "noise_sigma": "--noise",
    "texture_contrast": "--texture-contrast",
    "gain_drift": "--gain-drift",
    "distortion_k1": "--distortion",
    "calib_rotation_deg": "--calib-rot-error",
    "calib_translation_m": "--calib-trans-error",
    "drop_rate": "--drop-rate",
    "jitter_ms": "--jitter-ms",
}


def capture_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords of ``write_scene_bag`` that ``--hard`` presets: the preset's (with
    ``--hard``), each replaced by its flag where the user gave one; left out, the writer's
    defaults apply."""
    from vgd_ros.io.synth_bag import HARD_CAPTURE

    given = {
        "size": args.size,
        "fps": args.fps,
        "background_frames": args.background_frames,
        "noise_sigma": args.noise,
        "texture_contrast": args.texture_contrast,
        "textured_background": False if args.plain_background else None,
    }
    preset = HARD_CAPTURE if args.hard else {}
    return {**preset, **{key: value for key, value in given.items() if value is not None}}


def _write(args: argparse.Namespace, progress) -> Path:
    from vgd_ros.io.synth_bag import write_scene_bag

    return write_scene_bag(
        args.scene,
        args.out,
        cameras=args.cameras,
        frames=args.frames,
        seed=args.seed,
        overwrite=args.overwrite,
        progress=progress,
        **capture_options(args),
        gain_drift=args.gain_drift,
        distortion_k1=args.distortion,
        calib_rotation_deg=args.calib_rot_error,
        calib_translation_m=args.calib_trans_error,
        drop_rate=args.drop_rate,
        jitter_ms=args.jitter_ms,
    )
