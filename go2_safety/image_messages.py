"""Foxglove image messages and MCAP channel picking, shared by the recorder and perception's sources.

``foxglove.CompressedImage`` (JPEG/PNG/WebP bytes) and ``foxglove.RawImage`` (mono8, bgr8,
rgb8, bgra8, rgba8): builders (:func:`compressed_image`, :func:`raw_image`), checks of the
encoded bytes, and :func:`decode_image` to a uint8 array, for protobuf message objects and
for Foxglove-JSON dicts (``timestamp`` = {sec, nsec}, ``data`` base64). :func:`pick_topic`
chooses a channel of any reader that offers ``channels()`` and ``path``
(:class:`go2_safety.recording.RecordingReader`, the ROS bag reader).

This module imports nothing of the project but :mod:`go2_safety.errors`:
:mod:`go2_safety.recording` builds on it, and so does ``perception.sources`` (which may not
import the recorder).
"""

from __future__ import annotations

import base64
import math
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp

from go2_safety.errors import InputError, RecordingError

IMAGE_SCHEMAS = ("foxglove.CompressedImage", "foxglove.RawImage")


# --- time ----------------------------------------------------------------------------
def to_ns(stamp: float) -> int:
    """Seconds -> integer nanoseconds (the MCAP log time). Stamps must be finite and >= 0."""
    if not (isinstance(stamp, (int, float)) and math.isfinite(stamp) and stamp >= 0):
        raise InputError(f"stamp must be a finite time >= 0 in seconds, got {stamp!r}")
    return int(round(stamp * 1e9))


def timestamp(stamp: float) -> Timestamp:
    ns = to_ns(stamp)
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)



# --- builders ------------------------------------------------------------------------
def compressed_image(stamp: float, data: bytes, fmt: str = "jpeg", frame_id: str = "camera") -> CompressedImage:
    return CompressedImage(timestamp=timestamp(stamp), frame_id=frame_id, data=bytes(data), format=fmt)


_RAW_ENCODINGS = {1: "mono8", 3: "bgr8", 4: "bgra8"}


def raw_image(stamp: float, image: np.ndarray, frame_id: str = "camera") -> RawImage:
    """uint8 image (H, W) mono8, (H, W, 3) bgr8 or (H, W, 4) bgra8 -> foxglove.RawImage."""
    img = np.ascontiguousarray(image)
    ch = 1 if img.ndim == 2 else (img.shape[2] if img.ndim == 3 else 0)
    if img.dtype != np.uint8 or ch not in _RAW_ENCODINGS:
        raise InputError(f"raw images must be uint8 (H, W), (H, W, 3) or (H, W, 4), got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    return RawImage(timestamp=timestamp(stamp), frame_id=frame_id, width=w, height=h,
                    encoding=_RAW_ENCODINGS[ch], step=w * ch, data=img.tobytes())


# --- decoders (protobuf objects or Foxglove-JSON dicts) ---------------------------------
def get_field(msg: Any, name: str, default: Any = None) -> Any:
    """``msg.name`` of a protobuf object, ``msg[name]`` of a Foxglove-JSON dict (``default`` when absent)."""
    if isinstance(msg, dict):
        return msg.get(name, default)
    return getattr(msg, name, default)


def data_bytes(value: Any) -> bytes:
    """A ``data`` field as bytes: protobuf bytes, JSON base64 text or a list of byte values."""
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if isinstance(value, str):
        return base64.b64decode(value)
    if isinstance(value, list):
        return bytes(value)
    raise RecordingError(f"image data must be bytes or base64 text, got {type(value).__name__}")


def compressed_image_data(msg: Any) -> tuple[bytes, str]:
    """(encoded image bytes, lower-case format) of a CompressedImage (protobuf object or JSON dict)."""
    return data_bytes(get_field(msg, "data", b"")), str(get_field(msg, "format", "") or "").lower()


#: Leading bytes of each CompressedImage format Foxglove displays (webp: "RIFF" size "WEBP").
IMAGE_MAGIC = {"jpeg": b"\xff\xd8\xff", "jpg": b"\xff\xd8\xff", "png": b"\x89PNG\r\n\x1a\n", "webp": b"RIFF"}


def image_format(data: bytes) -> str | None:
    """'jpeg', 'png' or 'webp' from the leading bytes of an encoded image; None for anything else."""
    head = bytes(data[:12])
    if head.startswith(IMAGE_MAGIC["jpeg"]):
        return "jpeg"
    if head.startswith(IMAGE_MAGIC["png"]):
        return "png"
    if head.startswith(b"RIFF") and head[8:12] == b"WEBP":
        return "webp"
    return None


def check_image_bytes(topic: str, data: bytes, fmt: str) -> None:
    """Raise RecordingError unless ``data`` starts like a ``fmt`` image (jpeg, png or webp).

    Catches a frame wrapped twice (a serialized CompressedImage passed as the image data).
    """
    magic = IMAGE_MAGIC.get(fmt.lower())
    if magic is None:
        raise RecordingError(f"channel {topic!r}: image format {fmt!r} is not one Foxglove shows; use one of "
                             f"{sorted(set(IMAGE_MAGIC) - {'jpg'})}")
    if image_format(data) != ("jpeg" if fmt.lower() == "jpg" else fmt.lower()):
        raise RecordingError(f"channel {topic!r}: the data is not a {fmt} image (it starts {bytes(data[:8]).hex(' ')}); "
                             "pass the encoded image bytes, not a serialized message")


def decode_image(topic: str, schema_name: str, msg: Any) -> np.ndarray:
    """A CompressedImage or RawImage (protobuf or JSON) -> uint8 BGR (H, W, 3) or mono (H, W)."""
    if schema_name == "foxglove.CompressedImage":
        buf = np.frombuffer(data_bytes(get_field(msg, "data", b"")), np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise RecordingError(f"channel {topic!r}: cannot decode the {get_field(msg, 'format', '?')!r} image")
        return img
    if schema_name == "foxglove.RawImage":
        w, h = int(get_field(msg, "width", 0)), int(get_field(msg, "height", 0))
        enc = str(get_field(msg, "encoding", ""))
        data = data_bytes(get_field(msg, "data", b""))
        ch = {"mono8": 1, "8UC1": 1, "bgr8": 3, "rgb8": 3, "8UC3": 3, "bgra8": 4, "rgba8": 4}.get(enc)
        if ch is None:
            raise RecordingError(f"channel {topic!r}: unsupported RawImage encoding {enc!r} (use mono8/bgr8/rgb8/bgra8/rgba8)")
        step = int(get_field(msg, "step", 0)) or w * ch
        if w <= 0 or h <= 0 or len(data) < step * h or step < w * ch:
            raise RecordingError(f"channel {topic!r}: RawImage {w}x{h} {enc} step {step} does not fit {len(data)} bytes")
        img = np.frombuffer(data, np.uint8)[: step * h].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
        if enc == "rgb8":
            img = img[..., ::-1]
        elif enc == "rgba8":
            img = img[..., [2, 1, 0, 3]]
        return np.ascontiguousarray(img[..., 0] if ch == 1 else img)
    raise RecordingError(f"channel {topic!r} has schema {schema_name!r}, expected one of {IMAGE_SCHEMAS}")


def pick_topic(reader, wanted: str, schemas: tuple[str, ...], flag: str, required: bool = True) -> str | None:
    """``wanted`` if the recording has it; else its only topic of one of ``schemas``.

    Several candidates: an error listing them and naming ``flag``; none: an error when
    ``required``, else None."""
    channels = reader.channels()
    if wanted in channels:
        return wanted
    cands = sorted(t for t, c in channels.items() if c.schema_name in schemas)
    if len(cands) == 1:
        return cands[0]
    if len(cands) > 1:
        raise RecordingError(f"{reader.path}: no topic {wanted!r} and several candidates: {', '.join(cands)}; "
                             f"pick one with {flag}")
    if required:
        raise RecordingError(f"{reader.path}: no topic {wanted!r} and none of type {', '.join(schemas)}; "
                             f"topics: {', '.join(sorted(channels)) or 'none'}")
    return None
