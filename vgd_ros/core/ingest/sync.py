"""Multi-view synchronizer with the semantics of ROS' ApproximateTime policy.

The reference is the C++ ``message_filters::sync_policies::ApproximateTime`` policy (the Python
``ApproximateTimeSynchronizer`` is greedy and gives none of its guarantees, DESIGN §8). This is a
reimplementation of the same algorithm, with no ROS import, fed by ``add(stream, stamp, payload)``:

* every message is used in at most one set;
* sets do not cross: for two sets A emitted before B, each stream's message in A has an earlier
  stamp than its message in B;
* a set is chosen by the *pivot* search of the policy. When every stream has a queued message, the
  pivot is the latest of the queue heads (it belongs to the next set). Candidate sets are the
  contiguous windows obtained by repeatedly advancing the stream with the earliest head; the set
  emitted is the window of smallest spread (latest minus earliest stamp) among those that contain
  the pivot. The search ends when the pivot itself would be advanced, or as soon as no later
  window can have a smaller spread (every later window ends no earlier than the current one and
  starts no later than the pivot). When a stream's queue runs out before that, the stream's next
  message is known to be later than its last one, which is sometimes enough to prove the
  candidate optimal without waiting ("virtual" messages of the C++ policy, with an
  inter-message lower bound of 0);
* the output depends only on the stamps, not on how the streams' arrivals interleave, as long as
  no queue overflows and the partial-set mode is off (its frame-period estimate follows the
  arrival order).

Three things are added to the policy:

* stamps within a stream must be strictly increasing: a message whose stamp is not later than
  the last one accepted on its stream (queued or emitted) is rejected and counted, never
  reordered (ROS transports keep per-publisher order, so this only happens on a restarted
  publisher or a bag replayed twice);
* with ``silent_timeout_ns`` set (the *partial-set mode*), a set may lack streams, down to
  ``min_streams`` of them; the ones it lacks are listed in ``missing``:

  - a stream whose latest stamp lags the latest stamp seen on any stream by more than the
    timeout is *silent* (stopped, or its clock runs that far behind); sets are formed from the
    other streams. Time is stamp time, driven by the incoming messages, so the behaviour is
    deterministic. The timeout is the synchronizer's wait: it must exceed the worst transport
    latency of a live stream, or a late stream is declared silent while its messages are in
    flight;
  - a stream whose next message is too late for a capture instant (its queue head lies more
    than the set tolerance after the earliest head: its image of that instant was lost or
    refused upstream) is left out of that instant's set, which is formed at once from the
    streams whose heads lie within the tolerance of the earliest. The tolerance is
    ``max_interval_ns`` or, without it, half the frame period: the median gap between
    consecutive stamps of a stream, over the streams' last 16 messages each (until three gaps
    are known, the policy runs as without the mode). Without this rule the policy drops the other
    streams' images of every instant that one stream misses;
  - a stream's queue that overflows ends the wait for the streams with nothing queued: the
    oldest instant's set is formed without them (as at the end of input), so a camera whose
    images come later than the queues can hold (a clock behind by more than ``queue_size``
    frames but less than the timeout) is left out instead of stalling every set;
  - when a set is emitted, every stream's messages stamped no later than the set's stamp (the
    queued ones and those still to come) are dropped as late: they belong to a capture instant
    already emitted, and the set stamps only grow (a stage downstream takes a set stamped
    before the previous one for a restart of the source).
* ``flush()`` ends the input: the policy's last set usually waits for messages that would
  prove it optimal, and at the end of a bag none will come, so the flush emits it (and any
  other set the queued messages still form; in the partial-set mode also without the streams
  whose queue is empty).

References:
    ROS ``message_filters``, ``include/message_filters/sync_policies/approximate_time.h`` and
    the ApproximateTime wiki page (policy description).
"""

from __future__ import annotations

import statistics
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["MultiViewSynchronizer", "StreamStats", "SyncStats", "SyncedMessage", "SyncedSet"]

#: Gaps between consecutive stamps kept per stream for the frame-period estimate.
_GAPS_KEPT = 16
#: Fewest gaps, over all streams, from which the frame period is estimated.
_MIN_GAPS = 3


@dataclass(frozen=True)
class SyncedMessage:
    """One message of a synchronized set: its stream, stamp (nanoseconds) and payload."""

    stream: str
    stamp_ns: int
    payload: Any


@dataclass(frozen=True)
class SyncedSet:
    """A set of messages, at most one per stream, that the synchronizer matched.

    Attributes:
        stamp_ns: representative stamp of the set, nanoseconds: the *latest* stamp among its
            messages (the set can only be complete once that message exists, so latencies
            measured downstream start from it).
        messages: the matched messages, in the synchronizer's stream order.
        missing: the streams without a message (silent streams in the partial-set mode), in the
            synchronizer's stream order; empty for a full set.
    """

    stamp_ns: int
    messages: tuple[SyncedMessage, ...]
    missing: tuple[str, ...] = ()

    @property
    def streams(self) -> tuple[str, ...]:
        """Names of the streams present in the set."""
        return tuple(m.stream for m in self.messages)

    @property
    def spread_ns(self) -> int:
        """Latest minus earliest stamp of the set, nanoseconds."""
        stamps = [m.stamp_ns for m in self.messages]
        return max(stamps) - min(stamps)

    def payload(self, stream: str) -> Any:
        """The payload of ``stream``'s message; raises KeyError if the stream is missing."""
        for m in self.messages:
            if m.stream == stream:
                return m.payload
        raise KeyError(stream)


@dataclass(frozen=True)
class StreamStats:
    """Counters of one stream. ``received = used + dropped + rejected + queued``.

    Attributes:
        received: messages passed to ``add``.
        used: messages emitted in a set.
        dropped_overflow: oldest messages dropped because the queue exceeded ``queue_size``.
        dropped_unmatched: messages the policy skipped (no set can contain them any more, or
            they exceed ``max_interval_ns`` with the other heads, or the stream went silent).
        rejected: messages refused on arrival (stamp not later than the stream's last accepted
            stamp, or late for a set already emitted without this stream).
        queued: messages waiting in the queue now.
        left_out: sets emitted without a message of this stream (partial-set mode).
    """

    received: int = 0
    used: int = 0
    dropped_overflow: int = 0
    dropped_unmatched: int = 0
    rejected: int = 0
    queued: int = 0
    left_out: int = 0

    @property
    def dropped(self) -> int:
        """All messages dropped after being queued."""
        return self.dropped_overflow + self.dropped_unmatched


@dataclass(frozen=True)
class SyncStats:
    """Snapshot of the synchronizer's counters."""

    streams: dict[str, StreamStats] = field(default_factory=dict)
    sets_emitted: int = 0
    partial_sets: int = 0


@dataclass
class _Stream:
    name: str
    queue: deque[tuple[int, Any]] = field(default_factory=deque)
    last_stamp: int | None = None  # last accepted stamp (queued or emitted)
    seen: int | None = None  # latest stamp received (not one late beyond the tolerance)
    floor: int | None = None  # messages stamped <= floor are late (partial sets)
    # Recent gaps between consecutive accepted stamps: the frame period (partial sets).
    gaps: deque[int] = field(default_factory=lambda: deque(maxlen=_GAPS_KEPT))
    received: int = 0
    used: int = 0
    dropped_overflow: int = 0
    dropped_unmatched: int = 0
    rejected: int = 0
    left_out: int = 0


class MultiViewSynchronizer:
    """Match messages of several streams into sets with the ApproximateTime policy.

    Args:
        streams: stream names (e.g. camera names), distinct; their order is the order of the
            messages in every emitted set.
        queue_size: most messages kept per stream; the oldest is dropped beyond it.
        max_interval_ns: when set, no set spans more than this (latest minus earliest stamp);
            a head message too far from the others is dropped (or, in the partial-set mode,
            left for a later set while the others form theirs).
        silent_timeout_ns: when set, enables partial sets: a stream whose latest stamp lags the
            latest stamp seen by more than this is silent and sets are formed without it, and
            a stream that misses a capture instant is left out of that instant's set.
        min_streams: fewest streams a partial set may contain (only with ``silent_timeout_ns``).

    Not thread-safe: one caller feeds it (a node's callback group, or the offline runner).
    Stamps only move forward: a message no later than its stream's last one is rejected, so a
    single far-future stamp (a clock glitch) makes the stream reject everything after it, and in
    partial mode leaves the other streams behind the shared clock. Call :meth:`reset` when time
    jumps (the nodes do, when :class:`~vgd_ros.core.stamps.StampOrder` sees a restart).
    """

    def __init__(
        self,
        streams: Sequence[str],
        *,
        queue_size: int = 10,
        max_interval_ns: int | None = None,
        silent_timeout_ns: int | None = None,
        min_streams: int = 1,
    ) -> None:
        names = tuple(streams)
        if not names:
            raise ValueError(f"streams must name at least one stream, got {streams!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"streams must be distinct, got {streams!r}")
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size!r}")
        if max_interval_ns is not None and max_interval_ns < 0:
            raise ValueError(f"max_interval_ns must be >= 0 or None, got {max_interval_ns!r}")
        if silent_timeout_ns is not None and silent_timeout_ns <= 0:
            raise ValueError(f"silent_timeout_ns must be > 0 or None, got {silent_timeout_ns!r}")
        if not 1 <= min_streams <= len(names):
            raise ValueError(f"min_streams must be in [1, {len(names)}], got {min_streams!r}")
        self._names = names
        self._index = {n: i for i, n in enumerate(names)}
        self._queue_size = queue_size
        self._max_interval = max_interval_ns
        self._silent_timeout = silent_timeout_ns
        self._min_streams = min_streams
        self._estimates_period = silent_timeout_ns is not None and max_interval_ns is None
        self.reset()

    @property
    def streams(self) -> tuple[str, ...]:
        """The stream names, in set order."""
        return self._names

    def reset(self) -> None:
        """Forget every queued message, the counters and the stream clocks."""
        self._streams = [_Stream(n) for n in self._names]
        self._pivot: tuple[int, int] | None = None  # (stream index, stamp) of the current pivot
        self._pivot_members: tuple[int, ...] = ()  # the streams the pivot search runs over
        self._now: int | None = None  # latest stamp seen on any stream
        self._first: int | None = None  # first stamp seen (clock origin of unseen streams)
        self._sets = 0
        self._partial = 0
        self._flushing = False  # inside flush(): no stream sends another message
        self._tolerance: int | None = self._max_interval  # None: frame period not known yet
        self._new_gaps = 0  # gaps recorded since the tolerance was last estimated

    @property
    def stats(self) -> SyncStats:
        """A snapshot of the counters (per stream, sets emitted, partial sets among them)."""
        per = {
            s.name: StreamStats(
                received=s.received,
                used=s.used,
                dropped_overflow=s.dropped_overflow,
                dropped_unmatched=s.dropped_unmatched,
                rejected=s.rejected,
                queued=len(s.queue),
                left_out=s.left_out,
            )
            for s in self._streams
        }
        return SyncStats(streams=per, sets_emitted=self._sets, partial_sets=self._partial)

    def add(self, stream: str, stamp_ns: int, payload: Any = None) -> list[SyncedSet]:
        """Offer one message; return the sets it completes (often none, sometimes several).

        Args:
            stream: one of ``streams``.
            stamp_ns: the message's capture stamp, nanoseconds.
            payload: anything; returned untouched in the set.

        Returns:
            The sets emitted, oldest first.
        """
        i = self._index.get(stream)
        if i is None:
            raise ValueError(f"stream must be one of {self._names!r}, got {stream!r}")
        stamp = int(stamp_ns)
        s = self._streams[i]
        s.received += 1
        late = s.floor is not None and stamp <= s.floor
        # A message rejected as late still shows the stream is alive again (partial mode), if
        # it belongs to the instant just emitted without it; one older than that comes from a
        # clock (or a transport) behind beyond the wait, and leaves the stream silent.
        if not late or self._tolerance is None or stamp > s.floor - self._tolerance:
            s.seen = stamp if s.seen is None else max(s.seen, stamp)
        if late or (s.last_stamp is not None and stamp <= s.last_stamp):
            s.rejected += 1
            return []
        if s.last_stamp is not None and self._estimates_period:
            s.gaps.append(stamp - s.last_stamp)
            self._new_gaps += 1
            # Estimated again about once per instant: the median is the costly part of add().
            if self._tolerance is None or self._new_gaps >= len(self._streams):
                if self._tolerance is None:
                    self._pivot = None  # a pivot chosen without the tolerance: search again
                self._tolerance = self._half_period()
                self._new_gaps = 0
        s.last_stamp = stamp
        s.queue.append((stamp, payload))
        if self._first is None:
            self._first = stamp
        if self._now is None or stamp > self._now:
            self._now = stamp
        out: list[SyncedSet] = []
        if len(s.queue) > self._queue_size and self._silent_timeout is not None:
            # The queue is full: the wait for the streams with nothing queued is over, and the
            # oldest instant's set is formed without them.
            out = self._end_of_input(max_sets=1)
        if len(s.queue) > self._queue_size:
            s.queue.popleft()
            s.dropped_overflow += 1
            # The policy restarts its search when a queue overflows: the pivot may be gone.
            self._pivot = None
        return out + self._process()

    def flush(self) -> list[SyncedSet]:
        """End of input: emit the sets the policy would form if no message came any more.

        A candidate set waits only while a stream's next message could still give a window of
        smaller spread; with no next message, the best window found so far is optimal and is
        emitted, and the search goes on over what remains, with the policy's other rules
        unchanged (``max_interval_ns``, one message per set, no crossing). In the partial-set
        mode a stream whose queue is empty is left out (no message of it will come), down to
        ``min_streams``. Messages left over (a stream whose queue ran out) stay queued.

        Returns:
            The sets emitted, oldest first.
        """
        return self._end_of_input()

    def _end_of_input(self, max_sets: int | None = None) -> list[SyncedSet]:
        """The sets formed if no stream sent another message (at most ``max_sets``)."""
        self._flushing = True
        try:
            return self._process(max_sets)
        finally:
            self._flushing = False

    @property
    def tolerance_ns(self) -> int | None:
        """Largest spread of a set in the partial-set mode (``max_interval_ns`` or half the
        estimated frame period); None while the frame period is not known."""
        return self._tolerance

    def _half_period(self) -> int | None:
        """Half the median gap between consecutive stamps of a stream, over all streams (a
        stream that drops an image now and then has a gap of two periods: the median stays on
        one period)."""
        gaps = [g for s in self._streams for g in s.gaps]
        if len(gaps) < _MIN_GAPS:
            return None
        return statistics.median_low(gaps) // 2

    # -- the policy ------------------------------------------------------------------------

    def _members(self) -> tuple[int, ...]:
        """Streams taking part in the next set: all, or the non-silent ones (partial mode)."""
        if self._silent_timeout is None or self._now is None:
            return tuple(range(len(self._streams)))
        members = []
        for i, s in enumerate(self._streams):
            seen = s.seen if s.seen is not None else self._first
            assert seen is not None
            if self._now - seen <= self._silent_timeout:
                members.append(i)
            elif s.queue:
                # A silent stream's leftovers are older than the timeout: stale, never matched.
                s.dropped_unmatched += len(s.queue)
                s.queue.clear()
        return tuple(members)

    def _process(self, max_sets: int | None = None) -> list[SyncedSet]:
        out: list[SyncedSet] = []
        while max_sets is None or len(out) < max_sets:
            members = self._members()
            if self._flushing and self._silent_timeout is not None:
                # No stream sends another message: one with an empty queue misses the rest.
                members = tuple(i for i in members if self._streams[i].queue)
            if members != self._pivot_members:
                self._pivot = None
                self._pivot_members = members
            if len(members) < self._min_streams or any(
                not self._streams[i].queue for i in members
            ):
                return out
            chosen = self._search(members)
            if chosen is None:
                return out
            out.append(self._emit(members, chosen))
        return out

    def _search(self, members: tuple[int, ...]) -> dict[int, int] | None:
        """Run the pivot search; return the set to emit as {stream: queue position}, or None.

        The search restarts from the queue heads on every call. Messages before the best
        candidate are dropped when it must wait, so the heads then *are* the candidate and the
        restart replays the windows the C++ policy had already walked through (it keeps its
        position instead); the pivot is kept across calls, as there.
        """
        queues = {i: self._streams[i].queue for i in members}
        partial = self._silent_timeout is not None
        limit = self._tolerance if partial else self._max_interval
        if self._pivot is None:
            while True:
                heads = {i: q[0][0] for i, q in queues.items()}
                end = max(heads, key=lambda i: (heads[i], -i))  # first stream on ties
                start = min(heads, key=lambda i: (heads[i], i))
                if limit is not None and heads[end] - heads[start] > limit:
                    if partial:
                        # The streams whose head is later than the limit have no message for
                        # this instant (stamps only grow): the others form its set now.
                        group = [i for i in members if heads[i] - heads[start] <= limit]
                        if len(group) >= self._min_streams:
                            return dict.fromkeys(group, 0)
                    queues[start].popleft()
                    self._streams[start].dropped_unmatched += 1
                    if not queues[start]:
                        return None
                    continue
                break
            self._pivot = (end, heads[end])
        pivot, pivot_time = self._pivot
        pos = dict.fromkeys(members, 0)
        best = dict(pos)
        best_spread: int | None = None
        while True:
            times = {i: queues[i][pos[i]][0] for i in members}
            end_time = max(times.values())
            start = min(times, key=lambda i: (times[i], i))
            spread = end_time - times[start]
            if best_spread is None or spread < best_spread:
                best, best_spread = dict(pos), spread
            if start == pivot:
                return best  # every window containing the pivot has been seen
            pos[start] += 1
            if end_time - pivot_time >= best_spread:
                # Later windows end no earlier than end_time and start no later than the pivot.
                return best
            if pos[start] == len(queues[start]):
                # At the end of input no later window exists: start has no next message.
                if self._flushing or self._proved(queues, pos, pivot_time, best_spread):
                    return best
                self._drop_before(best)
                return None

    def _proved(
        self,
        queues: dict[int, deque[tuple[int, Any]]],
        pos: dict[int, int],
        pivot_time: int,
        best_spread: int,
    ) -> bool:
        """Whether the candidate is optimal whatever the exhausted streams send next.

        An exhausted stream's next message is later than its last one, which is itself no later
        than the pivot; its *virtual* stamp is therefore the pivot's, a lower bound on the end of
        any window that contains it. Windows are advanced over real messages only.
        """
        vpos = dict(pos)
        while True:
            times = {
                i: queues[i][vpos[i]][0] if vpos[i] < len(queues[i]) else pivot_time for i in vpos
            }
            end_time = max(times.values())
            start = min(times, key=lambda i: (times[i], i))
            if end_time - pivot_time >= best_spread:
                return True
            if end_time - times[start] < best_spread:
                return False  # a later window might beat the candidate: wait for messages
            # Here times[start] < pivot_time, so start is a real message, not the pivot.
            vpos[start] += 1

    def _drop_before(self, positions: dict[int, int]) -> None:
        """Drop the messages older than the given queue positions (no set can use them)."""
        for i, p in positions.items():
            s = self._streams[i]
            for _ in range(p):
                s.queue.popleft()
            s.dropped_unmatched += p

    def _emit(self, members: tuple[int, ...], chosen: dict[int, int]) -> SyncedSet:
        self._drop_before(chosen)
        messages = []
        for i in members:
            if i not in chosen:
                continue
            s = self._streams[i]
            stamp, payload = s.queue.popleft()
            s.used += 1
            messages.append(SyncedMessage(s.name, stamp, payload))
        stamp = max(m.stamp_ns for m in messages)
        missing = tuple(s.name for i, s in enumerate(self._streams) if i not in chosen)
        partial = self._silent_timeout is not None
        for i, s in enumerate(self._streams):
            if i not in chosen:
                s.left_out += 1
            if i not in chosen or partial:
                # Set stamps only grow: a later set may lack any stream, so none of its
                # messages may be stamped at or before this set.
                s.floor = stamp if s.floor is None else max(s.floor, stamp)
                while partial and s.queue and s.queue[0][0] <= stamp:
                    s.queue.popleft()
                    s.dropped_unmatched += 1
        self._pivot = None
        self._sets += 1
        if missing:
            self._partial += 1
        return SyncedSet(stamp_ns=stamp, messages=tuple(messages), missing=missing)
