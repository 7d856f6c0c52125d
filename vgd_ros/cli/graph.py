"""``vgd graph``: start the node graph, in one process or one process per node."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.graph import NODE_CLASSES, create_nodes, spawn_node_processes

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
    if args.processes:
        procs = spawn_node_processes(config=args.config, names=args.nodes)
        try:
            for proc in procs:
                proc.wait()
        except KeyboardInterrupt:
            for proc in procs:
                proc.send_signal(signal.SIGINT)
            for proc in procs:
                proc.wait()
        return 0
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    rclpy.init()
    nodes = create_nodes(rclpy.get_default_context(), config=args.config, names=args.nodes)
    executor = MultiThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
