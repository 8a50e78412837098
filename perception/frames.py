"""Frames: the one interface every source yields, and the checks every frame passes.

A source yields :class:`RawFrame` (time stamp, encoded bytes or a BGR array, receipt time).
:class:`FrameMonitor` turns each into a :class:`Frame`: decoded at the working resolution
and classified. Nothing here raises on a bad frame; the status says what went wrong:

- ``ok``: decoded, right size, on time.
- ``dropped``: decoded, but frames are missing before it (stamp gap > 1.5 periods).
- ``stale``: decoded, but it arrived more than ``stale_s`` after its stamp (live sources).
- ``undecodable``: not an image (bad bytes, truncated JPEG/PNG, empty read).
- ``wrong_size``: decoded, but not the configured width x height x 3.
- ``out_of_order``: its stamp is not after the last accepted frame's (repeat or reorder).

JPEG checks: the byte stream must start with SOI, its header segments must chain with
consistent lengths up to the scan, and it must end with EOI (a truncated file otherwise
decodes into a half-grey image without any error from OpenCV). Corruption inside the
entropy-coded scan data itself cannot be told from image content and is not detected.
"""

from __future__ import annotations

import math
import queue
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, Union

import cv2
import numpy as np
from numpy.typing import NDArray

from go2_safety.errors import InputError

Payload = Union[bytes, bytearray, memoryview, NDArray[np.uint8]]
_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}


class FrameStatus(str, Enum):
    OK = "ok"
    DROPPED = "dropped"
    STALE = "stale"
    UNDECODABLE = "undecodable"
    WRONG_SIZE = "wrong_size"
    OUT_OF_ORDER = "out_of_order"


@dataclass(frozen=True)
class RawFrame:
    """What a source yields.

    Attributes:
        stamp: capture time [s]; live sources: this host's monotonic clock (``time.monotonic``,
            foreign stamps mapped through a measured offset, see ``perception.sources.clock``).
        payload: encoded image bytes (JPEG/PNG) or a BGR uint8 (H, W, 3) array.
        received: receipt time [s] on the same clock as ``stamp`` (live sources), or None.
        wall: wall-clock (Unix) capture time [s] for recordings, or None.
    """

    stamp: float
    payload: Payload
    received: float | None = None
    wall: float | None = None


@dataclass(frozen=True)
class Frame:
    """A checked frame.

    Attributes:
        stamp: capture time [s].
        image: BGR uint8 (H / scale, W / scale, 3) at the working resolution, or None when
            the frame could not be used.
        status: see the module docstring.
        dropped: frames estimated missing before this one [-].
        detail: one line saying what was wrong (empty when ok).
    """

    stamp: float
    image: NDArray[np.uint8] | None
    status: FrameStatus
    dropped: int = 0
    detail: str = ""

    @property
    def usable(self) -> bool:
        """An image is there to process (ok, dropped or stale)."""
        return self.image is not None

    @property
    def gap(self) -> bool:
        """Anything but a clean, on-time successor of the last frame."""
        return self.status is not FrameStatus.OK


class FrameSource(Protocol):
    """A source of camera frames: iterate to get :class:`RawFrame` until it ends."""

    def __iter__(self) -> Iterator[RawFrame]: ...

    def close(self) -> None: ...


def put_newest(q: queue.Queue, item) -> None:
    """Put ``item`` into a bounded queue, dropping its oldest items while it is full: the newest
    frame matters (a live source's consumer that falls behind skips frames, never lags)."""
    while True:
        try:
            q.put_nowait(item)
            return
        except queue.Full:
            try:
                q.get_nowait()
            except queue.Empty:
                pass


def jpeg_problem(data: bytes | memoryview) -> str:
    """Why ``data`` is not a complete JPEG stream ("" when its structure is intact)."""
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return "no JPEG start-of-image marker"
    end = n
    while end > 2 and data[end - 1] == 0:  # tolerate zero padding after EOI
        end -= 1
    if data[end - 2] != 0xFF or data[end - 1] != 0xD9:
        return "JPEG truncated (no end-of-image marker)"
    i = 2
    while i + 4 <= n:
        if data[i] != 0xFF:
            return f"JPEG header corrupted at byte {i}"
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            i += 2
            continue
        (length,) = struct.unpack_from(">H", data, i + 2)
        if length < 2 or i + 2 + length > n:
            return f"JPEG segment at byte {i} runs past the end"
        if marker == 0xDA:  # start of scan: header checked
            return ""
        i += 2 + length
    return "JPEG has no scan"


def _png_problem(data: bytes | memoryview) -> str:
    return "" if bytes(data[-8:-4]) == b"IEND" else "PNG truncated (no IEND chunk)"


class FrameMonitor:
    """Decodes and checks frames of one camera.

    Args:
        width, height: expected full-resolution size [px].
        fps: nominal frame rate [1/s] (gap detection).
        stale_s: receipt delay beyond which a frame is stale [s].
        scale: working-resolution divisor (1, 2, 4 or 8); JPEGs are decoded directly at
            the reduced size (libjpeg DCT scaling, ~3x faster than full decode at 2).
    """

    def __init__(self, width: int, height: int, fps: float, stale_s: float, scale: int = 1) -> None:
        if scale not in _REDUCED:
            raise InputError(f"scale must be one of {sorted(_REDUCED)}, got {scale}")
        self.width, self.height, self.fps, self.stale_s, self.scale = width, height, fps, stale_s, scale
        self.work_shape = (math.ceil(height / scale), math.ceil(width / scale))
        self.last_stamp: float | None = None

    def check(self, stamp: float, payload: Payload, received: float | None = None) -> Frame:
        """Classify and decode one frame (never raises on bad content)."""
        stamp = float(stamp)
        if not math.isfinite(stamp):
            return Frame(stamp, None, FrameStatus.OUT_OF_ORDER, 0, "time stamp is not finite")
        if self.last_stamp is not None and stamp <= self.last_stamp:
            return Frame(stamp, None, FrameStatus.OUT_OF_ORDER, 0,
                         f"stamp {stamp:.6f} s is not after the last frame's {self.last_stamp:.6f} s")
        image, status, detail = self._decode(payload)
        if image is None:
            return Frame(stamp, None, status, 0, detail)
        dropped = 0
        if self.last_stamp is not None:
            periods = (stamp - self.last_stamp) * self.fps
            if periods > 1.5:
                dropped = int(round(periods)) - 1
        self.last_stamp = stamp
        if received is not None and received - stamp > self.stale_s:
            return Frame(stamp, image, FrameStatus.STALE, dropped,
                         f"frame arrived {received - stamp:.3f} s after capture (limit {self.stale_s} s)")
        if dropped:
            return Frame(stamp, image, FrameStatus.DROPPED, dropped, f"{dropped} frame(s) missing before this one")
        return Frame(stamp, image, FrameStatus.OK)

    def _decode(self, payload: Payload) -> tuple[NDArray[np.uint8] | None, FrameStatus, str]:
        if isinstance(payload, np.ndarray):
            return self._from_array(payload)
        try:
            data = memoryview(payload).cast("B")
        except TypeError:
            return None, FrameStatus.UNDECODABLE, f"payload of type {type(payload).__name__} is not an image"
        if len(data) >= 8 and bytes(data[:8]) == b"\x89PNG\r\n\x1a\n":
            problem = _png_problem(data)
            flag = cv2.IMREAD_COLOR
        else:
            problem = jpeg_problem(data)
            flag = _REDUCED[self.scale]
        if problem:
            return None, FrameStatus.UNDECODABLE, problem
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
        if img is None:
            return None, FrameStatus.UNDECODABLE, "OpenCV could not decode the image"
        if flag == cv2.IMREAD_COLOR:
            return self._from_array(img)
        if img.shape[:2] != self.work_shape:
            return None, FrameStatus.WRONG_SIZE, self._size_detail(img.shape[1] * self.scale, img.shape[0] * self.scale)
        return img, FrameStatus.OK, ""

    def _from_array(self, img: NDArray) -> tuple[NDArray[np.uint8] | None, FrameStatus, str]:
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            return None, FrameStatus.WRONG_SIZE, f"expected a BGR uint8 (H, W, 3) image, got {img.dtype} {img.shape}"
        if img.shape[:2] != (self.height, self.width):
            return None, FrameStatus.WRONG_SIZE, self._size_detail(img.shape[1], img.shape[0])
        if self.scale > 1:
            img = cv2.resize(img, self.work_shape[::-1], interpolation=cv2.INTER_AREA)
        return img, FrameStatus.OK, ""

    def _size_detail(self, w: int, h: int) -> str:
        return (f"image is {w}x{h} px, camera.width x camera.height is {self.width}x{self.height}: "
                "fix the config or the camera mode")
