"""MCAP recordings with Foxglove schemas: :class:`Recorder` writes, :class:`RecordingReader` / :func:`read_messages` read.

See :mod:`go2_safety.recording.messages` for the channel types and their conventions.
"""

from go2_safety.image_messages import pick_topic
from go2_safety.recording.messages import (
    IMAGE_SCHEMAS, JSON_SCHEMAS, Box, ImageCircle, ImageLine, Polyline, Sphere, Spheres, decode_image, grid_to_array,
    pose_to_xyyaw,
)
from go2_safety.recording.reader import ChannelInfo, RecordedMessage, RecordingReader, RecoveryReport, read_messages
from go2_safety.recording.rosbag import RosBagReader, is_ros_bag
from go2_safety.recording.writer import Recorder


def open_recording(path, tf_child_frame: str | None = None):
    """A reader for ``path``: :class:`~go2_safety.recording.rosbag.RosBagReader` for ROS bags
    (rosbag2 folder, .db3, ROS 2 .mcap, ROS 1 .bag), else :class:`RecordingReader`.

    Both offer ``channels()``, ``messages()``, ``path`` and ``report``; ROS messages arrive
    converted to the Foxglove types (see :mod:`go2_safety.recording.rosbag`)."""
    if is_ros_bag(path):
        return RosBagReader(path, tf_child_frame=tf_child_frame)
    return RecordingReader(path)


def open_camera_recording(camera):
    """The opened recording ``camera.source: mcap`` replays (``camera.uri``), for
    :func:`perception.sources.open_source`; None for a live source."""
    return open_recording(camera.uri) if camera.source == "mcap" else None


__all__ = [
    "IMAGE_SCHEMAS", "JSON_SCHEMAS", "Box", "ChannelInfo", "ImageCircle", "ImageLine", "Polyline", "RecordedMessage",
    "Recorder", "RecordingReader", "open_camera_recording", "open_recording", "pick_topic", "RecoveryReport", "Sphere", "Spheres", "decode_image", "grid_to_array", "pose_to_xyyaw", "read_messages",
]
