"""``vgd eval RUN_OR_BAG``: decomposition and model quality against the ground truth."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.errors import ConfigError
from vgd_ros.evaluation import DEFAULT_MIN_ARTICULATION_DEG, evaluate

_COLUMNS = (
    ("stamp_ns", "stamp", "{:d}"),
    ("n_ellipsoids", "ellipsoids", "{:d}"),
    ("n_joints", "joints", "{:d}"),
    ("coverage", "coverage", "{:.3f}"),
    ("max_empty_ratio", "max empty", "{:.3f}"),
    ("ari", "ARI", "{:.3f}"),
    ("count_ratio", "count/parts", "{:.2f}"),
    ("bridging", "bridging", "{:d}"),
    ("kmeans", "ARI k-means", "{:.3f}"),
    ("gmm", "ARI GMM", "{:.3f}"),
    ("ms", "ms", "{:.1f}"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="output of `vgd run`, or an input bag")
    parser.add_argument(
        "--config",
        type=Path,
        default=DEFAULT_CONFIG,
        help="params file of the run (eval re-runs the decomposition and the model with it; "
        "default: config/vgd.yaml)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--ellipsoids",
        type=Path,
        metavar="FILE",
        help="write the per-ellipsoid report (JSON: per frame, each ellipsoid's voxels and the "
        "true parts it holds, with their shares, and the unjoined parts it bridges)",
    )
    parser.add_argument(
        "--every", type=int, default=1, help="evaluate every N-th frame (default 1)"
    )
    parser.add_argument(
        "--no-baselines", action="store_true", help="skip the k-means and GMM baselines"
    )
    parser.add_argument(
        "--articulation-deg",
        type=float,
        default=DEFAULT_MIN_ARTICULATION_DEG,
        help="a true joint that moves less than this over the sequence is scored as rigid in "
        "the articulated tree (tree_edit_distance_articulated; default "
        f"{DEFAULT_MIN_ARTICULATION_DEG:g} degrees)",
    )


def _cell(row: dict, key: str) -> object:
    if key == "ari":
        return (row.get("segmentation") or {}).get("ari")
    if key in ("kmeans", "gmm"):
        return (row.get(key) or {}).get("ari")
    return row.get(key)


# The summary row under the table: column key → (summary value, its format); "max empty" is
# the largest of the frames, every other cell their mean.
def _summary_cells(summary: dict) -> list[str]:
    baselines = summary.get("baselines") or {}
    values = {
        "stamp_ns": ("mean", "{}"),
        "n_ellipsoids": (summary.get("ellipsoids"), "{:.1f}"),
        "coverage": (summary.get("coverage"), "{:.3f}"),
        "max_empty_ratio": (summary.get("max_empty_ratio"), "{:.3f}"),
        "ari": (summary.get("ari"), "{:.3f}"),
        "count_ratio": (summary.get("count_ratio"), "{:.2f}"),
        "bridging": (summary.get("bridging_per_frame"), "{:.2f}"),
        "kmeans": ((baselines.get("kmeans") or {}).get("ari"), "{:.3f}"),
        "gmm": ((baselines.get("gmm") or {}).get("ari"), "{:.3f}"),
        "ms": (summary.get("ms_per_frame"), "{:.1f}"),
    }
    cells = []
    for key, _, _ in _COLUMNS:
        value, fmt = values.get(key, (None, ""))
        cells.append("-" if value is None else fmt.format(value))
    return cells


def write_ellipsoid_report(path: Path, frames: list[dict]) -> None:
    """Write the per-ellipsoid report of :class:`~vgd_ros.evaluation.Evaluation` to ``path``."""
    try:
        path.write_text(json.dumps({"frames": frames}) + "\n")
    except OSError as err:
        raise ConfigError(f"--ellipsoids: cannot write {str(path)!r}: {err.strerror}") from None


def run(args: argparse.Namespace) -> int:
    if args.every < 1:
        raise ConfigError(f"--every must be >= 1, got {args.every}")
    if not (math.isfinite(args.articulation_deg) and args.articulation_deg >= 0):
        raise ConfigError(
            f"--articulation-deg must be finite and >= 0, got {args.articulation_deg}"
        )
    if args.ellipsoids is not None and not args.ellipsoids.parent.is_dir():
        # Said before the evaluation, which may take minutes, not after it.
        raise ConfigError(
            f"--ellipsoids: no folder {str(args.ellipsoids.parent)!r} to write the report in"
        )
    result = evaluate(
        args.path,
        load_config(args.config),
        baselines=not args.no_baselines,
        every=args.every,
        min_articulation_deg=args.articulation_deg,
    )
    if not result.summary.get("reproduced", True):
        # Metrics of other settings than the run's would be read as the run's.
        print(
            f"vgd eval: warning: {str(args.config)!r} does not reproduce the run's ellipsoids; "
            "pass the config the run used (--config)",
            file=sys.stderr,
        )
    if result.rows and all(row.get("segmentation") is None for row in result.rows):
        print(
            f"vgd eval: warning: {str(args.path)!r} has no ground truth for its frames: only the "
            "metrics that need none (coverage, empty ratios, timing)",
            file=sys.stderr,
        )
    if result.rows and not any(row.get("n_ellipsoids") for row in result.rows):
        # Coverage and the union's IoU of an empty grid are 1 by definition: say why.
        print(
            "vgd eval: warning: no frame has an ellipsoid (empty grids): the run found nothing",
            file=sys.stderr,
        )
    if args.ellipsoids is not None:
        write_ellipsoid_report(args.ellipsoids, result.ellipsoid_reports)
    if args.json:
        print(json.dumps(result.summary, indent=2))
        return 0
    header = "  ".join(f"{title:>11}" for _, title, _ in _COLUMNS)
    print(header)
    for row in result.rows:
        cells = []
        for key, _, fmt in _COLUMNS:
            value = _cell(row, key)
            cells.append(f"{'-' if value is None else fmt.format(value):>11}")
        print("  ".join(cells))
    print("  ".join(f"{cell:>11}" for cell in _summary_cells(result.summary)))
    print()
    print(json.dumps(result.summary, indent=2))
    return 0
