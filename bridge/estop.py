"""CAN e-stop: a heartbeat frame from an e-stop device, watched with python-can.

The device sends ``arbitration_id`` every ``period_s``; bit ``pressed_bit`` of byte
``pressed_byte`` is set while the button is pressed. Pressed, or no heartbeat for
``timeout_s`` (also before the first one), latches the e-stop until :meth:`reset`, which
an operator calls and which refuses while the button is pressed or the heartbeat is gone.
``on_trip(reason)`` runs on the CAN thread the moment a pressed frame arrives, so the link
can send Damp at once instead of at its next tick; ``trips`` counts latches.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import can

from bridge.clock import Clock
from go2_safety.config.bridge import EStopConfig
from go2_safety.errors import BridgeError

log = logging.getLogger(__name__)


class CanEStop:
    def __init__(self, cfg: EStopConfig, clock: Clock, on_trip: Callable[[str], None] | None = None) -> None:
        self.cfg = cfg
        self.clock = clock
        self.on_trip = on_trip
        self._lock = threading.Lock()
        self._latched: str | None = None
        self._last_beat: float | None = None
        self._pressed = False
        self._started = clock.now()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bus: can.BusABC | None = None
        self.frames = 0
        self.trips = 0  # latches so far: a new latch is a new stop even if the last one just ended

    def start(self) -> "CanEStop":
        try:
            self.bus = can.Bus(interface=self.cfg.interface, channel=self.cfg.channel)
        except (can.CanError, OSError, ValueError, ImportError) as err:
            raise BridgeError(
                f"e-stop: cannot open CAN bus {self.cfg.interface}:{self.cfg.channel} ({err}); "
                "check bridge.estop.interface/channel (and `ip link set can0 up`)"
            ) from None
        self._started = self.clock.now()
        self._thread = threading.Thread(target=self._run, name="can-estop", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except can.CanError as err:
                self._latch(f"e-stop CAN bus error: {err}")
                return
            if msg is not None:
                self.on_frame(msg)

    def on_frame(self, msg: can.Message) -> None:
        """Handle one CAN frame (called by the reader thread)."""
        if msg.arbitration_id != self.cfg.arbitration_id or msg.is_error_frame:
            return
        data = bytes(msg.data)
        pressed = len(data) <= self.cfg.pressed_byte or bool(data[self.cfg.pressed_byte] >> self.cfg.pressed_bit & 1)
        with self._lock:
            self.frames += 1
            self._last_beat = self.clock.now()
            self._pressed = pressed
        if pressed:
            self._latch("e-stop pressed" if len(data) > self.cfg.pressed_byte else "e-stop frame too short")

    @property
    def pressed(self) -> bool:
        """Whether the last heartbeat frame had the pressed bit set."""
        with self._lock:
            return self._pressed

    def _latch(self, reason: str, notify: bool = True) -> None:
        with self._lock:
            if self._latched is not None:
                return
            self._latched = reason
            self.trips += 1
        log.error("E-STOP latched: %s", reason)
        if notify and self.on_trip is not None:
            self.on_trip(reason)

    def check(self, now: float) -> str | None:
        """The latched reason (latching a lost heartbeat first), or None."""
        with self._lock:
            since = self._last_beat if self._last_beat is not None else self._started
            latched = self._latched
        if latched is None and now - since > self.cfg.timeout_s:
            msg = f"e-stop heartbeat lost (none for {now - since:.3f} s > timeout_s = {self.cfg.timeout_s} s)"
            self._latch(msg, notify=False)  # the caller (the link's tick) acts on the return value
        with self._lock:
            return self._latched

    def reset(self) -> None:
        """Operator reset: clears the latch if the button is released and the heartbeat is fresh."""
        now = self.clock.now()
        with self._lock:
            if self._pressed:
                raise BridgeError("e-stop reset refused: the e-stop is still pressed; release it first")
            if self._last_beat is None or now - self._last_beat > self.cfg.timeout_s:
                raise BridgeError("e-stop reset refused: no fresh heartbeat from the e-stop device")
            was, self._latched = self._latched, None
        log.warning("e-stop reset by operator (was: %s)", was)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
