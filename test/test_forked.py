"""``vgd_ros.forked.run_ahead``: an iterator produced in a forked process."""

from __future__ import annotations

import os

import pytest

from vgd_ros.forked import run_ahead


def _counting(n: int, fail_at: int | None = None):
    for i in range(n):
        if i == fail_at:
            raise ValueError(f"item {i} is bad")
        yield i, os.getpid()


def test_the_items_come_in_order_from_another_process() -> None:
    with run_ahead(_counting(50), 4, name="test-ahead") as items:
        got = list(items)
    assert [i for i, _ in got] == list(range(50))
    assert {pid for _, pid in got} != {os.getpid()}


def test_an_error_of_the_items_is_raised_where_its_item_would_come() -> None:
    got = []
    failing = run_ahead(_counting(20, fail_at=7), 4, name="test-ahead")
    with failing as items, pytest.raises(ValueError, match="item 7 is bad"):
        got.extend(i for i, _ in items)
    assert got == list(range(7))


def test_leaving_early_stops_the_process() -> None:
    import multiprocessing

    with run_ahead(_counting(10_000), 2, name="test-ahead") as items:
        assert next(items)[0] == 0
    assert not [p for p in multiprocessing.active_children() if p.name == "test-ahead"]
