"""``vgd record OUT --topics ...``: record live topics into a rosbag2 MCAP bag (raw, with QoS)."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from vgd_ros.errors import ConfigError
from vgd_ros.io.bag import COMPRESSIONS, BagWriter
from vgd_ros.io.recorder import DEFAULT_QUEUE_DEPTH, RecordedTopic


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="bag folder to create")
    parser.add_argument(
        "--topics",
        nargs="+",
        required=True,
        metavar="TOPIC",
        help="topics to record; each is subscribed once it has a publisher",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C or SIGTERM)",
    )
    parser.add_argument(
        "--queue",
        type=int,
        default=DEFAULT_QUEUE_DEPTH,
        metavar="N",
        help=f"queue depth of each subscription (default {DEFAULT_QUEUE_DEPTH})",
    )
    parser.add_argument(
        "--compression", choices=list(COMPRESSIONS), default="none",
        help="of the bag's chunks (default none: camera images, noisy, shrink only 1.2x with "
        "zstd for ~3 ms per MB; zstd pays off for grids and voxel clouds)",
    )  # fmt: skip
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


class _Status:
    """The progress line on stderr (a terminal only) and one line per topic as it starts."""

    def __init__(self, recorded: dict[str, RecordedTopic], wanted: int, quiet: bool) -> None:
        self.recorded = recorded
        self.wanted = wanted
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.start = time.monotonic()
        self._next_draw = 0.0

    def added(self, topic: RecordedTopic) -> None:
        if not self.quiet:
            print(f"\rvgd record: recording {topic.name} ({topic.msgtype}, {topic.qos})",
                  file=sys.stderr, flush=True)  # fmt: skip

    def tick(self) -> None:
        now = time.monotonic()
        if self.quiet or not self.tty or now < self._next_draw:
            return
        self._next_draw = now + 0.5
        messages = sum(t.messages for t in self.recorded.values())
        mib = sum(t.bytes for t in self.recorded.values()) / 2**20
        print(
            f"\rvgd record: {len(self.recorded)}/{self.wanted} topics, {messages} messages, "
            f"{mib:.1f} MiB, {now - self.start:.1f} s ",
            end="",
            file=sys.stderr,
            flush=True,
        )


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration must be > 0 seconds, got {args.duration!r}")
    if args.queue < 1:  # checked before the output bag is created (or an old one removed)
        raise ConfigError(f"--queue must be >= 1, got {args.queue!r}")
    from rclpy.validate_topic_name import InvalidTopicNameException, validate_topic_name

    for topic in args.topics:
        try:
            validate_topic_name(topic)
        except InvalidTopicNameException as err:
            reason = str(err).splitlines()[0].split(": ", 1)[-1]
            raise ConfigError(f"--topics: {topic!r} is not a topic name ({reason})") from None
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from vgd_ros.io.recorder import TopicRecorder

    stop_requested = []

    def request_stop(signum: int, frame: object) -> None:
        stop_requested.append(signum)

    deadline = None if args.duration is None else time.monotonic() + args.duration
    # Ctrl-C and SIGTERM only raise a flag: the loop then finishes the message in hand and the
    # bag is closed properly (index and metadata.yaml written), never cut mid-write.
    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with BagWriter(args.out, overwrite=args.overwrite, compression=args.compression) as writer:
            rclpy.init(args=args.ros_args, signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node("vgd_record", start_parameter_services=False)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            try:
                recorder = TopicRecorder(
                    node,
                    writer,
                    args.topics,
                    queue_depth=args.queue,
                    note=lambda line: print(f"\nvgd record: note: {line}", file=sys.stderr),
                )
                status = _Status(recorder.recorded, len(recorder.wanted), args.quiet)
                recorder.spin(
                    executor,
                    lambda: (
                        bool(stop_requested)
                        or (deadline is not None and time.monotonic() >= deadline)
                    ),
                    on_added=status.added,
                    on_tick=status.tick,
                )
            finally:
                executor.shutdown()
                node.destroy_node()
                rclpy.try_shutdown()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if status.tty and not args.quiet:
        print(file=sys.stderr)
    for name in recorder.missing:
        print(f"vgd record: warning: {name} had no publisher; not in the bag", file=sys.stderr)
    total = sum(t.messages for t in recorder.recorded.values())
    print(f"wrote {args.out}: {total} messages on {len(recorder.recorded)} topic(s)")
    width = max((len(n) for n in recorder.recorded), default=0)
    for topic in recorder.recorded.values():
        print(f"  {topic.name:<{width}}  {topic.msgtype}  {topic.messages}")
    return 0
