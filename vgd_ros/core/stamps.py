"""Stamp order of the streams a node consumes: a new message, a stale one, or a restart.

A live source's stamps only grow. A stamp no later than its stream's previous one is a duplicate
or out of order, and is dropped. A source that starts over (a bag played with ``--loop``, a
restarted driver) sends old stamps on purpose, and the node must then reset instead of dropping
everything until time catches up. Three signs of a restart are used:

* a stamp more than ``jump_ns`` before its stream's previous one (the usual case);
* a stamp back at or before the first stamp of its stream's pass, after later ones: a loop of a
  bag shorter than ``jump_ns`` starts over where the pass began (a reordering within the pass
  does not reach back before its first message), and every frame of the new pass counts;
* ``stale_run`` consecutive stale stamps on one stream: a short loop whose first frames were lost
  on the way (best-effort images, a busy graph) comes back less than ``jump_ns`` behind, and
  would otherwise be dropped for a whole pass. Single duplicates or reorderings stay drops.
  A stage fed by one upstream node (sets, grids, frames: already put in order there) takes
  ``stale_run=1``: its first stamp back is a restart.

Each stream is judged by its own stamps: a camera whose clock runs seconds behind the others'
is skewed, not restarting (:meth:`StampOrder.behind_ns` tells the caller, to report it), and
taking its every image for a restart would reset the node on each one.

After a restart, the first stamp of a stream that is more than ``jump_ns`` after the newest of
the new pass, but after that stream's own last stamp of the pass before and at most ``jump_ns``
beyond it, is a message of that pass still on its way (another camera's last image of the loop,
sent before the restart and delivered after it). It is stale, not the next restart: taking it
as new would make the stream's first stamp of the new pass look like a second jump back, and the
reset would drop the first sets of the pass. It is judged against the stream's own stamps so
that a camera whose clock runs seconds ahead of or behind the others' is not taken for one; a
stamp of a short loop's pass before is also later than the newest of the new pass, which tells
it from the stream's first stamp of the new pass. Once a stream has a stamp in the new pass, its
gaps are its own (a forward jump is new).

With ``confirm_jumps`` (several streams of one source, as the cameras of a rig), a single stream
cannot restart the source, nor jump it forward, on its own: a stamp before its stream's previous
one (by any amount: a loop of a short bag comes back less than ``jump_ns``), or more than
``jump_ns`` after it and after every other stream's newest, is HELD. It is taken (the caller
replays the held message, before the current one) when another stream makes the same jump (a
loop of the rig: the restart happens at the second camera's first looped image, nothing lost),
or when its own stream's next stamp goes on from it within ``jump_ns`` while no other stream
went on meanwhile (the source restarted, its other cameras silent). If the other streams went
on, that stream alone stepped back (its clock was stepped): it goes on from its new stamps
(:attr:`StampOrder.rebased`), the others keep theirs, and nothing restarts; its stamps are now
behind the others' (the caller's synchronizer leaves it out while they are behind beyond its
wait), and a later jump back of another stream to its new stamps is the loop of the rig.
Otherwise the held stamp was a bad stamp on one camera (0, an hour ahead, one image out of
order): it is dropped and counted in :attr:`StampOrder.outliers`, and one camera's bad stamp
never resets the node.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["StampOrder", "StampVerdict"]


class StampVerdict(Enum):
    NEW = "new"
    STALE = "stale"
    RESTART = "restart"
    #: A jump of one stream, not yet confirmed (``confirm_jumps`` only): hold the message.
    HELD = "held"


class StampOrder:
    """Classifies each stream's stamps; state is forgotten at every restart.

    Args:
        jump_ns: a stamp this much older than its stream's previous one means a restart.
        stale_run: this many stale stamps in a row on one stream mean a restart.
        confirm_jumps: a jump of one stream waits for a second stream's, or its own next stamp,
            before it is taken (see the module's docstring).
    """

    def __init__(
        self, *, jump_ns: int = 1_000_000_000, stale_run: int = 3, confirm_jumps: bool = False
    ) -> None:
        if jump_ns <= 0 or stale_run < 1:
            raise ValueError(f"need jump_ns > 0 and stale_run >= 1, got {jump_ns}, {stale_run}")
        self.jump_ns = jump_ns
        self.stale_run = stale_run
        self._last: dict[str, int] = {}
        # Each stream's first stamp since the last restart.
        self._first: dict[str, int] = {}
        self._stale: dict[str, int] = {}
        self._newest = -1
        # Each stream's last stamp of the pass before the last restart.
        self._before: dict[str, int] = {}
        self.confirm_jumps = confirm_jumps
        # Held jumps: stream → (stamp, "back" or "ahead", stamps the others took until then).
        self._held: dict[str, tuple[int, str, int]] = {}
        # Stamps taken so far per stream (whether the others went on while a jump was held).
        self._taken: dict[str, int] = {}
        # Streams that went on alone from a jump back since the last restart.
        self._alone: set[str] = set()
        #: Streams whose held stamp the last :meth:`classify` took, in order: the caller
        #: replays their held messages before the current one.
        self.confirmed: list[str] = []
        #: The stream that the last :meth:`classify` found stepped back alone (None: none): it
        #: goes on from its new stamps, the node does not restart.
        self.rebased: str | None = None
        #: Held stamps dropped per stream: no other stamp confirmed their jump.
        self.outliers: dict[str, int] = {}

    @property
    def newest_ns(self) -> int:
        """The newest stamp since the last restart (-1 before any)."""
        return self._newest

    def last_ns(self, stream: str) -> int | None:
        """The stream's last accepted stamp, None before any."""
        return self._last.get(stream)

    def behind_ns(self, stamp_ns: int) -> int:
        """How far ``stamp_ns`` is behind the newest stamp of any stream (0 if it is not)."""
        return max(0, self._newest - stamp_ns)

    def held_ns(self, stream: str) -> int | None:
        """The stream's held stamp, None if none is held."""
        held = self._held.get(stream)
        return None if held is None else held[0]

    def classify(self, stream: str, stamp_ns: int) -> StampVerdict:
        """The verdict on ``stamp_ns`` of ``stream``; NEW and RESTART accept it as the latest."""
        self.confirmed = []
        self.rebased = None
        if self.confirm_jumps and any(s != stream for s in self._last):
            verdict = self._confirm(stream, stamp_ns)
            if verdict is not None:
                return verdict
        return self._classify(stream, stamp_ns)

    def _confirm(self, stream: str, stamp_ns: int) -> StampVerdict | None:
        """The verdict of a jump held or confirmed here; None: classify as usual."""
        held = self._held.pop(stream, None)
        if held is not None:
            held_ns, kind, others_then = held
            goes_on = 0 < stamp_ns - held_ns <= self.jump_ns
            if goes_on and (kind == "ahead" or stamp_ns < self._last[stream]):
                if kind == "back" and self._others_taken(stream) > others_then:
                    return self._step_alone(stream, [held_ns, stamp_ns])
                return self._take_jump(kind, [(stream, held_ns), (stream, stamp_ns)])
            self.outliers[stream] = self.outliers.get(stream, 0) + 1
        kind = self._jump(stream, stamp_ns)
        if kind is None:
            return None
        partner = next(
            (s for s, (t, k, _) in self._held.items()
             if k == kind and abs(t - stamp_ns) <= self.jump_ns),
            None,
        )  # fmt: skip
        if partner is not None:
            partner_ns, _, _ = self._held.pop(partner)
            return self._take_jump(kind, [(partner, partner_ns), (stream, stamp_ns)])
        # A stream that stepped back alone before, to where this one jumps: the rig looped.
        alone = [
            s for s in self._alone if s != stream and abs(self._last[s] - stamp_ns) <= self.jump_ns
        ]
        if kind == "back" and alone:
            gone_on = {s: self._last[s] for s in alone}
            verdict = self._take_jump(kind, [(stream, stamp_ns)])
            for s, t in gone_on.items():
                self._accept(s, t)
            return verdict
        self._held[stream] = (stamp_ns, kind, self._others_taken(stream))
        return StampVerdict.HELD

    def _others_taken(self, stream: str) -> int:
        return sum(n for s, n in self._taken.items() if s != stream)

    def _step_alone(self, stream: str, stamps: list[int]) -> StampVerdict:
        """One stream stepped back while the others went on: it goes on from its new stamps."""
        self._last[stream] = stamps[0]
        self._first[stream] = stamps[0]
        for t in stamps:
            self._accept(stream, t)
        self._alone.add(stream)
        self.confirmed = [stream]
        self.rebased = stream
        return StampVerdict.NEW

    def _jump(self, stream: str, stamp_ns: int) -> str | None:
        last = self._last.get(stream)
        if last is None:
            return None
        if stamp_ns < last:
            return "back"
        others = max((t for s, t in self._last.items() if s != stream), default=-1)
        if stamp_ns - last > self.jump_ns and stamp_ns > others + self.jump_ns:
            return "ahead"
        return None

    def _take_jump(self, kind: str, taken: list[tuple[str, int]]) -> StampVerdict:
        """Accept a confirmed jump: ``taken`` are (stream, stamp) in the order the caller
        replays them; the last is the current message."""
        (first, first_ns), *rest = taken
        if kind == "back":
            self._restart(first, first_ns)
            # Every other stream held back as well started the new pass too.
            for s, (t, k, _) in list(self._held.items()):
                if k == "back":
                    del self._held[s]
                    self._accept(s, t)
                    self.confirmed.append(s)
        else:
            self._accept(first, first_ns)
        if rest:  # first is a held stamp, not the current one
            self.confirmed.insert(0, first)
        for s, t in rest:
            self._accept(s, t)
        return StampVerdict.RESTART if kind == "back" else StampVerdict.NEW

    def _accept(self, stream: str, stamp_ns: int) -> None:
        self._stale[stream] = 0
        self._last[stream] = max(stamp_ns, self._last.get(stream, stamp_ns))
        self._first.setdefault(stream, stamp_ns)
        self._taken[stream] = self._taken.get(stream, 0) + 1
        self._newest = max(self._newest, stamp_ns)

    def _classify(self, stream: str, stamp_ns: int) -> StampVerdict:
        last = self._last.get(stream)
        if last is not None and stamp_ns + self.jump_ns < last:
            return self._restart(stream, stamp_ns)
        first = self._first.get(stream)
        if first is not None and stamp_ns <= first < last:
            return self._restart(stream, stamp_ns)
        before = self._before.get(stream) if last is None else None
        in_flight = before is not None and before < stamp_ns <= before + self.jump_ns
        if in_flight and stamp_ns > self._newest:
            return StampVerdict.STALE  # still in flight from the pass before the restart
        if last is not None and stamp_ns <= last:
            self._stale[stream] = self._stale.get(stream, 0) + 1
            if self._stale[stream] >= self.stale_run and stamp_ns < last:
                return self._restart(stream, stamp_ns)
            return StampVerdict.STALE
        self._accept(stream, stamp_ns)
        return StampVerdict.NEW

    def _restart(self, stream: str, stamp_ns: int) -> StampVerdict:
        self._before = dict(self._last)
        self._last = {}
        self._first = {}
        self._stale = {}
        self._alone = set()
        self._newest = -1
        self._accept(stream, stamp_ns)
        return StampVerdict.RESTART
