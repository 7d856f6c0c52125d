"""``vgd info BAG``: what a bag holds, like ``ros2 bag info``, plus its rig calibration."""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

import yaml

from vgd_ros.io.qos import describe_qos

_KIND = {0: "frames", 1: "silhouettes"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 folder")
    parser.add_argument(
        "--repair", action="store_true",
        help="rebuild a damaged bag in place first (a killed writer's, a truncated or corrupted "
        "copy): every readable message kept, summary and metadata.yaml rebuilt",
    )  # fmt: skip


def _stamp(ns: int) -> str:
    when = datetime.fromtimestamp(ns // 1_000_000_000, tz=UTC)
    return (
        f"{when:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC "
        f"({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})"
    )


def _qos(profiles: tuple) -> str:
    if not profiles:
        return "none recorded"
    return describe_qos(profiles[0])


def _size(path: Path) -> str:
    total = float(sum(f.stat().st_size for f in path.rglob("*") if f.is_file()))
    for unit in ("B", "KiB", "MiB", "GiB"):
        if total < 1024 or unit == "GiB":
            return f"{total:.1f} {unit}"
        total /= 1024
    return ""


def run(args: argparse.Namespace) -> int:
    from vgd_ros.conversions.camera import rig_from_msg
    from vgd_ros.io.bag import BagReader, repair_bag

    if args.repair:
        for line in repair_bag(args.bag) or [f"bag {str(args.bag)!r}: sound, nothing repaired"]:
            print(f"repaired: {line}")
    with BagReader(args.bag) as bag:
        # BagReader checked metadata.yaml (or found none: then the bag is read rebuilt).
        metadata = args.bag / "metadata.yaml"
        meta = yaml.safe_load(metadata.read_text()) if metadata.is_file() else {}
        info = meta.get("rosbag2_bagfile_information", {})
        files = [p.name for p in sorted(args.bag.glob("*.mcap"))]
        topics = bag.topics()
        total = sum(t.count for t in topics.values())
        # rosbags' end time is exclusive (last log time + 1 ns); show the last message's.
        start, end = bag.start_ns, max(bag.start_ns, bag.end_ns - 1)
        lines = [
            f"Path:              {args.bag}",
            f"Files:             {', '.join(info.get('relative_file_paths') or files)}",
            f"Bag size:          {_size(args.bag)}",
            f"Storage id:        {info.get('storage_identifier', '?')}",
            f"Duration:          {(end - start) / 1e9:.9f}s",
            f"Start:             {_stamp(start)}",
            f"End:               {_stamp(end)}",
            f"Messages:          {total}",
            f"Topics:            {len(topics)}",
        ]
        lines += [f"Damaged:           {line} (vgd info --repair)" for line in bag.damage]
        width = max((len(n) for n in topics), default=0)
        type_width = max((len(t.msgtype) for t in topics.values()), default=0)
        for name, t in topics.items():
            lines.append(
                f"  {name:<{width}}  {t.msgtype:<{type_width}}  {t.count:>6}  QoS: {_qos(t.qos)}"
            )
        if "rig_calibration" in topics:
            first = next(iter(bag.read(["rig_calibration"])), None)
            if first is not None:
                rig, kind, until = rig_from_msg(first[1])
                lines.append(
                    f"Rig calibration:   {len(rig.cameras)} cameras in "
                    f"{rig.frame_id!r}, image_kind {_KIND.get(kind, kind)}"
                )
                lines.append(
                    "Background until:  "
                    + (_stamp(until) if until else "none (no background-only frames)")
                )
                for cam in rig.cameras:
                    c = cam.center
                    lines.append(
                        f"  {cam.name}  {cam.width}x{cam.height}  "
                        f"f=({cam.K[0, 0]:.1f}, {cam.K[1, 1]:.1f})  "
                        f"{cam.distortion_model if any(cam.D) else 'no distortion'}  "
                        f"at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m"
                    )
    print("\n".join(lines))
    return 0
