"""Zenoh image subscriber.

Each sample's payload is a ``foxglove.CompressedImage`` protobuf (the recordings' schema;
stamp from its ``timestamp``) or bare JPEG/PNG bytes (stamp: an 8-byte little-endian
float64 attachment [s] if present, else the receipt time). Those stamps are the
publisher's clock (Unix time, maybe on another host): each frame's ``wall`` keeps it for
recordings, and its ``stamp`` is mapped to this host's monotonic clock through the
measured offset of :class:`perception.sources.clock.OffsetEstimator` (no clock sync needed;
``received`` is the monotonic receipt time).
"""

from __future__ import annotations

import queue
import struct
import time
from collections.abc import Iterator

import zenoh
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from bridge.transport import session_config
from go2_safety.config import Config
from go2_safety.errors import BridgeError
from go2_safety.image_messages import compressed_image
from perception.frames import RawFrame, put_newest
from perception.sources.clock import OffsetEstimator

_IMAGE_MAGIC = (b"\xff\xd8", b"\x89PNG")


def encode_compressed_image(stamp: float, data: bytes, fmt: str = "jpeg", frame_id: str = "camera") -> bytes:
    """A serialised ``foxglove.CompressedImage`` (stamp [s], encoded image bytes), as publishers send."""
    return compressed_image(stamp, data, fmt, frame_id).SerializeToString()


def decode_sample(payload: bytes, attachment: bytes | None, received: float) -> RawFrame:
    """RawFrame from one Zenoh sample's bytes (see the module docstring)."""
    if payload[:2] == _IMAGE_MAGIC[0] or payload[:4] == _IMAGE_MAGIC[1]:
        stamp = struct.unpack("<d", attachment)[0] if attachment and len(attachment) == 8 else received
        return RawFrame(stamp, payload, received)
    msg = CompressedImage()
    try:
        msg.ParseFromString(payload)
    except Exception:  # protobuf raises its own DecodeError; any failure = undecodable
        return RawFrame(received, b"", received)
    stamp = msg.timestamp.seconds + msg.timestamp.nanos * 1e-9 if msg.HasField("timestamp") else received
    return RawFrame(stamp, msg.data, received)


class ZenohSource:
    """Frames published on a Zenoh key expression.

    Args:
        key: key expression to subscribe to.
        session: an open session (not closed by :meth:`close`), or None to open one from
            ``config`` (closed by :meth:`close`).
        config: session config used when ``session`` is None, built by
            :func:`bridge.transport.session_config` (the package's one session builder).
        timeout_s: a wait this long without a sample yields an empty payload (a reported
            gap) and keeps waiting; the iteration ends only on :meth:`close`.
        queue_size: samples buffered before the oldest are dropped (reported as dropped
            frames by the monitor's stamp check).
    """

    def __init__(self, key: str, session: zenoh.Session | None = None, config: zenoh.Config | None = None,
                 timeout_s: float = 0.5, queue_size: int = 4) -> None:
        if not key:
            raise BridgeError("camera.uri must name the Zenoh key expression of the image stream")
        self._own = session is None
        if session is None and config is None:
            raise BridgeError("camera: give an open Zenoh session or a session config "
                              "(bridge.transport.session_config) to subscribe with")
        try:
            self._session = zenoh.open(config) if session is None else session
        except zenoh.ZError as err:
            raise BridgeError(f"cannot open a Zenoh session for the camera: {err}") from None
        self._q: queue.Queue[RawFrame] = queue.Queue(maxsize=queue_size)
        self.clock = OffsetEstimator()
        self.timeout_s = timeout_s
        self._closed = False
        self._sub = self._session.declare_subscriber(key, self._on_sample)

    @classmethod
    def from_config(cls, cfg: Config) -> "ZenohSource":
        """Subscribe to ``camera.uri`` on a session built like every other one
        (:func:`bridge.transport.session_config`: the ``bridge`` section's endpoints, TLS,
        access control and endpoint rule)."""
        zc = session_config(cfg.bridge, what="camera")
        return cls(cfg.camera.uri, config=zc, timeout_s=2.0 / cfg.camera.fps + cfg.camera.stale_s)

    def _decode(self, payload: bytes, attachment: bytes | None, received: float) -> RawFrame:
        """One sample -> RawFrame (subclasses decode other payloads)."""
        return decode_sample(payload, attachment, received)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        att = sample.attachment
        rx, wall = time.monotonic(), time.time()
        raw = self._decode(sample.payload.to_bytes(), att.to_bytes() if att is not None else None, wall)
        if raw.payload is not None and len(raw.payload):
            stamp = self.clock.update(raw.stamp, rx) if raw.stamp != wall else rx
            raw = RawFrame(stamp, raw.payload, rx, raw.stamp)
        else:
            raw = RawFrame(rx, b"", rx, wall)
        put_newest(self._q, raw)

    def get(self, timeout_s: float | None = None) -> RawFrame | None:
        """The next frame, or None after ``timeout_s`` (default: the source's timeout)."""
        try:
            return self._q.get(timeout=self.timeout_s if timeout_s is None else timeout_s)
        except queue.Empty:
            return None

    def __iter__(self) -> Iterator[RawFrame]:
        while not self._closed:
            raw = self.get()
            if raw is None:
                if self._closed:
                    return
                now = time.monotonic()
                yield RawFrame(now, b"", now, time.time())
                continue
            yield raw

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._sub.undeclare()
        if self._own:
            self._session.close()
