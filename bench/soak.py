"""Soak of the live graph: a bag replayed in a loop, with drops, jitter and bad messages.

Run: ``python bench/soak.py [--minutes 30] [--bag BAG] [--fps 10] [--drop 0.2] [--jitter-ms 3]
[--report-s 30]``.

Every node of the graph runs in this process on one executor thread (as ``vgd graph`` runs
them), on a ROS domain of its own. A player node replays the bag's images pass after pass,
restamped so that time keeps growing, at ``--fps`` instants a second; each image is dropped with
probability ``--drop`` and its stamp moved by up to ``--jitter-ms`` (seeded). Once a second a
bad message goes out, in turn: an image of the wrong size, one of an unknown encoding, a
calibration with a camera named ``"cam 01"``, a grid of resolution 1e-300 m. (A bad frame for
the model is left out: any stamp it carries takes a place in the model's stamp order and makes
a real frame in flight stale; the fuzz tests cover that node.) Every ``--report-s`` seconds
and at the end it prints one JSON line: the RSS of this process, instants published (all
cameras / fewer / at least camera_ingest's ``ingest.min_cameras``), silhouette sets and models
out, every node's problem counters and resets, and every node's /diagnostics totals (images in
and lost per camera, dropped and left out per camera, partial sets). The last line, written
once the graph has had ``idle_flush_s`` to emit its last set, adds the RSS growth from the first
report to the last and the instants with enough cameras that gave no set. Without ``--bag`` it
synthesizes a small scene (``balls``, 4 cameras, 160x120, 30 frames).

Targets (issue 19): RSS grows under 5 % over 30 minutes; no set lost that had at least
``min_cameras`` cameras.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def load(bag_path: Path):
    """The bag's calibration and its images grouped by instant, in stamp order."""
    from vgd_ros.conversions.camera import time_to_ns
    from vgd_ros.io.bag import BagReader

    with BagReader(bag_path) as bag:
        calibration = next(msg for _, msg in bag.read(["rig_calibration"]))
        topics = [f"{name}/image_raw" for name in calibration.camera_names]
        instants: dict[int, list] = {}
        for message, image in bag.read(topics):
            instants.setdefault(time_to_ns(image.header.stamp), []).append((message.topic, image))
    return calibration, [instants[s] for s in sorted(instants)], sorted(instants)


def bad_messages(calibration, sample_image):
    """One bad message of each kind, as (topic, message)."""
    import copy

    from vgd_msgs.msg import OccupancyGrid3D

    from vgd_ros.conversions.camera import array_to_image

    camera = calibration.camera_names[0]
    small = array_to_image(np.zeros((4, 4), np.uint8), encoding="mono8", stamp_ns=0, frame_id="")
    odd = copy.deepcopy(sample_image)
    odd.encoding = "yuv422_yuy2"
    renamed = copy.deepcopy(calibration)
    renamed.camera_names[0] = "cam 01"
    grid = OccupancyGrid3D(resolution=1e-300, size_x=1, size_y=1, size_z=1, threshold=0.5)
    grid.probability = [1.0]
    return [
        (f"{camera}/image_raw", small),
        (f"{camera}/image_raw", odd),
        ("rig_calibration", renamed),
        ("occupancy", grid),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--bag", type=Path, default=None)
    parser.add_argument("--fps", type=float, default=10.0)
    parser.add_argument("--drop", type=float, default=0.2)
    parser.add_argument("--jitter-ms", type=float, default=3.0)
    parser.add_argument("--report-s", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from vgd_msgs.msg import (
        LooseLimbedModel,
        MultiViewSilhouettes,
        OccupancyGrid3D,
        RigCalibration,
    )

    from vgd_ros.conversions.camera import ns_to_time, rig_from_msg
    from vgd_ros.graph import create_nodes
    from vgd_ros.io.synth_bag import write_scene_bag
    from vgd_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS, SpinThread

    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag
        if bag is None:
            bag = write_scene_bag(
                "balls", Path(tmp) / "balls", cameras=4, frames=30, size=(160, 120)
            )
        calibration, instants, stamps = load(bag)
    period_ns = round(1e9 / args.fps)
    half_gap_ns = int(np.min(np.diff(stamps))) // 2
    span_ns = stamps[-1] - stamps[0] + period_ns
    rng = np.random.default_rng(args.seed)

    context = Context()
    # Above the test suite's domains (1-100): a test's calibration once reached a soak.
    rclpy.init(context=context, domain_id=150 + os.getpid() % 50)
    nodes = create_nodes(context)
    player = rclpy.create_node("soak_player", context=context)
    faults = rclpy.create_node("soak_faults", context=context)
    types = {"rig_calibration": RigCalibration, "occupancy": OccupancyGrid3D}
    cameras = list(calibration.camera_names)
    image_pubs = {f"{c}/image_raw": player.create_publisher(Image, f"{c}/image_raw", SENSOR_QOS)
                  for c in cameras}  # fmt: skip
    calibration_pub = player.create_publisher(RigCalibration, "rig_calibration", LATCHED_QOS)
    fault_pubs = {
        topic: faults.create_publisher(cls, topic, LATCHED_QOS if cls is RigCalibration
                                       else RELIABLE_QOS)
        for topic, cls in types.items()
    }  # fmt: skip
    fault_pubs.update({t: faults.create_publisher(Image, t, SENSOR_QOS) for t in image_pubs})
    outputs = Counter()
    player.create_subscription(
        MultiViewSilhouettes, "silhouettes", lambda m: outputs.update(["sets"]), RELIABLE_QOS
    )
    # Every model counted: a latched profile's one-deep queue lets a busy executor overwrite one
    # before it is read (10 % of them under load), which is no loss of the graph's.
    every_model = QoSProfile(
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    player.create_subscription(
        LooseLimbedModel, "loose_limbed_model", lambda m: outputs.update(["models"]), every_model
    )
    spinner = SpinThread(SingleThreadedExecutor(context=context), (*nodes, player, faults))
    spinner.start()
    calibration_pub.publish(calibration)
    ingest = next(n for n in nodes if n.get_name() == "camera_ingest")
    # Images sent before camera_ingest subscribes (it does once the calibration is in) are lost
    # unseen, and would count as instants without a set.
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(
        pub.get_subscription_count() for pub in image_pubs.values()
    ):
        time.sleep(0.05)
    min_cameras = ingest.settings.ingest.min_cameras_of(len(calibration.camera_names))
    _, _, learning_until = rig_from_msg(calibration)  # earlier images teach the background
    bad = bad_messages(calibration, instants[0][0][1])
    sent = Counter()
    first_rss = None
    start = time.monotonic()
    end = start + 60 * args.minutes
    next_report = start + args.report_s
    next_fault = start + 1.0
    tick = start
    try:
        while time.monotonic() < end and spinner.is_alive():
            for i, instant in enumerate(instants):
                now = time.monotonic()
                if now >= end:
                    break
                pass_index = sent["instants"] // len(instants)
                base = pass_index * span_ns
                kept = 0
                for topic, image in instant:
                    if rng.random() < args.drop:
                        continue
                    jitter = round(rng.uniform(-1, 1) * args.jitter_ms * 1e6)
                    stamp = stamps[i] + base + jitter
                    image.header.stamp = ns_to_time(stamp)
                    image_pubs[topic].publish(image)
                    kept += 1
                sent["instants"] += 1
                sent["complete" if kept == len(instant) else "partial"] += 1
                sent["enough"] += kept >= min_cameras and stamps[i] + base >= learning_until
                if now >= next_fault:
                    # Stamped between this instant and the next (after its jitter), so that
                    # it is refused for its content, not its stamp, and delays no real image.
                    topic, msg = bad[sent["faults"] % len(bad)]
                    msg.header.stamp = ns_to_time(stamps[i] + base + half_gap_ns)
                    fault_pubs[topic].publish(msg)
                    sent["faults"] += 1
                    next_fault += 1.0
                if now >= next_report:
                    line = report(nodes, sent, outputs, start)
                    first_rss = line["rss_mib"] if first_rss is None else first_rss
                    print(json.dumps(line), flush=True)
                    next_report += args.report_s
                tick += period_ns / 1e9
                time.sleep(max(0.0, tick - time.monotonic()))
    finally:
        # The newest set waits for the idle flush; then every set sent has come out.
        time.sleep(ingest.settings.idle_flush_s + 1.0)
        line = report(nodes, sent, outputs, start)
        if first_rss:
            line["rss_growth_percent"] = round(100 * (line["rss_mib"] / first_rss - 1), 2)
        line["instants_with_min_cameras_without_a_set"] = sent["enough"] - outputs["sets"]
        line["graph_alive"] = spinner.is_alive()
        print(json.dumps(line), flush=True)
        spinner.stop()
        for node in (*nodes, player, faults):
            node.destroy_node()
        context.try_shutdown()
    return 0


def report(nodes, sent: Counter, outputs: Counter, start: float) -> dict:
    return {
        "elapsed_s": round(time.monotonic() - start, 1),
        "rss_mib": round(rss_mib(), 1),
        "instants_sent": sent["instants"],
        "instants_all_cameras": sent["complete"],
        "instants_missing_a_camera": sent["partial"],
        "instants_with_min_cameras": sent["enough"],
        "bad_messages_sent": sent["faults"],
        "sets_out": outputs["sets"],
        "models_out": outputs["models"],
        "problems": {n.get_name(): dict(n.problems.counts) for n in nodes},
        "resets": {n.get_name(): getattr(n, "resets", 0) for n in nodes},
        "counters": {
            n.get_name(): {k: v for k, v in n.diagnostics.totals().items() if "Hz" not in k}
            for n in nodes
        },
    }


if __name__ == "__main__":
    sys.exit(main())
