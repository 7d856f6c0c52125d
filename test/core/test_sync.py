"""Tests of the ApproximateTime multi-view synchronizer on scripted timelines."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vgd_ros.core.ingest.sync import MultiViewSynchronizer, SyncedSet

PERIOD = 33_333_333  # 30 Hz, ns
NAMES = ("cam0", "cam1", "cam2")


def feed(sync: MultiViewSynchronizer, events: list[tuple[str, int, object]]) -> list[SyncedSet]:
    out: list[SyncedSet] = []
    for stream, stamp, payload in events:
        out.extend(sync.add(stream, stamp, payload))
    return out


def round_robin(stamps: dict[str, list[int]]) -> list[tuple[str, int, object]]:
    """Events in arrival order by stamp (ties by stream), payload = nearest frame number."""
    events = [(n, t, round(t / PERIOD)) for n, ts in stamps.items() for t in ts]
    return sorted(events, key=lambda e: (e[1], e[0]))


def frames(s: SyncedSet) -> tuple[object, ...]:
    return tuple(m.payload for m in s.messages)


def test_perfect_sync_emits_every_frame_as_soon_as_complete() -> None:
    sync = MultiViewSynchronizer(NAMES)
    stamps = {n: [k * PERIOD for k in range(10)] for n in NAMES}
    sets = feed(sync, round_robin(stamps))
    assert [frames(s) for s in sets] == [(k, k, k) for k in range(10)]
    assert all(s.spread_ns == 0 and s.missing == () for s in sets)
    assert [s.stamp_ns for s in sets] == [k * PERIOD for k in range(10)]
    stats = sync.stats
    assert stats.sets_emitted == 10
    assert all(v.used == 10 and v.dropped == 0 and v.queued == 0 for v in stats.streams.values())


def test_jitter_pairs_the_same_capture() -> None:
    rng = np.random.default_rng(1)
    jitter = PERIOD // 4
    stamps = {
        n: [k * PERIOD + int(rng.integers(-jitter, jitter)) for k in range(40)] for n in NAMES
    }
    sets = feed(MultiViewSynchronizer(NAMES), round_robin(stamps))
    assert len(sets) >= 39
    assert all(len(set(frames(s))) == 1 for s in sets)
    assert all(s.spread_ns <= 2 * jitter for s in sets)
    assert all(s.stamp_ns == max(m.stamp_ns for m in s.messages) for s in sets)


def test_a_dropped_frame_skips_that_capture_in_the_others() -> None:
    stamps = {n: [k * PERIOD + i * 1000 for k in range(10)] for i, n in enumerate(NAMES)}
    stamps["cam1"].pop(5)  # cam1 lost frame 5: its list index 5 is frame 6
    events = round_robin(stamps)
    events = [(n, t, t // PERIOD) for n, t, _ in events]
    sync = MultiViewSynchronizer(NAMES)
    sets = feed(sync, events)
    # Frame 9 stays queued: a later cam0 message could still make a tighter set with it.
    assert [frames(s)[0] for s in sets] == [0, 1, 2, 3, 4, 6, 7, 8]
    assert all(len(set(frames(s))) == 1 for s in sets)
    st_ = sync.stats.streams
    assert (st_["cam0"].dropped_unmatched, st_["cam2"].dropped_unmatched) == (1, 1)
    assert st_["cam1"].dropped == 0


def test_flush_emits_the_last_jittered_capture() -> None:
    rng = np.random.default_rng(3)
    jitter = PERIOD // 4
    stamps = {
        n: [k * PERIOD + int(rng.integers(-jitter, jitter)) for k in range(20)] for n in NAMES
    }
    sync = MultiViewSynchronizer(NAMES)
    sets = feed(sync, round_robin(stamps))
    assert frames(sets[-1]) != (19, 19, 19)  # the last set waits for a proof that never comes
    flushed = sync.flush()
    assert [frames(s) for s in sets + flushed] == [(k, k, k) for k in range(20)]
    assert sync.flush() == []
    assert all(v.queued == 0 for v in sync.stats.streams.values())


def test_flush_forms_no_set_without_every_stream() -> None:
    sync = MultiViewSynchronizer(NAMES)
    feed(sync, [("cam0", 0, 0), ("cam1", 10, 1)])
    assert sync.flush() == []
    assert sync.stats.streams["cam0"].queued == 1
    # The input may go on after a flush. This set waits: a later cam0 could make it tighter.
    assert sync.add("cam2", 5, 2) == []
    (s,) = sync.flush()
    assert frames(s) == (0, 1, 2)


def test_out_of_order_within_a_stream_is_rejected_and_counted() -> None:
    sync = MultiViewSynchronizer(("a", "b"))
    assert sync.add("a", 200) == []
    assert sync.add("a", 100) == []  # older than the queued 200
    assert sync.add("a", 200) == []  # duplicate stamp
    (s,) = sync.add("b", 200)
    assert [m.stamp_ns for m in s.messages] == [200, 200]
    assert sync.add("b", 150) == []  # older than the emitted 200
    stats = sync.stats.streams
    assert (stats["a"].rejected, stats["b"].rejected) == (2, 1)
    assert stats["a"].received == stats["a"].used + stats["a"].rejected


def test_unknown_stream_and_bad_options_raise() -> None:
    with pytest.raises(ValueError, match="stream"):
        MultiViewSynchronizer(("a",)).add("z", 0)
    with pytest.raises(ValueError, match="queue_size"):
        MultiViewSynchronizer(("a",), queue_size=0)
    with pytest.raises(ValueError, match="distinct"):
        MultiViewSynchronizer(("a", "a"))


def test_queue_overflow_drops_the_oldest() -> None:
    sync = MultiViewSynchronizer(("a", "b"), queue_size=3)
    for k in range(5):
        sync.add("a", k * PERIOD)
    stats = sync.stats.streams["a"]
    assert (stats.dropped_overflow, stats.queued) == (2, 3)
    (s,) = sync.add("b", 2 * PERIOD)
    assert s.messages[0].stamp_ns == 2 * PERIOD


def test_max_interval_drops_heads_too_far_apart() -> None:
    sync = MultiViewSynchronizer(("a", "b"), max_interval_ns=PERIOD // 2)
    events = [("a", k * PERIOD, k) for k in range(5)] + [("b", 10 * PERIOD, 10)]
    assert feed(sync, events) == []
    assert sync.stats.streams["a"].dropped_unmatched == 5
    # The pair (a 10.25, b 10) waits: a later b could be closer to a's message.
    assert sync.add("a", 10 * PERIOD + PERIOD // 4, 10) == []
    (s,) = sync.add("b", 11 * PERIOD, 11)
    assert frames(s) == (10, 10)


def test_the_pivot_pairs_with_the_closest_message() -> None:
    sync = MultiViewSynchronizer(("a", "b"))
    sets = feed(sync, [("a", 0, 0), ("b", 10 * PERIOD, 10), ("a", 11 * PERIOD, 11)])
    # b 10 is the pivot (latest head); a 11 is closer to it than a 0, which is dropped.
    assert [frames(s) for s in sets] == [(11, 10)]
    assert sync.stats.streams["a"].dropped_unmatched == 1


def test_silent_camera_gives_partial_sets_then_rejoins() -> None:
    timeout = 3 * PERIOD
    sync = MultiViewSynchronizer(NAMES, silent_timeout_ns=timeout)
    stamps = {n: [k * PERIOD for k in range(20)] for n in NAMES}
    stamps["cam2"] = [t for t in stamps["cam2"] if not 4 * PERIOD <= t < 12 * PERIOD]
    sets = feed(sync, round_robin(stamps))
    got = {frames(s)[0]: s for s in sets}
    assert sorted(got) == list(range(20))
    for k, s in got.items():
        # Frame 12 of cam2 arrives after cam0's and cam1's (round robin): its set was already
        # emitted without it, and cam2 is live again from frame 13 on.
        if 4 <= k <= 12:
            assert s.missing == ("cam2",)
            assert s.streams == ("cam0", "cam1")
        else:
            assert s.missing == ()
            assert len(set(frames(s))) == 1
    assert sync.stats.partial_sets == 9
    assert sync.stats.streams["cam2"].rejected == 1
    # Without the mode the same timeline stalls and the queues overflow instead.
    plain = MultiViewSynchronizer(NAMES, queue_size=5)
    sets = feed(plain, round_robin(stamps))
    assert all(s.missing == () for s in sets)
    assert plain.stats.streams["cam0"].dropped > 0


def test_partial_mode_rejects_late_messages_of_an_emitted_capture() -> None:
    sync = MultiViewSynchronizer(("a", "b"), silent_timeout_ns=2 * PERIOD)
    sets = feed(sync, [("a", k * PERIOD, k) for k in range(4)])
    # b, never heard of, is silent once a's clock passes the timeout: a's queue flushes alone.
    assert [frames(s) for s in sets] == [(0,), (1,), (2,), (3,)]
    assert sync.add("b", PERIOD) == []  # capture 1 was emitted without b
    assert sync.stats.streams["b"].rejected == 1


def jittered(names, instants: int, seed: int) -> dict[str, list[int]]:
    """Stamps of every instant on every stream, each moved by up to an eighth of a period."""
    rng = np.random.default_rng(seed)
    j = PERIOD // 8
    return {n: [k * PERIOD + int(rng.integers(-j, j)) for k in range(instants)] for n in names}


FOUR = ("cam0", "cam1", "cam2", "cam3")


def test_a_camera_missing_a_quarter_of_the_instants_leaves_every_instant_a_set() -> None:
    stamps = jittered(FOUR, 60, seed=1)
    rng = np.random.default_rng(2)
    lost = set(rng.choice(60, size=15, replace=False).tolist()) - {0, 1, 59}
    stamps["cam2"] = [t for k, t in enumerate(stamps["cam2"]) if k not in lost]
    sync = MultiViewSynchronizer(FOUR, silent_timeout_ns=10 * PERIOD, min_streams=3)
    events = [(n, t, round(t / PERIOD)) for n, t, _ in round_robin(stamps)]
    sets = feed(sync, events) + sync.flush()
    assert [frames(s)[0] for s in sets] == list(range(60))
    for k, s in enumerate(sets):
        assert set(frames(s)) == {k}  # never an image of a neighbouring instant
        assert s.missing == (("cam2",) if k in lost else ())
    stats = sync.stats
    assert stats.partial_sets == len(lost) == stats.streams["cam2"].left_out
    assert all(v.dropped == 0 and v.rejected == 0 for v in stats.streams.values())
    # The plain policy loses those instants for every camera.
    plain = MultiViewSynchronizer(FOUR)
    assert len(feed(plain, events) + plain.flush()) < 60 - len(lost) // 2


def test_an_instant_with_fewer_than_min_streams_gives_no_set() -> None:
    stamps = jittered(FOUR, 12, seed=3)
    for name in ("cam1", "cam3"):
        stamps[name] = [t for k, t in enumerate(stamps[name]) if k != 5]
    stamps["cam0"] = [t for k, t in enumerate(stamps["cam0"]) if k != 8]
    sync = MultiViewSynchronizer(FOUR, silent_timeout_ns=10 * PERIOD, min_streams=3)
    events = [(n, t, round(t / PERIOD)) for n, t, _ in round_robin(stamps)]
    sets = feed(sync, events) + sync.flush()
    assert [frames(s)[0] for s in sets] == [k for k in range(12) if k != 5]
    assert sets[7].missing == ("cam0",)
    assert sync.stats.streams["cam0"].dropped_unmatched == 1  # its image of instant 5
    assert sync.stats.streams["cam2"].dropped_unmatched == 1


def test_max_interval_is_the_tolerance_of_partial_sets_when_given() -> None:
    sync = MultiViewSynchronizer(
        ("a", "b"), max_interval_ns=PERIOD // 10, silent_timeout_ns=10 * PERIOD
    )
    assert sync.tolerance_ns == PERIOD // 10
    events = [("a", 0, 0), ("b", 0, 0), ("a", PERIOD, 1), ("b", PERIOD // 2, 9), ("b", PERIOD, 1)]
    sets = feed(sync, events)
    # b's image half a period off is no partner of a's at either instant: a set of its own.
    assert [(frames(s), s.missing) for s in sets] == [((0, 0), ()), ((9,), ("a",)), ((1, 1), ())]
    # With the frame period's half as the tolerance, the policy pairs the closest images.
    estimated = MultiViewSynchronizer(("a", "b"), silent_timeout_ns=10 * PERIOD)
    events = [(n, k * PERIOD, k) for k in range(3) for n in "ab"]
    events += [("a", 3 * PERIOD, 3), ("b", 5 * PERIOD // 2 + 10, 9), ("b", 3 * PERIOD, 3)]
    sets = feed(estimated, events)
    assert estimated.tolerance_ns == PERIOD // 2
    assert [frames(s) for s in sets] == [(k, k) for k in range(4)]
    assert estimated.stats.streams["b"].dropped_unmatched == 1


def test_the_frame_period_is_estimated_from_the_stamps() -> None:
    sync = MultiViewSynchronizer(NAMES, silent_timeout_ns=10 * PERIOD)
    assert sync.tolerance_ns is None
    feed(sync, round_robin({n: [0, PERIOD, 3 * PERIOD] for n in NAMES}))
    assert sync.tolerance_ns == PERIOD // 2  # the median of gaps of one and two periods


def test_flush_leaves_out_a_stream_whose_last_image_was_lost() -> None:
    stamps = jittered(NAMES, 10, seed=4)
    stamps["cam1"].pop()
    sync = MultiViewSynchronizer(NAMES, silent_timeout_ns=10 * PERIOD, min_streams=2)
    sets = feed(sync, round_robin(stamps))
    last = sync.flush()[-1]
    assert (frames(last), last.missing) == ((9, 9), ("cam1",))
    assert len(sets) < 10


def test_a_stream_behind_by_more_than_its_queue_is_left_out_instead_of_stalling() -> None:
    # c's clock runs 19 frames (0.63 s) behind: more than the 10 images a queue holds, less
    # than the 1 s wait. Its images never meet the others' of the same stamp.
    sync = MultiViewSynchronizer(("a", "b", "c"), silent_timeout_ns=30 * PERIOD, min_streams=2)
    events = [(n, k * PERIOD, k) for k in range(100, 160) for n in "ab"]
    events += [("c", (k - 19) * PERIOD, k - 19) for k in range(100, 160)]
    events.sort(key=lambda e: (e[2] + 19 * (e[0] == "c"), e[0]))  # c's image with a's and b's
    sets = feed(sync, events)
    assert [frames(s) for s in sets] == [(k, k) for k in range(100, 160)]
    assert all(s.missing == ("c",) for s in sets)
    stats = sync.stats
    assert stats.streams["a"].dropped == stats.streams["b"].dropped == 0
    assert stats.streams["c"].left_out == 60


def test_reset_clears_queues_and_counters() -> None:
    sync = MultiViewSynchronizer(("a", "b"))
    sync.add("a", 5)
    sync.reset()
    assert sync.stats.streams["a"].received == 0
    assert sync.add("b", 1) == []
    assert sync.add("a", 1) != []


# -- properties -----------------------------------------------------------------------------


@st.composite
def timelines(draw: st.DrawFn) -> tuple[dict[str, list[int]], list[str]]:
    n_streams = draw(st.integers(2, 4))
    names = [f"s{i}" for i in range(n_streams)]
    stamps = {n: sorted(draw(st.sets(st.integers(0, 60), min_size=1, max_size=10))) for n in names}
    order = [n for n in names for _ in stamps[n]]
    perm = draw(st.permutations(order))
    return stamps, perm


def interleave(stamps: dict[str, list[int]], order: list[str]) -> list[tuple[str, int, object]]:
    it = {n: iter(ts) for n, ts in stamps.items()}
    events = []
    for n in order:
        t = next(it[n])
        events.append((n, t, (n, t)))
    return events


@settings(derandomize=True, max_examples=150, deadline=None)
@given(timelines())
def test_sets_are_disjoint_do_not_cross_and_ignore_interleaving(
    case: tuple[dict[str, list[int]], list[str]],
) -> None:
    stamps, order = case
    names = tuple(stamps)
    sync = MultiViewSynchronizer(names, queue_size=16)
    sets = feed(sync, interleave(stamps, order))
    sets += sync.flush()
    # A flush leaves no set behind: some stream has nothing queued.
    assert min(v.queued for v in sync.stats.streams.values()) == 0
    used = [m.payload for s in sets for m in s.messages]
    assert len(used) == len(set(used))
    for a, b in itertools.pairwise(sets):
        for ma, mb in zip(a.messages, b.messages):
            assert ma.stream == mb.stream
            assert ma.stamp_ns < mb.stamp_ns
    for s in sets:
        assert s.streams == names
        assert s.missing == ()
    stats = sync.stats
    for n in names:
        v = stats.streams[n]
        assert v.received == v.used + v.dropped + v.rejected + v.queued == len(stamps[n])
    reference_sync = MultiViewSynchronizer(names, queue_size=16)
    reference = feed(reference_sync, round_robin(stamps)) + reference_sync.flush()
    key = [[(m.stream, m.stamp_ns) for m in s.messages] for s in sets]
    assert key == [[(m.stream, m.stamp_ns) for m in s.messages] for s in reference]


@settings(derandomize=True, max_examples=150, deadline=None)
@given(timelines(), st.integers(1, 4))
def test_partial_sets_are_disjoint_do_not_cross_and_hold_min_streams(
    case: tuple[dict[str, list[int]], list[str]], min_streams: int
) -> None:
    stamps, order = case
    names = tuple(stamps)
    min_streams = min(min_streams, len(names))
    sync = MultiViewSynchronizer(
        names, queue_size=16, silent_timeout_ns=20, min_streams=min_streams
    )
    sets = feed(sync, interleave(stamps, order)) + sync.flush()
    used = [m.payload for s in sets for m in s.messages]
    assert len(used) == len(set(used))
    for a, b in itertools.pairwise(sets):
        last = {m.stream: m.stamp_ns for m in a.messages}
        for mb in b.messages:
            assert mb.stamp_ns > last.get(mb.stream, -1)
        assert a.stamp_ns < b.stamp_ns  # downstream, a set stamped back is a restart
    for s in sets:
        assert len(s.messages) >= min_streams
        assert set(s.streams) | set(s.missing) == set(names)
    for n in names:
        v = sync.stats.streams[n]
        assert v.received == v.used + v.dropped + v.rejected + v.queued == len(stamps[n])
