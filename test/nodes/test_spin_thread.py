"""SpinThread: a spinning executor stops without a traceback, however busy its node is."""

from __future__ import annotations

import threading
import time


def test_stopping_a_busy_executor_never_raises_in_its_thread(ros_context, monkeypatch, capfd):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from vgd_ros.nodes.common import SpinThread

    raised: list[BaseException] = []
    monkeypatch.setattr(threading, "excepthook", lambda args: raised.append(args.exc_value))
    ticks = 0

    def tick() -> None:
        nonlocal ticks
        ticks += 1

    # A timer that is always due keeps a callback about to be taken at every stop: shutting
    # the executor down under a running spin raced with that (a traceback about once in 500
    # stops; rclpy's multi-threaded executor, whose pool takes callbacks after the spinning
    # thread has gone, 42 in 200, so the graph does not use it).
    for i in range(300):
        node = rclpy.create_node(f"busy_{i}", context=ros_context)
        node.create_timer(0.0001, tick)
        spinner = SpinThread(SingleThreadedExecutor(context=ros_context), [node])
        spinner.start()
        time.sleep(0.002)
        spinner.stop()
        assert not spinner.is_alive()
        node.destroy_node()
    assert ticks > 300  # the node did spin between the stops
    assert raised == []
    assert "never retrieved" not in capfd.readouterr().err
