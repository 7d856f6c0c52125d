"""``vgd play BAG``: publish a bag live — raw CDR, the recorded QoS and timing, optional /clock."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from vgd_ros.io.bag import BagReader
from vgd_ros.io.player import PlayOptions, PlayProgress

#: /clock rate when ``--clock`` is given without one (rosbag2's default).
DEFAULT_CLOCK_HZ = 40.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 folder to play")
    parser.add_argument(
        "--rate", type=float, default=1.0, help="speed factor (default 1; 2 plays twice as fast)"
    )
    parser.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    parser.add_argument(
        "--start",
        type=float,
        default=0.0,
        metavar="S",
        help="start S seconds into the bag (latched topics are still published)",
    )
    parser.add_argument(
        "--topics",
        nargs="+",
        default=None,
        metavar="TOPIC",
        help="play only these topics (default: all)",
    )
    parser.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=DEFAULT_CLOCK_HZ,
        default=0.0,
        metavar="HZ",
        help="publish the bag time on /clock "
        f"(rosgraph_msgs/Clock) at HZ (default {DEFAULT_CLOCK_HZ:g} Hz)",
    )
    wait = parser.add_argument_group(
        "waiting for subscribers",
        "Volatile messages published before a subscriber has matched are lost, so the player "
        "can wait: before the first message of each topic of --wait-topics, until that topic "
        "has N matched subscriptions or --wait-timeout seconds have passed (then it plays it "
        "anyway and says so). The wait is per topic because a graph may subscribe in stages "
        "(camera_ingest subscribes to the images once it has the rig calibration); the "
        "playback's timing resumes after each wait.",
    )  # fmt: skip
    wait.add_argument(
        "--wait-for",
        type=int,
        default=0,
        metavar="N",
        help="subscriptions to wait for on each wait topic (default 0: no wait)",
    )
    wait.add_argument(
        "--wait-topics",
        nargs="+",
        default=None,
        metavar="TOPIC",
        help="the topics --wait-for counts on (default: every played topic)",
    )
    wait.add_argument(
        "--wait-timeout",
        type=float,
        default=None,
        metavar="S",
        help="play anyway after S seconds of waiting (default: wait as long as it takes)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


class _ProgressBar:
    """One line on stderr: redrawn a few times a second on a terminal, every 10 % otherwise."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self._next_draw = 0.0
        self._tenth = -1

    def __call__(self, p: PlayProgress) -> None:
        # The bar follows bag time: the message count of a pass is not known after a --start.
        fraction = 1.0 if p.pass_done or p.duration_s <= 0 else min(1.0, p.bag_s / p.duration_s)
        if self.tty:
            now = time.monotonic()
            if now < self._next_draw and not p.pass_done:
                return
            self._next_draw = now + 0.2
        else:
            # 100 % is drawn once, by the pass's last report: messages that share the last
            # stamp come after the bag time has reached the end.
            tenth = 10 if p.pass_done else min(9, int(10 * fraction))
            drawn, self._tenth = self._tenth, -1 if p.pass_done else tenth
            if tenth == drawn:
                return
        width = 30
        filled = int(width * fraction)
        bar = "#" * filled + "-" * (width - filled)
        count = f"{p.published}" if p.total is None else f"{p.published}/{p.total}"
        loop = f", loop {p.loop + 1}" if p.loop else ""
        print(
            f"\rvgd play [{bar}] {p.bag_s:6.1f}/{p.duration_s:.1f} s, {count} messages{loop}",
            end="\n" if p.pass_done or not self.tty else "",
            file=sys.stderr,
            flush=True,
        )


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    options = PlayOptions(
        rate=args.rate,
        start_s=args.start,
        loop=args.loop,
        topics=tuple(args.topics) if args.topics else None,
        clock_hz=args.clock,
        wait_for=args.wait_for,
        wait_topics=tuple(args.wait_topics) if args.wait_topics else None,
        wait_timeout_s=args.wait_timeout,
    )
    BagReader(args.bag)  # a missing or incomplete bag fails here, before ROS starts

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from vgd_ros.io.player import BagPlayer

    # Our own handlers: SIGTERM ends the playback like Ctrl-C (exit 0), and rclpy's handlers
    # (which shut the context down under a running publisher) stay out of the way. SIGINT gets
    # one too: a background job (`vgd play ... &` in a script) inherits SIGINT ignored, and
    # Python then never raises KeyboardInterrupt.
    previous = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args.ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("vgd_play", start_parameter_services=False)
    try:
        with BagPlayer(args.bag, node, options) as player:
            for line in player.notes:
                print(f"vgd play: note: {line}", file=sys.stderr)
            summary = player.play(
                None if args.quiet else _ProgressBar(),
                note=lambda line: print(f"\nvgd play: {line}", file=sys.stderr, flush=True),
            )
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    ending = " (interrupted)" if summary.interrupted else ""
    if summary.interrupted and not args.quiet:
        print(file=sys.stderr)
    print(
        f"played {args.bag}: {summary.messages} messages, {summary.passes} full pass(es) in "
        f"{summary.wall_s:.1f} s, at most {1000 * summary.max_late_s:.0f} ms behind schedule"
        f"{ending}"
    )
    return 0
