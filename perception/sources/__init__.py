"""Frame sources: each yields :class:`perception.frames.RawFrame` and has ``close()``.

:func:`open_source` picks one from ``camera.source`` / ``camera.uri``. A recording
(``camera.source: mcap``) is read through a reader the caller opens and passes in
(``go2_safety.recording.open_camera_recording(cfg.camera)``): perception does not import the
recorder.
"""

from __future__ import annotations

from go2_safety.config import Config
from go2_safety.errors import ConfigError
from perception.frames import FrameSource
from perception.sources.mcap import McapSource, RecordingReader
from perception.sources.opencv import OpenCVSource
from perception.sources.ros2 import Ros2ImageSource
from perception.sources.zenoh import ZenohSource


def open_source(cfg: Config, recording: RecordingReader | None = None) -> FrameSource:
    """The frame source that ``cfg.camera`` names (mcap, opencv, zenoh or ros2).

    ``recording``: the opened recording of ``camera.uri``, needed for ``camera.source: mcap``.
    """
    cam = cfg.camera
    if cam.source == "opencv":
        return OpenCVSource(cam.uri, cam.width, cam.height, cam.fps)
    if cam.source == "zenoh":
        return ZenohSource.from_config(cfg)
    if cam.source == "ros2":
        return Ros2ImageSource.from_config(cfg)
    if cam.source == "mcap":
        if recording is None:
            raise ConfigError("camera.source mcap: open the recording camera.uri names and pass it in "
                              "(open_source(cfg, go2_safety.recording.open_camera_recording(cfg.camera)))")
        return McapSource(recording, cam.topic)
    raise ConfigError(f"camera.source {cam.source!r} has no frame source here (use mcap, opencv, zenoh or ros2)")
