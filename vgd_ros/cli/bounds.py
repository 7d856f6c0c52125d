"""``vgd bounds BAG --voxel 0.03``: the grid bounds of a bag's subject, as a params file."""

from __future__ import annotations

import argparse
from pathlib import Path

from vgd_ros.config import load_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="input bag (rig calibration and images)")
    parser.add_argument(
        "--voxel", type=float, default=0.03125, help="voxel edge of the run, metres (0.03125)"
    )
    parser.add_argument(
        "--margin", type=float, default=0.1, help="added to each side of the hull, metres (0.1)"
    )
    parser.add_argument(
        "--config", type=Path, default=None,
        help="params file whose other settings the output keeps (default: only the grid)",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=Path, default=None, help="params file to write (default: BAG-bounds.yaml)"
    )
    parser.add_argument(
        "--max-instants", type=int, default=30, help="instants carved at most (spread evenly)"
    )


def run(args: argparse.Namespace) -> int:
    from vgd_ros.io.bounds import find_bounds, write_bounds_params

    bag = Path(args.bag)
    out = args.out or bag.with_name(f"{bag.name}-bounds.yaml")
    bounds = find_bounds(
        bag,
        load_config(args.config),
        voxel=args.voxel,
        margin=args.margin,
        max_instants=max(1, args.max_instants),
    )
    source = f"vgd bounds {bag} --voxel {args.voxel:g}"
    write_bounds_params(out, bounds, base=args.config, source=source)
    lo, hi = (", ".join(f"{v:.3f}" for v in c) for c in (bounds.grid_min, bounds.grid_max))
    print(f"grid_min [{lo}] grid_max [{hi}] resolution {args.voxel:g}: wrote {out}")
    print(f"next: vgd run {bag} --config {out} --out RUN")
    return 0
