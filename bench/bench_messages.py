"""Benchmark of the large messages' conversions: rclpy's against the CDR views, single-threaded.

Run: ``python bench/bench_messages.py``.

For a 640×480 bgr8 image, a set of 8 640×480 mono8 silhouettes and grids of 64³ and 128³, CPU
ms per message (minimum over repeats; the machine may be shared, and wall time would count the
other jobs' time):

* receive: ``deserialize_message`` (what rclpy does before a callback), against
  :mod:`vgd_ros.conversions.cdr`'s readers on the raw bytes a ``raw=True`` subscription gets;
  both then converted to arrays (``image_to_array``, ``silhouettes_from_msg``,
  ``occupancy_from_msg``);
* send (sets, grids): the message built and ``serialize_message`` (publishing a message
  object), against the CDR writer (publishing the bytes);
* bag (grids): what ``vgd run`` did per grid before writing it (``serialize_message`` and the
  typestore's round trip to zero the padding) against ``occupancy_to_cdr``.

The ratio is rclpy's time over the CDR path's.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from vgd_msgs.msg import MultiViewSilhouettes, OccupancyGrid3D

from vgd_ros.conversions.camera import (
    array_to_image,
    image_to_array,
    silhouettes_from_msg,
    silhouettes_to_msg,
)
from vgd_ros.conversions.cdr import (
    image_from_cdr,
    occupancy_from_cdr,
    occupancy_to_cdr,
    silhouettes_from_cdr,
    silhouettes_to_cdr,
)
from vgd_ros.conversions.grid import occupancy_from_msg, occupancy_to_msg
from vgd_ros.core.types import GridGeometry, OccupancyGrid, Silhouettes
from vgd_ros.io.typestore import vgd_typestore

GRID_TYPE = "vgd_msgs/msg/OccupancyGrid3D"


def cpu_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best * 1e3


def row(name: str, rclpy_fn: Callable, cdr_fn: Callable, repeat: int) -> None:
    slow, fast = cpu_ms(rclpy_fn, repeat), cpu_ms(cdr_fn, repeat)
    print(f"{name:>26} {slow:>9.3f} {fast:>9.3f} {slow / fast:>6.1f}")


def grid(n: int) -> OccupancyGrid:
    """A fused-looking grid: three quarters exact zeros, a body of occupied voxels."""
    rng = np.random.default_rng(0)
    p = np.where(rng.random((n, n, n)) < 0.25, rng.random((n, n, n)) * 1e-6, 0.0)
    p[n // 3 : n // 2, n // 3 : 2 * n // 3, n // 8 : 7 * n // 8] = 0.99
    return OccupancyGrid(
        0, GridGeometry(np.zeros(3), 2.0 / n, (n,) * 3), np.asfortranarray(p, np.float32), 0.5
    )


def main() -> None:
    print(f"{'CPU ms per message':>26} {'rclpy':>9} {'cdr':>9} {'ratio':>6}")
    pixels = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    image = serialize_message(
        array_to_image(pixels, encoding="bgr8", stamp_ns=1, frame_id="cam00_optical")
    )
    row(
        "receive 640x480 bgr8",
        lambda: image_to_array(deserialize_message(image, Image)),
        lambda: image_to_array(image_from_cdr(image)),
        repeat=200,
    )
    rng = np.random.default_rng(2)
    names = tuple(f"cam{i:02d}" for i in range(8))
    levels = tuple(rng.integers(0, 256, (480, 640), dtype=np.uint8) for _ in names)
    stamps = (1_700_000_000_000_000_000,) * len(names)
    silhouettes = Silhouettes(stamps[0], names, levels, stamps, tuple(f"{n}_opt" for n in names))
    sent = silhouettes_to_cdr(silhouettes, frame_id="world")
    row(
        "receive 8 silhouettes",
        lambda: silhouettes_from_msg(deserialize_message(sent, MultiViewSilhouettes), levels=True),
        lambda: silhouettes_from_msg(silhouettes_from_cdr(sent), levels=True),
        repeat=20,
    )
    row(
        "send 8 silhouettes",
        lambda: serialize_message(silhouettes_to_msg(silhouettes, frame_id="world")),
        lambda: silhouettes_to_cdr(silhouettes, frame_id="world"),
        repeat=20,
    )
    store = vgd_typestore()
    for n in (64, 128):
        g = grid(n)
        data = occupancy_to_cdr(g, frame_id="world")
        repeat = 50 if n == 64 else 10
        row(
            f"receive grid {n}^3",
            lambda d=data: occupancy_from_msg(deserialize_message(d, OccupancyGrid3D)),
            lambda d=data: occupancy_from_msg(occupancy_from_cdr(d)),
            repeat,
        )
        row(
            f"send grid {n}^3",
            lambda g=g: serialize_message(occupancy_to_msg(g, frame_id="world")),
            lambda g=g: occupancy_to_cdr(g, frame_id="world"),
            repeat,
        )
        row(
            f"bag grid {n}^3",
            lambda g=g: store.serialize_cdr(
                store.deserialize_cdr(
                    serialize_message(occupancy_to_msg(g, frame_id="world")), GRID_TYPE
                ),
                GRID_TYPE,
            ),
            lambda g=g: occupancy_to_cdr(g, frame_id="world"),
            repeat,
        )


if __name__ == "__main__":
    main()
