"""``vgd top``: the graph's ``/diagnostics`` live, one line per node, redrawn every second."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--once", action="store_true",
        help="print the table once, when the nodes have reported, and exit (for scripts)",
    )  # fmt: skip
    parser.add_argument(
        "--timeout", type=float, default=5.0, metavar="S",
        help="with --once: give up after S seconds without any status (default 5)",
    )  # fmt: skip


def status_line(name: str, level: int, message: str, values: dict[str, str]) -> str:
    """One node's status as a line of the table."""
    sums = {
        "in": _sum(values, "in", rates=True),
        "out": _sum(values, "out", rates=True),
        "lost": _sum(values, "lost", rates=False),
        "dropped": _sum(values, "dropped", rates=False),
    }
    stages = ", ".join(f"{k[3:]} {float(v):.1f}" for k, v in values.items() if k.startswith("ms "))
    busy = float(values.get("busy", 0.0))
    line = (
        f"{name:<28} {_LEVELS.get(level, '?'):<5} in {sums['in']:7.1f} Hz  "
        f"out {sums['out']:6.1f} Hz  lost {sums['lost']:5.0f}  dropped {sums['dropped']:5.0f}  "
        f"partial {values.get('partial sets', '-'):>4}  busy {busy:4.0%}  ms: {stages or '-'}"
    )
    return line if level == 0 else f"{line}\n{'':<28} {message}"


def _sum(values: dict[str, str], prefix: str, *, rates: bool) -> float:
    """The sum over a status's inputs or outputs of a rate (``<prefix> <name> Hz``) or a total
    (``<prefix> <name>``); see vgd_ros.nodes.diagnostics for the keys."""
    return sum(
        float(value)
        for key, value in values.items()
        if key.startswith(f"{prefix} ") and key.endswith(" Hz") == rates
    )


def _level(level: bytes | int) -> int:
    """A DiagnosticStatus level (a byte field, which rclpy gives as bytes) as a number."""
    return level[0] if isinstance(level, bytes) else int(level)


def run(args: argparse.Namespace) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from vgd_ros.nodes.diagnostics import DIAGNOSTICS_TOPIC

    stop = threading.Event()
    previous = {
        s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)
    }
    latest: dict[str, tuple[int, str, dict[str, str]]] = {}
    first_seen: list[float] = []

    def keep(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            latest[status.name] = (_level(status.level), status.message, values)
        if not first_seen:
            first_seen.append(time.monotonic())

    rclpy.init(args=args.ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("vgd_top", start_parameter_services=False)
    node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, keep, 50)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    tty = sys.stdout.isatty()
    started = time.monotonic()
    next_draw = started + 1.0
    code = 0
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if args.once:
                # One period after the first status every node has published once.
                if first_seen and now - first_seen[0] >= 1.2:
                    print(_table(latest))
                    break
                if not first_seen and now - started > args.timeout:
                    print(
                        f"vgd top: no status on {DIAGNOSTICS_TOPIC} in {args.timeout:g} s (is a "
                        "graph running, on this ROS_DOMAIN_ID?)",
                        file=sys.stderr,
                    )
                    code = 1
                    break
            elif now >= next_draw:
                next_draw = now + 1.0
                # A terminal gets the table redrawn in place; a pipe one table per second.
                print(("\x1b[H\x1b[2J" if tty else "\n") + _table(latest), flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return code


def _table(latest: dict[str, tuple[int, str, dict[str, str]]]) -> str:
    if not latest:
        return "waiting for /diagnostics ..."
    header = f"{'node':<28} {'level':<5} counters over the last second; totals since the start"
    return "\n".join([header, *(status_line(n, *latest[n]) for n in sorted(latest))])
