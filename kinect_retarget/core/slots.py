"""Which tracked body drives which performer slot (docs/DESIGN.md#several-performers): stable by tracking id, left to right.

A Kinect v2 tracks up to six bodies and hands each a tracking id that stays
the same while the body is in view. Each id is bound to one performer slot
(an armature and its settings). The rules:

* a body already bound keeps its slot for as long as it is seen;
* a new body takes the free slot nearest its rank in left-to-right order, so
  two people walking in side by side land on slots 0 and 1 in the order the
  animator sees them;
* a body that vanishes holds its slot (the rig keeps its last pose) for
  ``release_after`` seconds; coming back in time rebinds it, otherwise the
  slot is released for the next newcomer.

"Left to right" is along Blender world +X, the front view's screen left to
right (Kinect camera −x, see ``core.coords``); callers pass that coordinate.
No bpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

from ..errors import ConfigError

MAX_SLOTS = 6
DEFAULT_RELEASE_AFTER = 1.5  # seconds a lost body holds its slot


@dataclass
class SlotState:
    """One slot's binding: ``body_id`` (None when free), when it was last seen (s) and whether it is live."""

    body_id: str | None = None
    last_seen: float = -math.inf
    live: bool = False

    @property
    def free(self) -> bool:
        return self.body_id is None

    @property
    def holding(self) -> bool:
        """Bound to a body that was not in the latest frame (the rig keeps its last pose)."""
        return self.body_id is not None and not self.live


@dataclass
class SlotUpdate:
    """What one ``SlotBinder.update`` changed; slots are indices, bodies tracking ids."""

    live: dict[int, str] = field(default_factory=dict)
    bound: dict[int, str] = field(default_factory=dict)
    released: dict[int, str] = field(default_factory=dict)
    unbound_bodies: list[str] = field(default_factory=list)


class SlotBinder:
    """Binds tracking ids to ``n_slots`` performer slots.

    ``update(now, bodies)`` takes the clock in seconds (any monotonic clock: the
    take's ``t`` or ``time.monotonic()``) and the bodies of one frame as
    ``(tracking id, lateral position)`` pairs, the lateral position in metres
    along world +X (screen left → right in the front view).

    >>> b = SlotBinder(3)
    >>> u = b.update(0.0, [("7", 0.4), ("9", -0.5)])
    >>> b.body_ids()
    ['9', '7', None]
    """

    def __init__(self, n_slots: int = MAX_SLOTS, *, release_after: float = DEFAULT_RELEASE_AFTER):
        self.release_after = _check_release(release_after)
        self._slots: list[SlotState] = []
        self._last_now = -math.inf
        self.resize(n_slots)

    # ------------------------------------------------------------ set-up

    def resize(self, n_slots: int) -> None:
        """Use ``n_slots`` slots (1…6); bodies on removed slots become unbound."""
        if not isinstance(n_slots, int) or not 0 <= n_slots <= MAX_SLOTS:
            raise ConfigError(f"performer slots must be 0…{MAX_SLOTS}, got {n_slots!r}")
        del self._slots[n_slots:]
        while len(self._slots) < n_slots:
            self._slots.append(SlotState())

    def reset(self) -> None:
        """Free every slot (a new capture starts)."""
        self._slots = [SlotState() for _ in self._slots]
        self._last_now = -math.inf

    @property
    def n_slots(self) -> int:
        return len(self._slots)

    def __getitem__(self, slot: int) -> SlotState:
        return self._slots[slot]

    def body_ids(self) -> list[str | None]:
        """The tracking id bound to each slot, None for a free slot."""
        return [s.body_id for s in self._slots]

    def slot_of(self, body_id: str) -> int | None:
        for i, s in enumerate(self._slots):
            if s.body_id == body_id:
                return i
        return None

    def to_meta(self) -> dict:
        """The bindings as JSON for a take's ``meta`` (slot index as a string → tracking id)."""
        return {str(i): s.body_id for i, s in enumerate(self._slots) if s.body_id is not None}

    # ------------------------------------------------------------ per frame

    def update(self, now: float, bodies: Sequence[tuple[str, float]]) -> SlotUpdate:
        """Bind the bodies of one frame; returns which slots are live, newly bound and released."""
        now = float(now)
        if not math.isfinite(now):
            raise ConfigError(f"slot binder: the clock must be finite, got {now}")
        if now < self._last_now:
            # The clock went back (a looping replay): count hold times from here.
            for s in self._slots:
                if s.body_id is not None:
                    s.last_seen = now
        self._last_now = now
        out = SlotUpdate()
        seen = {str(bid): (x if math.isfinite(x) else 0.0) for bid, x in bodies}
        for s in self._slots:
            s.live = False
        newcomers = []
        for bid in seen:
            slot = self.slot_of(bid)
            if slot is None:
                newcomers.append(bid)
            else:
                self._mark_live(slot, now, out)
        self._release_lost(now, out)
        if newcomers:
            self._bind_newcomers(newcomers, seen, now, out)
        return out

    def _mark_live(self, slot: int, now: float, out: SlotUpdate) -> None:
        s = self._slots[slot]
        s.last_seen, s.live = now, True
        out.live[slot] = s.body_id

    def _release_lost(self, now: float, out: SlotUpdate) -> None:
        for i, s in enumerate(self._slots):
            if s.body_id is not None and not s.live and now - s.last_seen > self.release_after:
                out.released[i] = s.body_id
                self._slots[i] = SlotState()

    def _bind_newcomers(self, newcomers: list[str], seen: dict[str, float], now: float, out: SlotUpdate) -> None:
        # Rank among every body in view, left to right: the rank is the slot each would like.
        order = sorted(seen, key=lambda b: (seen[b], b))
        rank = {b: r for r, b in enumerate(order)}
        for bid in sorted(newcomers, key=lambda b: rank[b]):
            free = [i for i, s in enumerate(self._slots) if s.free]
            if not free:
                out.unbound_bodies.append(bid)
                continue
            want = min(rank[bid], self.n_slots - 1)
            slot = min(free, key=lambda i: (abs(i - want), i))
            self._slots[slot] = SlotState(body_id=bid, last_seen=now, live=False)
            self._mark_live(slot, now, out)
            out.bound[slot] = bid


def _check_release(seconds: float) -> float:
    seconds = float(seconds)
    if not math.isfinite(seconds) or seconds < 0:
        raise ConfigError(f"slot release timeout must be a non-negative number of seconds, got {seconds}")
    return seconds


__all__ = ["MAX_SLOTS", "DEFAULT_RELEASE_AFTER", "SlotState", "SlotUpdate", "SlotBinder"]
