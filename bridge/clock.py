"""Injectable clocks: real time for live use, a manual clock for lock-stepped runs."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol


def wait_for(cond: Callable[[], bool], timeout: float, poll: float = 0.002) -> bool:
    """Poll ``cond()`` until it is true or ``timeout`` [s] of real time passes; returns its last value."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll)
    return True


class Clock(Protocol):
    def now(self) -> float:
        """Current time [s] (monotonic; the origin is arbitrary)."""
        ...


class MonotonicClock:
    """``time.monotonic()``."""

    def now(self) -> float:
        return time.monotonic()


class ManualClock:
    """A clock that only moves when :meth:`advance` or :meth:`set` is called (thread-safe)."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"ManualClock.advance: dt must be >= 0 s, got {dt}")
        with self._lock:
            self._t += dt
            return self._t

    def set(self, t: float) -> None:
        with self._lock:
            self._t = float(t)
