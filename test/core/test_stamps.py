"""StampOrder: new, stale (duplicate / out of order) and restarted sources."""

from __future__ import annotations

import pytest

from vgd_ros.core.stamps import StampOrder, StampVerdict

NEW, STALE, RESTART = StampVerdict.NEW, StampVerdict.STALE, StampVerdict.RESTART
MS = 1_000_000


def _verdicts(order: StampOrder, events: list[tuple[str, int]]) -> list[StampVerdict]:
    return [order.classify(stream, stamp * MS) for stream, stamp in events]


def test_growing_stamps_are_new_and_streams_are_independent() -> None:
    # cam1 trailing cam0 by a frame is normal multi-camera traffic, not disorder.
    events = [("cam0", 100), ("cam0", 200), ("cam1", 100), ("cam1", 200), ("cam0", 300)]
    assert _verdicts(StampOrder(), events) == [NEW] * 5


def test_a_duplicate_or_a_reordered_stamp_is_stale_and_not_accepted() -> None:
    order = StampOrder()
    assert _verdicts(order, [("a", 100), ("a", 200), ("a", 200), ("a", 150), ("a", 300)]) == [
        NEW, NEW, STALE, STALE, NEW,
    ]  # fmt: skip
    assert order.last_ns("a") == 300 * MS


def test_a_jump_back_of_more_than_the_threshold_is_a_restart() -> None:
    order = StampOrder(jump_ns=1000 * MS)
    assert _verdicts(order, [("a", 5000), ("b", 5000), ("a", 100)]) == [NEW, NEW, RESTART]
    # Everything before the restart is forgotten: the other stream starts afresh too.
    assert order.last_ns("b") is None
    assert _verdicts(order, [("b", 100), ("a", 200)]) == [NEW, NEW]


def test_a_short_loop_is_a_restart_after_a_run_of_stale_stamps() -> None:
    # A 0.5 s loop whose first frames were lost comes back less than jump_ns behind.
    order = StampOrder(jump_ns=1000 * MS, stale_run=3)
    first_pass = [("a", t) for t in (0, 100, 200, 300, 400, 500)]
    events = [*first_pass, ("a", 200), ("a", 300), ("a", 400)]
    assert _verdicts(order, events) == [NEW] * 6 + [STALE, STALE, RESTART]
    assert _verdicts(order, [("a", 500)]) == [NEW]


def test_a_loop_shorter_than_the_threshold_restarts_at_its_first_stamp() -> None:
    # A 0.3 s bag played twice: its second pass starts where the first began, and no frame of
    # it is dropped. A stamp back within the pass (150 after 200) stays a drop.
    order = StampOrder(jump_ns=1000 * MS, stale_run=3)
    events = [("a", 0), ("a", 100), ("a", 200), ("a", 150), ("a", 300), ("a", 0), ("a", 100)]
    assert _verdicts(order, events) == [NEW, NEW, NEW, STALE, NEW, RESTART, NEW]
    # The first stamp of a stream is its pass's start only once a later one came.
    assert _verdicts(StampOrder(), [("b", 100), ("b", 100), ("b", 50)]) == [NEW, STALE, STALE]


def test_a_message_of_the_pass_before_a_restart_is_stale_not_a_second_restart() -> None:
    order = StampOrder(jump_ns=1000 * MS)
    first_pass = [(cam, t) for t in range(0, 3000, 100) for cam in ("cam0", "cam1")][:-1]
    # cam0 loops to the start; cam1's last image of the first pass arrives after that.
    events = [*first_pass, ("cam0", 0), ("cam1", 2900), ("cam1", 0), ("cam0", 100)]
    assert _verdicts(order, events) == [NEW] * 59 + [RESTART, STALE, NEW, NEW]
    # A stream's own forward jump in the new pass is new, and so is the other's after it.
    assert _verdicts(order, [("cam0", 1500), ("cam1", 1500)]) == [NEW, NEW]


def test_repeated_duplicates_of_the_last_stamp_never_restart() -> None:
    order = StampOrder(stale_run=2)
    assert _verdicts(order, [("a", 100)] * 5) == [NEW] + [STALE] * 4


def test_bad_thresholds_are_refused() -> None:
    with pytest.raises(ValueError, match="stale_run"):
        StampOrder(stale_run=0)


def test_a_stream_behind_the_others_is_judged_by_its_own_stamps() -> None:
    # "b" runs 2 s behind "a" (an unsynchronized clock): its stamps grow, so they are new.
    order = StampOrder(jump_ns=1000 * MS)
    events = [("a", 5000), ("b", 3000), ("a", 5100), ("b", 3100)]
    assert _verdicts(order, events) == [NEW] * 4
    assert order.behind_ns(3100 * MS) == 2000 * MS
    assert order.behind_ns(6000 * MS) == 0
    # Its own jump back is still a restart.
    assert _verdicts(order, [("b", 1000)]) == [RESTART]


@pytest.mark.parametrize("first", ["a", "c"], ids=["a-loops-first", "skewed-loops-first"])
@pytest.mark.parametrize("skew", [3000, -3000], ids=["ahead", "behind"])
def test_a_skewed_stream_is_not_stale_for_a_whole_pass_after_a_loop(first, skew) -> None:
    # "c"'s clock runs 3 s ahead of or behind "a" and "b"; the bag (10 s at 10 frames/s)
    # loops, and whichever stream comes back first restarts the pass.
    order = StampOrder(jump_ns=1000 * MS)
    base = {"a": 10_000, "b": 10_000, "c": 10_000 + skew}
    one_pass = [(s, base[s] + t) for t in range(0, 10_000, 100) for s in ("a", "b", "c")]
    assert set(_verdicts(order, one_pass)) == {NEW}
    looped = sorted(one_pass[:30], key=lambda e: (e[1] - base[e[0]], e[0] != first))
    verdicts = _verdicts(order, looped)
    assert verdicts[0] == RESTART
    assert verdicts[1:] == [NEW] * (len(looped) - 1)


HELD = StampVerdict.HELD
HOUR = 3_600_000


@pytest.mark.parametrize("wild", [0, 5000 + HOUR], ids=["zero", "an-hour-ahead"])
def test_one_stream_s_wild_stamp_is_held_then_dropped_never_a_restart(wild) -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    normal = [(s, t) for t in (5000, 5100) for s in ("a", "b", "c")]
    assert _verdicts(order, normal) == [NEW] * 6
    events = [("a", 5200), ("b", wild), ("c", 5200), ("b", 5200), ("a", 5300)]
    assert _verdicts(order, events) == [NEW, HELD, NEW, NEW, NEW]
    assert order.outliers == {"b": 1}
    assert order.last_ns("b") == 5200 * MS


def test_a_loop_of_the_rig_restarts_at_the_second_stream_with_the_first_replayed() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in (5000, 5100) for s in ("a", "b", "c")])
    assert _verdicts(order, [("a", 0)]) == [HELD]
    assert _verdicts(order, [("b", 0)]) == [RESTART]
    assert order.confirmed == ["a"]  # the caller replays a's held image before b's
    assert _verdicts(order, [("c", 0), ("a", 100)]) == [NEW, NEW]
    assert order.outliers == {}


def test_one_stream_s_jump_that_its_next_stamp_follows_is_taken() -> None:
    # The rig's only camera on a second host restarted alone, or its clock was stepped.
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in (5000, 5100) for s in ("a", "b")])
    assert _verdicts(order, [("a", 9000), ("a", 9100)]) == [HELD, NEW]
    assert order.confirmed == ["a"]
    assert _verdicts(order, [("b", 200), ("b", 300)]) == [HELD, RESTART]
    assert order.confirmed == ["b"]


def test_a_forward_gap_of_the_whole_source_is_taken_at_its_second_stream() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in (5000, 5100) for s in ("a", "b")])
    assert _verdicts(order, [("a", 9000), ("b", 9000)]) == [HELD, NEW]
    assert order.confirmed == ["a"]
    assert order.newest_ns == 9000 * MS


def test_with_one_stream_a_jump_back_is_a_restart_at_once() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    assert _verdicts(order, [("a", 5000), ("a", 100)]) == [NEW, RESTART]


def test_with_stale_run_one_the_first_stamp_back_is_a_restart_and_a_duplicate_a_drop() -> None:
    # A stage fed by one upstream node: a loop of 0.63 s is a restart at its first set.
    order = StampOrder(jump_ns=1000 * MS, stale_run=1)
    events = [("sets", t) for t in range(5000, 6000, 100)] + [("sets", 5900), ("sets", 5270)]
    assert _verdicts(order, events) == [NEW] * 10 + [STALE, RESTART]
    assert _verdicts(order, [("sets", 5370)]) == [NEW]


def test_a_short_loop_of_the_rig_restarts_at_the_second_stream_with_the_first_replayed() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in range(5000, 6000, 100) for s in ("a", "b", "c")])
    # The bag looped 0.63 s back; c's last image of the pass before is still on its way.
    events = [("a", 5270), ("c", 5990), ("b", 5270), ("c", 5270), ("a", 5370)]
    assert _verdicts(order, events) == [HELD, NEW, RESTART, NEW, NEW]
    assert order.confirmed == []
    assert order.outliers == {}


def test_a_loop_s_image_of_the_pass_before_after_the_restart_is_stale_not_a_restart() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in range(5000, 6000, 100) for s in ("a", "b", "c")][:-1])
    events = [("a", 5270), ("b", 5270), ("c", 5900), ("c", 5270), ("b", 5370)]
    assert _verdicts(order, events) == [HELD, RESTART, STALE, NEW, NEW]


@pytest.mark.parametrize("back", [150, 630], ids=["out-of-order", "short-loop"])
def test_one_stream_s_single_stamp_back_is_dropped_never_a_restart(back) -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in range(5000, 5300, 100) for s in ("a", "b", "c")])
    events = [("a", 5300), ("b", 5300 - back), ("c", 5300), ("b", 5300), ("a", 5400)]
    assert _verdicts(order, events) == [NEW, HELD, NEW, NEW, NEW]
    assert order.outliers == {"b": 1}
    assert order.last_ns("b") == 5300 * MS


def test_one_stream_s_clock_stepped_back_while_the_others_go_on_is_no_restart() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in range(5000, 5300, 100) for s in ("a", "b", "c")])
    events = [("a", 5300), ("b", 3300), ("c", 5300), ("a", 5400), ("b", 3400), ("c", 5400)]
    assert _verdicts(order, events) == [NEW, HELD, NEW, NEW, NEW, NEW]
    assert (order.rebased, order.confirmed) == (None, [])
    assert (order.last_ns("b"), order.newest_ns) == (3400 * MS, 5400 * MS)
    assert _verdicts(order, [("b", 3500)]) == [NEW]
    # The rig loops later, to b's clock: a's jump there is confirmed by b at once.
    assert _verdicts(order, [("a", 3500), ("c", 3500)]) == [RESTART, NEW]
    assert order.last_ns("b") == 3500 * MS


def test_a_stepped_stream_is_reported_as_rebased_at_its_second_image() -> None:
    order = StampOrder(jump_ns=1000 * MS, confirm_jumps=True)
    _verdicts(order, [(s, t) for t in range(5000, 5300, 100) for s in ("a", "b")])
    assert _verdicts(order, [("b", 3300), ("a", 5300), ("b", 3400)]) == [HELD, NEW, NEW]
    assert (order.rebased, order.confirmed) == ("b", ["b"])
