"""Camera frames from a ROS 2 topic over Zenoh: ``sensor_msgs/msg/CompressedImage`` or ``Image``.

The topic reaches Zenoh through ``zenoh-bridge-ros2dds`` (key = topic name) or from nodes
running ``rmw_zenoh`` (key = domain/topic/DDS type/type hash); see :mod:`go2_safety.ros2`.
Each sample's payload is the CDR message. The frame's ``header.stamp`` (ROS time, the
publisher's wall clock) is kept as the frame's wall time and mapped to this host's monotonic
clock through the measured offset, as in ZenohSource; the receipt time when the header is unset.
A payload that is not the configured type becomes an empty frame (reported as
undecodable by the frame monitor), as for the other sources.
"""

from __future__ import annotations

import logging

import zenoh

from bridge.transport import session_config
from go2_safety import ros2
from go2_safety.config import Config
from perception.frames import RawFrame
from perception.sources.zenoh import ZenohSource

log = logging.getLogger(__name__)

__all__ = ["Ros2ImageSource"]


class Ros2ImageSource(ZenohSource):
    """Frames of one ROS 2 image topic (see the module docstring).

    Args:
        topic: the ROS 2 topic (``/camera/image_raw/compressed``).
        msgtype: ``sensor_msgs/msg/CompressedImage`` or ``sensor_msgs/msg/Image``.
        keys: ``bridge`` (zenoh-bridge-ros2dds) or ``rmw_zenoh``.
        domain_id, namespace: ROS_DOMAIN_ID (rmw_zenoh) / the bridge's namespace.
        session, config, timeout_s, queue_size: as :class:`ZenohSource`.
    """

    def __init__(self, topic: str, msgtype: str = "sensor_msgs/msg/CompressedImage", keys: ros2.KeyStyle = "bridge",
                 domain_id: int = 0, namespace: str = "", session: zenoh.Session | None = None,
                 config: zenoh.Config | None = None, timeout_s: float = 0.5, queue_size: int = 4) -> None:
        if ros2.normalise_type(msgtype) not in ros2.IMAGE_TYPES:
            raise ros2.Ros2Error(f"camera: {msgtype} is not an image type ({', '.join(ros2.IMAGE_TYPES)})")
        self.topic, self.msgtype = topic, ros2.normalise_type(msgtype)
        self.key = ros2.topic_key(topic, keys, self.msgtype, domain_id, namespace)
        self.rejected = 0
        super().__init__(self.key, session=session, config=config, timeout_s=timeout_s, queue_size=queue_size)

    @classmethod
    def from_config(cls, cfg: Config) -> "Ros2ImageSource":
        """``camera.uri`` is the topic; ``camera.ros2_*`` pick the keys and type; endpoints of ``bridge``."""
        c = cfg.camera
        return cls(c.uri, f"sensor_msgs/msg/{c.ros2_msg}", c.ros2_keys, c.ros2_domain, c.ros2_namespace,
                   config=session_config(cfg.bridge, what="camera"), timeout_s=2.0 / c.fps + c.stale_s)

    def _decode(self, payload: bytes, attachment: bytes | None, received: float) -> RawFrame:
        try:
            msg = ros2.deserialize(payload, self.msgtype)
            image = ros2.image_payload(self.topic, self.msgtype, msg)
        except ros2.Ros2Error as err:
            self.rejected += 1
            if self.rejected == 1 or self.rejected % 100 == 0:
                log.warning("camera %s: rejected sample #%d: %s", self.topic, self.rejected, err)
            return RawFrame(received, b"", received)
        ns = ros2.header_stamp_ns(msg, 0)
        return RawFrame(ns * 1e-9 if ns else received, image, received)
