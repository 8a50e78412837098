"""MCAP recorder: Foxglove protobuf channels plus JSON channels, small chunks, summary always written.

Usage::

    with Recorder("run.mcap") as rec:
        rec.write_image("/camera/image", t, jpeg_bytes)
        rec.write_pose("/robot/pose", t, x, y, yaw)
        rec.write_json("/planner/diagnostics", t, {"h": 0.4, "alpha": 0.8, ...},
                       schema="go2_safety.PlannerDiagnostics")

Stamps are seconds in the recorder's clock (simulation time, or Unix time on the robot);
the MCAP log time is the stamp in nanoseconds. Messages are written to chunks of at most
``chunk_size`` bytes (before compression); leaving the ``with`` block, also by an exception,
writes the summary and footer. Finished chunks go straight to the operating system (no
user-space buffer), and a flusher thread closes the open chunk whenever it holds messages
older than ``flush_interval_s``: a killed process (kill -9) loses at most about that much
(plus one check period, ``flush_interval_s / 4``). ``go2-safety recording recover`` turns
such a file into an indexed one (:mod:`go2_safety.recording.recover`).

``live``: a :class:`go2_safety.liveview.LiveView` (or anything with ``advertise(spec)`` and
``offer(topic, data)``) gets every channel's schema record and every message's bytes as
written to the file; with ``path=None`` nothing is written to disk and only the live view is
fed, and a message whose channel the live view does not want (``live.wants(topic)`` False: no
client subscribes, or throttled) is not even built. Why this writer and not the Foxglove SDK's:
``go2_safety/recording/README.md``.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import build_file_descriptor_set

from go2_safety import __version__
from go2_safety.config.recording import RecordingConfig
from go2_safety.errors import InputError, RecordingError
from go2_safety.liveview.server import ChannelSpec
from go2_safety.recording import messages as m

log = logging.getLogger(__name__)

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class Recorder:
    """Writes one MCAP file (and/or feeds a live view). Use as a context manager (or call :meth:`close`)."""

    def __init__(self, path: str | Path | None, chunk_size: int = 256 * 1024, compression: str = "zstd",
                 metadata: dict[str, str] | None = None, *, live: Any = None, flush_interval_s: float = 0.2) -> None:
        if compression not in _COMPRESSION:
            raise InputError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        if chunk_size < 1024:
            raise InputError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        if not flush_interval_s > 0:
            raise InputError(f"flush_interval_s must be > 0 s, got {flush_interval_s}")
        if path is None and live is None:
            raise InputError("a recorder needs a file path or a live view")
        self.path = None if path is None else Path(path)
        self.live = live
        self._writer: McapWriter | None = None
        self._file = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = _UnbufferedFile(open(self.path, "wb"))  # noqa: SIM115 (closed in close())
            self._writer = McapWriter(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
            self._writer.start(profile="", library=f"go2-safety {__version__}")
        self._schemas: dict[str, tuple[int, str, bytes]] = {}  # name -> (id, encoding, data)
        self._channels: dict[str, tuple[int, str, str]] = {}  # topic -> (id, schema name, encoding)
        self._counts: dict[str, int] = {}
        self._closed = False
        self._lock = threading.Lock()
        self._unflushed_since: float | None = None  # monotonic time of the oldest message not yet on disk
        self.flush_interval_s = float(flush_interval_s)
        if metadata and self._writer is not None:
            self._writer.add_metadata("go2_safety", {str(k): str(v) for k, v in metadata.items()})
        self._stop = threading.Event()
        self._flusher = None
        if self._writer is not None:
            self._flusher = threading.Thread(target=self._flush_loop, name=f"mcap-flush-{self.path.name}", daemon=True)
            self._flusher.start()

    @classmethod
    def from_config(cls, cfg: RecordingConfig, name: str, metadata: dict[str, str] | None = None,
                    live: Any = None) -> "Recorder":
        """A recorder writing ``cfg.out_dir / name`` with the configured chunk size, compression and flush interval."""
        return cls(Path(cfg.out_dir) / name, cfg.chunk_size, cfg.compression, metadata, live=live,
                   flush_interval_s=cfg.flush_interval_s)

    # --- channels --------------------------------------------------------------------
    def _channel(self, topic: str, schema_name: str, encoding: str, schema: Callable[[], tuple[str, bytes]]) -> int:
        if self._closed:
            raise RecordingError(f"{self.path}: recorder is closed; cannot write to {topic!r}")
        ch = self._channels.get(topic)
        if ch is not None:
            if (ch[1], ch[2]) != (schema_name, encoding):
                raise RecordingError(f"channel {topic!r} was opened as {ch[1]} ({ch[2]}); cannot write a {schema_name} ({encoding})")
            return ch[0]
        with self._lock:  # the flusher may be closing the chunk these records go into
            if schema_name not in self._schemas:
                sc_encoding, sc_data = schema()
                sid = 0 if self._writer is None else self._writer.register_schema(
                    name=schema_name, encoding=sc_encoding, data=sc_data)
                self._schemas[schema_name] = (sid, sc_encoding, sc_data)
            sid, sc_encoding, sc_data = self._schemas[schema_name]
            cid = len(self._channels) + 1 if self._writer is None else self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=sid)
        self._channels[topic] = (cid, schema_name, encoding)
        if self.live is not None:
            self.live.advertise(ChannelSpec(topic, schema_name, sc_encoding, sc_data, encoding))
        return cid

    def wants(self, topic: str) -> bool:
        """False only without a file when the live view does not want ``topic`` now (nothing to build)."""
        if self._writer is not None or topic not in self._channels:
            return True
        wants = getattr(self.live, "wants", None)
        return wants is None or wants(topic)

    def write_protobuf(self, topic: str, stamp: float, message: Any) -> None:
        """Write any protobuf message; its full type name is the schema name."""
        if not self.wants(topic):
            return
        cls = type(message)
        cid = self._channel(topic, cls.DESCRIPTOR.full_name, MessageEncoding.Protobuf,
                            lambda: (SchemaEncoding.Protobuf, build_file_descriptor_set(cls).SerializeToString()))
        self._add(topic, cid, stamp, message.SerializeToString())

    def write_json(self, topic: str, stamp: float, obj: dict[str, Any], schema: str = m.GENERIC_JSON_SCHEMA) -> None:
        """Write a JSON object; ``schema`` names one of ``messages.JSON_SCHEMAS`` (checked) or the generic object schema."""
        if not self.wants(topic):
            return
        m.check_json(topic, schema, obj)
        body = m.JSON_SCHEMAS.get(schema, {"type": "object", "title": schema})

        cid = self._channel(topic, schema, MessageEncoding.JSON,
                            lambda: (SchemaEncoding.JSONSchema, json.dumps(body).encode()))
        try:
            data = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_json_default).encode()
        except (TypeError, ValueError) as err:
            raise RecordingError(f"channel {topic!r}: message is not JSON-serialisable ({err})") from None
        self._add(topic, cid, stamp, data)

    def _add(self, topic: str, cid: int, stamp: float, data: bytes) -> None:
        t = m.to_ns(stamp)
        seq = self._counts.get(topic, 0)
        if self._writer is not None:
            with self._lock:
                self._writer.add_message(channel_id=cid, log_time=t, publish_time=t, data=data, sequence=seq)
                if self._unflushed_since is None:
                    self._unflushed_since = time.monotonic()
        self._counts[topic] = seq + 1
        if self.live is not None:
            self.live.offer(topic, data)

    # --- typed helpers ---------------------------------------------------------------
    def write_image(self, topic: str, stamp: float, data: bytes, fmt: str = "jpeg", frame_id: str = "camera") -> None:
        """Compressed camera frame (jpeg/png/webp bytes, checked against ``fmt``) as foxglove.CompressedImage."""
        if not self.wants(topic):
            return
        ch = self._channels.get(topic)
        if ch is None or ch[1] == "foxglove.CompressedImage":  # else write_protobuf names the type clash
            m.check_image_bytes(topic, data, fmt)
        self.write_protobuf(topic, stamp, m.compressed_image(stamp, data, fmt, frame_id))

    def write_raw_image(self, topic: str, stamp: float, image: np.ndarray, frame_id: str = "camera") -> None:
        """Uncompressed uint8 image (mono8 / bgr8 / bgra8) as foxglove.RawImage."""
        if not self.wants(topic):
            return
        self.write_protobuf(topic, stamp, m.raw_image(stamp, image, frame_id))

    def write_pose(self, topic: str, stamp: float, x: float, y: float, yaw: float, frame_id: str = "world") -> None:
        """Planar pose (x, y [m], yaw [rad]) as foxglove.PoseInFrame."""
        if not self.wants(topic):
            return
        self.write_protobuf(topic, stamp, m.pose_in_frame(stamp, x, y, yaw, frame_id))

    def write_grid(self, topic: str, stamp: float, array: np.ndarray, origin: tuple[float, float], resolution: float,
                   field: str = "value", frame_id: str = "world") -> None:
        """2-D grid (rows, cols; row 0 = largest y), lower-left corner origin [m], cell size [m] as foxglove.Grid."""
        if not self.wants(topic):
            return
        self.write_protobuf(topic, stamp, m.grid(stamp, array, origin, resolution, field, frame_id))

    def write_scene(self, topic: str, stamp: float, items: Sequence[m.Sphere | m.Spheres | m.Box | m.Polyline],
                    frame_id: str = "world") -> None:
        """Spheres, boxes and polylines as one foxglove.SceneUpdate."""
        if not self.wants(topic):
            return
        self.write_protobuf(topic, stamp, m.scene_update(stamp, items, frame_id))

    def write_image_annotations(self, topic: str, stamp: float, items: Sequence[m.ImageCircle | m.ImageLine]) -> None:
        """Circles and line strips in image pixels as foxglove.ImageAnnotations (overlays in Foxglove's Image panel)."""
        if not self.wants(topic):
            return
        self.write_protobuf(topic, stamp, m.image_annotations(stamp, items))

    # --- lifetime --------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open chunk now and hand everything written so far to the operating system."""
        if not self._closed and self._writer is not None:
            with self._lock:
                self._writer.flush()
                self._unflushed_since = None

    def _flush_loop(self) -> None:
        """Flusher thread: close the open chunk once its oldest message is ``flush_interval_s`` old."""
        period = self.flush_interval_s / 4
        while not self._stop.wait(period):
            since = self._unflushed_since
            if since is not None and time.monotonic() - since >= self.flush_interval_s - period:
                try:
                    self.flush()
                except Exception as err:  # noqa: BLE001 - a full disk must not kill the thread silently
                    log.error("%s: flushing failed: %s", self.path, err)
                    return

    @property
    def message_counts(self) -> dict[str, int]:
        return dict(self._counts)

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; idempotent."""
        if self._closed:
            return
        self._stop.set()
        if self._flusher is not None:
            self._flusher.join()
        self._closed = True
        if self._writer is None:
            return
        try:
            with self._lock:
                self._writer.finish()
        finally:
            self._file.close()
        log.info("recorded %s: %s", self.path, self._counts)

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _UnbufferedFile:
    """A binary file whose every write is flushed: the mcap writer only writes whole records (chunks)."""

    def __init__(self, f: Any) -> None:
        self._f = f

    def write(self, data: bytes) -> int:
        n = self._f.write(data)
        self._f.flush()
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")
