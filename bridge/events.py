"""Fault events: every stop, re-arm, rejected message and source loss, as one record type.

An :class:`Event` is what the guard publishes on ``<guard.prefix>/events``, what the
planner adds for its own sources (camera loss), and what ``go2-safety run`` writes to the
MCAP ``/events`` channel (schema ``go2_safety.Event``, JSON). Times: ``t`` [s] on the
emitting host's monotonic clock, ``wall`` [s] Unix time (for recordings).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

log = logging.getLogger(__name__)

#: Event kinds.
KINDS = ("stop", "rearm", "rearm_refused", "resume", "rejected", "source_lost", "source_back", "peer_lost", "peer_back",
         "fault_injected")


@dataclass(frozen=True, slots=True)
class Event:
    """kind (see :data:`KINDS`), a stable reason code, a one-line message, where it came from,
    t [s] monotonic and wall [s] Unix time at the emitter, and for ``rejected`` the running
    count of that reason."""

    kind: str
    reason: str
    message: str
    origin: str
    t: float
    wall: float
    count: int = 0

    def to_json(self) -> dict:
        return asdict(self)

    def encode(self) -> bytes:
        return json.dumps(self.to_json(), separators=(",", ":")).encode()

    @classmethod
    def decode(cls, data: bytes) -> "Event":
        """Parse an event; :class:`ValueError` on anything that is not one."""
        d = json.loads(bytes(data))
        if not isinstance(d, dict):
            raise ValueError("an event must be a JSON object")
        try:
            ev = cls(kind=str(d["kind"]), reason=str(d["reason"]), message=str(d["message"]),
                     origin=str(d["origin"]), t=float(d["t"]), wall=float(d["wall"]), count=int(d.get("count", 0)))
        except (KeyError, TypeError) as err:
            raise ValueError(f"not an event: {err}") from None
        return ev


class EventLog:
    """Thread-safe list of the newest events with listeners; ``rejected`` counts per reason.

    Rejections are logged on the 1st, 10th, 100th, then every 1000th occurrence of a reason
    (a flood of bad messages must not flood the log); every one becomes an event.
    """

    def __init__(self, origin: str, clock: Callable[[], float] = time.monotonic, maxlen: int = 10000) -> None:
        self.origin = origin
        self.clock = clock
        self.events: deque[Event] = deque(maxlen=maxlen)
        self.rejected: Counter[str] = Counter()
        self._listeners: list[Callable[[Event], None]] = []
        self._lock = threading.Lock()

    def add_listener(self, fn: Callable[[Event], None]) -> None:
        self._listeners.append(fn)

    def emit(self, kind: str, reason: str, message: str, *, t: float | None = None, count: int = 0) -> Event:
        ev = Event(kind, reason, message, self.origin, self.clock() if t is None else float(t), time.time(), count)
        self.add(ev)
        return ev

    def add(self, ev: Event) -> None:
        with self._lock:
            self.events.append(ev)
        for fn in list(self._listeners):
            try:
                fn(ev)
            except Exception:  # a listener (recorder, publisher) must never take the guard down
                log.exception("event listener failed on %s", ev)

    def reject(self, reason: str, message: str, *, t: float | None = None) -> Event:
        """Count a rejected message under ``reason`` and emit its event."""
        with self._lock:
            self.rejected[reason] += 1
            n = self.rejected[reason]
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("%s: rejected (%s, #%d): %s", self.origin, reason, n, message)
        return self.emit("rejected", reason, message, t=t, count=n)

    def of_kind(self, kind: str) -> list[Event]:
        with self._lock:
            return [e for e in self.events if e.kind == kind]
