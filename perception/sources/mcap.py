"""MCAP replay source: ``foxglove.CompressedImage`` or ``foxglove.RawImage`` channels, or a ROS bag's images.

Reads through a reader passed in (:class:`RecordingReader`: what
:func:`go2_safety.recording.open_recording` returns, with its topic filter, time window,
paced replay and recovery of truncated files); this module does not import the recorder.
Compressed frames are passed on undecoded (the
pipeline decodes them at its working resolution); raw frames as BGR arrays. Stamps are the
message's own ``timestamp`` (capture time) when set, else its log time [s].

A frame whose message cannot be decoded ends nothing: it is yielded with an empty payload
(reported as undecodable). A damaged chunk or a cut file ends the replay after the intact
part; :attr:`McapSource.error` then says what was lost.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from go2_safety.errors import RecordingError
from go2_safety.image_messages import IMAGE_SCHEMAS, decode_image, pick_topic
from perception.frames import RawFrame

log = logging.getLogger(__name__)


class RecordingReader(Protocol):
    """What the source needs of a recording reader (``go2_safety.recording.RecordingReader``, ``RosBagReader``)."""

    path: str | Path
    report: Any  # what recovery lost (None: nothing), shown as text

    def channels(self) -> Mapping[str, Any]: ...  # topic -> info with ``schema_name``

    def messages(self, topics: str, start: float | None, end: float | None, realtime: bool, speed: float,
                 decode: bool = True) -> Iterator[Any]: ...  # records with ``stamp`` [s] and ``data`` bytes


def _stamp(message, log_stamp: float) -> float:
    ts = getattr(message, "timestamp", None)
    if ts is not None and (ts.seconds or ts.nanos):
        return ts.seconds + ts.nanos * 1e-9
    return log_stamp


class McapSource:
    """Frames of one image topic of a recording.

    Args:
        reader: an open recording (:func:`go2_safety.recording.open_recording`).
        topic: image channel (``camera.topic``; a recording with one image channel: that one).
        start, end: replay window [s, log time] (None: all).
        realtime: pace frames at ``speed`` x their recorded rate (default: as fast as read).
    """

    def __init__(self, reader: RecordingReader, topic: str = "/camera/image", start: float | None = None,
                 end: float | None = None, realtime: bool = False, speed: float = 1.0) -> None:
        self.reader = reader
        channels = reader.channels()
        topic = pick_topic(reader, topic, IMAGE_SCHEMAS, "camera.topic")
        self.topic, self.schema = topic, channels[topic].schema_name
        if self.schema not in IMAGE_SCHEMAS:
            raise RecordingError(f"{reader.path}: channel {topic!r} has schema {self.schema!r}, not an image")
        self._window = (start, end, realtime, speed)
        self.error = ""
        self._closed = False

    def __iter__(self) -> Iterator[RawFrame]:
        start, end, realtime, speed = self._window
        it = self.reader.messages(self.topic, start, end, realtime, speed, decode=False)
        decoder = None
        while not self._closed:
            try:
                msg = next(it)
            except StopIteration:
                break
            except RecordingError as err:
                self.error = str(err)
                log.warning("replay of %s stopped: %s", self.reader.path, err)
                break
            try:
                decoder = decoder or (CompressedImage if self.schema == "foxglove.CompressedImage" else RawImage)
                message = decoder.FromString(msg.data)
            except Exception as err:  # protobuf's DecodeError and friends
                log.warning("%s at %.3f s: cannot parse the image message: %s", self.topic, msg.stamp, err)
                yield RawFrame(msg.stamp, b"")
                continue
            stamp = _stamp(message, msg.stamp)
            if self.schema == "foxglove.CompressedImage":
                yield RawFrame(stamp, message.data)
                continue
            try:
                img = decode_image(self.topic, self.schema, message)
            except RecordingError as err:
                log.warning("%s", err)
                yield RawFrame(stamp, b"")
                continue
            if img.ndim == 2:
                img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            elif img.shape[2] == 4:
                img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
            yield RawFrame(stamp, np.ascontiguousarray(img))
        if self.reader.report is not None and not self.error:
            self.error = str(self.reader.report)

    def close(self) -> None:
        self._closed = True

