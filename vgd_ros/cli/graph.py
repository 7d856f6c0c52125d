"""``vgd graph``: start the node graph, in one process or one process per node."""

from __future__ import annotations

import argparse
import signal
import subprocess
import threading
from pathlib import Path

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.graph import NODE_CLASSES, create_nodes, spawn_node_processes

#: How long a node process may take to stop before it is killed.
SHUTDOWN_TIMEOUT_S = 10.0

HELP = "start the node graph (all nodes in one process, or each in its own)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="params file")
    parser.add_argument(
        "--nodes", nargs="+", choices=list(NODE_CLASSES), default=list(NODE_CLASSES),
        help="nodes to start (default: all)",
    )  # fmt: skip
    parser.add_argument("--processes", action="store_true", help="one process per node")


def run(args: argparse.Namespace) -> int:
    load_config(args.config)  # a bad file fails here with one line, before any node starts
    stop = threading.Event()
    # Ctrl-C and SIGTERM (a service manager, `kill`) end the graph the same way: the main
    # thread only waits for the signal, then stops the nodes in order.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    if args.processes:
        return _run_processes(args, stop)
    return _run_in_process(args, stop)


def _run_processes(args: argparse.Namespace, stop: threading.Event) -> int:
    procs = spawn_node_processes(config=args.config, names=args.nodes)
    while not stop.wait(0.2):
        if any(proc.poll() is not None for proc in procs):
            break  # a node died: take the rest down rather than run a broken graph
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    codes = []
    for proc in procs:
        try:
            codes.append(proc.wait(timeout=SHUTDOWN_TIMEOUT_S))
        except subprocess.TimeoutExpired:
            proc.kill()  # hung in its shutdown: do not hang the whole graph with it
            codes.append(proc.wait())
    return 0 if stop.is_set() and not any(codes) else 1


def _run_in_process(args: argparse.Namespace, stop: threading.Event) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    # rclpy's own handlers would shut the context down under running callbacks ("publisher's
    # context is invalid"); here the executor is stopped first, then the nodes, then rclpy.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    nodes = create_nodes(rclpy.get_default_context(), config=args.config, names=args.nodes)
    # One thread: the nodes' callbacks are Python and hold the interpreter lock anyway, and
    # rclpy's multi-threaded executor hands them over slowly enough that the graph fell behind
    # 8 cameras at 10 Hz (0.67x the input rate, 11 of 40 sets lost) where this one keeps up
    # (1.03x, none lost; bench/bench_live_graph.py, same machine and load).
    executor = SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        while not stop.wait(0.2) and spinner.is_alive():
            pass
    finally:
        executor.shutdown(timeout_sec=5.0)
        spinner.join(timeout=5.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0 if stop.is_set() else 1  # the executor ended by itself: a callback raised
