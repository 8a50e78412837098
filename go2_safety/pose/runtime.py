"""The pose source of a live run (``go2-safety run``): opened, attached to the link, asked per frame.

:class:`LivePose` opens ``pose.source`` (refusing raw odometry without a registration),
hands the link a pose provider (the arena yaw for the world -> body rotation; a missing or
stale pose stops the robot through the watchdog), and for every camera frame returns the
pose extrapolated to that frame's capture time. With ``pose.odometry.check_source`` set it
also runs that second source and warns when the registered odometry drifts from it.

Clocks: pose stamps are on the link's clock. A frame's capture time is carried onto that clock
by its age on arrival, ``now - (received - stamp)``, so frames stamped on another clock
(Unix time from OpenCV or Zenoh) still meet the pose of the same instant.
"""

from __future__ import annotations

import logging
import time

from go2_safety.config import Config
from go2_safety.pose.odometry import DriftMonitor
from go2_safety.pose.sources import check_pose_source, open_pose_source
from go2_safety.pose.types import PoseSample

log = logging.getLogger(__name__)


def pose_provider(source):
    """now -> (stamp, yaw) of the source's newest pose (yaw extrapolated to now), or None."""
    def provider(now: float):
        last = source.tracker.latest()
        if last is None:
            return None
        return (last.stamp, source.tracker.at(now).yaw)
    return provider


class LivePose:
    def __init__(self, cfg: Config, link, source: str | None = None) -> None:
        self.name = check_pose_source(cfg, source)
        self.cfg = cfg
        self.link = link
        self.source = open_pose_source(cfg, link.clock, source=self.name, link=link)
        self.check = None
        self.drift = None
        self.last_ms = 0.0  # wall time of the last for_frame (ArUco detection) [ms]
        odo = cfg.pose.odometry
        if self.name == "odometry" and odo.check_source != "none":
            self.check = open_pose_source(cfg, link.clock, source=odo.check_source, link=link)
            self.drift = DriftMonitor(odo.drift_warn_m)

    def start(self) -> "LivePose":
        self.source.start()
        if self.check is not None:
            self.check.start()
        self.link.set_pose_provider(pose_provider(self.source), self.cfg.pose.stale_s)
        log.info("robot pose from %s (stale after %.3f s)", self.name, self.cfg.pose.stale_s)
        return self

    def for_frame(self, stamp: float, received: float, payload, now: float) -> PoseSample | None:
        """The pose at the frame's capture time (None: no pose yet; the watchdog holds the robot)."""
        w0 = time.perf_counter()
        t = now - max(0.0, received - stamp)
        self.source.on_frame(t, payload)
        used = self.source.pose_at(t)
        self.last_ms = (time.perf_counter() - w0) * 1e3
        if self.check is not None:
            self.check.on_frame(t, payload)
            self.drift.check(now, used, self.check.pose_at(t))
        return used

    def at(self, now: float) -> PoseSample | None:
        """The source's estimate for ``now`` [s] (between frames: ``controller.replan: tick``)."""
        return self.source.pose_at(now)

    def close(self) -> None:
        self.source.close()
        if self.check is not None:
            self.check.close()
