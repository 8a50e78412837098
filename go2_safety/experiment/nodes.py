"""The pipeline split across processes, linked by Zenoh key expressions.

* :class:`PerceptionNode` (e.g. on the camera workstation): frames -> PerceptionResult,
  published on ``<prefix>/perception`` in the compact wire form of :mod:`perception.wire`.
* :class:`PlannerNode` (on the robot's computer): subscribes to it, runs the same
  :class:`~go2_safety.experiment.pipeline.PlanningStage` as the in-process pipeline, and
  hands the command to a :class:`bridge.Go2Link`.

The message is :class:`perception.wire.PerceptionResult` in the wire form of
:mod:`perception.wire` (the planner node decodes the same type the in-process pipeline
passes on). The capture stamp and the publish time (``sent``) travel on the perception
host's monotonic clock; the planner node maps both to its own monotonic clock through the
offset measured from ``sent`` (:class:`perception.sources.clock.OffsetEstimator`), so its
staleness checks hold across hosts without synchronised clocks.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable

from bridge.clock import MonotonicClock
from bridge.codec import RobotState, WireError, decode_state
from bridge.guard_client import GuardClient
from bridge.transport import open_session, resolve_keys, session_config
from go2_safety.config import Config
from go2_safety.errors import ConfigError, InputError
from go2_safety.experiment.pipeline import PerceptionStage, PlanningStage
from go2_safety.experiment.stages import CommandMsg, CommandSink, Pose
from go2_safety.pose.odometry import load_registration
from go2_safety.pose.runtime import LivePose
from go2_safety.pose.sources import check_pose_source, open_pose_source
from go2_safety.recording import open_camera_recording
from perception.frames import Payload
from perception.sources import open_source
from perception.sources.clock import OffsetEstimator
from perception.wire import PerceptionResult, decode_perception, encode_perception

log = logging.getLogger(__name__)

DEFAULT_PREFIX = "go2_safety"


class PerceptionNode:
    """Frames in, perception messages out on ``<prefix>/perception``.

    ``monotonic``: this host's clock for the publish time ``sent`` [s] (default ``time.monotonic``).
    """

    def __init__(self, config: Config, session, prefix: str = DEFAULT_PREFIX,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.stage = PerceptionStage(config)
        self.key = f"{prefix}/perception"
        self.pub = session.declare_publisher(self.key)
        self._monotonic = monotonic

    def step(self, stamp: float, image: Payload, robot_pose: Pose | None,
             received: float | None = None) -> PerceptionResult:
        p = self.stage.step(stamp, image, robot_pose, received)
        self.pub.put(encode_perception(p, sent=self._monotonic()))
        return p


class PlannerNode:
    """Perception messages in (subscriber thread), commands out to a Go2Link at each :meth:`step`.

    ``monotonic``: this host's clock for the receipt time of each message [s] (default ``time.monotonic``).
    """

    def __init__(self, config: Config, session, link: CommandSink, controller: str | None = None,
                 prefix: str = DEFAULT_PREFIX, pose=None, monotonic: Callable[[], float] = time.monotonic) -> None:
        self.stage = PlanningStage(config, controller)
        self.link = link
        # a go2_safety.pose.runtime.LivePose (run_planner_node); None: the robot state's pose as is,
        # which is the arena pose only where odometry = arena (a simulator with zero odom_origin)
        self.pose = pose
        self.malformed = 0
        self.received = 0
        self._cond = threading.Condition()
        self._latest: PerceptionResult | None = None
        self._monotonic = monotonic
        self.clock = OffsetEstimator()
        self._sub = session.declare_subscriber(f"{prefix}/perception", self._on_sample)

    def _on_sample(self, sample) -> None:
        try:
            msg, sent = decode_perception(sample.payload.to_bytes())
        except InputError as err:
            self.malformed += 1
            log.warning("planner node: %s (ignored)", err)
            return
        if sent is not None:  # the perception host's clock -> ours
            local_sent = self.clock.update(sent, self._monotonic())
            msg = dataclasses.replace(msg, stamp=msg.stamp + (local_sent - sent))
        with self._cond:
            self._latest = msg
            self.received += 1
            self._cond.notify_all()

    def wait_received(self, count: int, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self.received >= count, timeout)

    def step(self, now: float) -> CommandMsg | None:
        """Plan on the newest perception message (None when none arrived since the last step).
        ``controller.replan: tick``: a message only updates h, and every step plans from the
        pose at ``now`` on the newest h (None before the first field)."""
        with self._cond:
            msg, self._latest = self._latest, None
        per_tick = self.stage.config.controller.replan == "tick"
        if msg is None and not (per_tick and self.stage.field is not None):
            return None
        state = self.link.latest_state()
        if state is None:
            return None  # the link's watchdog holds the robot still until its state arrives
        if self.pose is not None:
            # the capture stamp is on the camera computer's clock: plan from the pose at this clock's now
            used = self.pose.for_frame(now, now, None, now)
            if used is None:
                return None  # no arena pose: the watchdog holds the robot (no_pose / stale_pose)
            robot_pose = used.pose
        else:
            robot_pose = (state.x, state.y, state.yaw)
        if msg is not None:
            cmd = self.stage.step(msg, robot_pose, now, dict(msg.timings_ms), plan=not per_tick)
        if per_tick:
            cmd = self.stage.plan(self.stage.field, self.stage.field_stamp, robot_pose, now)
        self.link.submit(float(cmd.u[0]), float(cmd.u[1]), stamp=now, hold=not cmd.fresh)
        return cmd


class _StateWatcher:
    """The newest odometry pose from the Go2 state key (the perception node's robot mask with
    ``pose.source: odometry``, through the registration)."""

    def __init__(self, session, key: str) -> None:
        self.pose: tuple[float, float, float] | None = None
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        try:
            s = RobotState.from_msg(decode_state(sample.payload.to_bytes()))
        except WireError:
            return
        self.pose = (s.x, s.y, s.yaw)


def run_perception_node(config: Config, prefix: str = DEFAULT_PREFIX, duration_s: float | None = None) -> int:
    """Frames from ``camera.source`` -> ``<prefix>/perception`` until the source ends or ``duration_s``."""
    name = check_pose_source(config)
    session = open_session(session_config(config.bridge))
    source = open_source(config, open_camera_recording(config.camera))
    node = PerceptionNode(config, session, prefix)
    watcher = _StateWatcher(session, resolve_keys(config.bridge).state)
    clock = MonotonicClock()
    pose_src = None if name == "odometry" else open_pose_source(config, clock, source=name).start()
    registration = None
    if name == "odometry":
        registration = load_registration(config.pose.odometry.registration)

    def robot_pose(raw):
        """The robot's arena pose at the frame's capture time for its mask (None: not masked)."""
        if pose_src is None:
            return None if watcher.pose is None else registration.apply(*watcher.pose)
        now = clock.now()
        t = now - max(0.0, raw.received - raw.stamp)
        pose_src.on_frame(t, raw.payload)
        used = pose_src.pose_at(t)
        return None if used is None else used.pose
    t_end = None if duration_s is None else time.monotonic() + duration_s
    n = 0
    try:
        for raw in source:
            node.step(raw.stamp, raw.payload, robot_pose(raw), raw.received)
            n += 1
            if t_end is not None and time.monotonic() > t_end:
                break
    finally:
        source.close()
        if pose_src is not None:
            pose_src.close()
        session.close()
    log.info("perception node: %d frames published on %s", n, node.key)
    return 0


def run_planner_node(config: Config, controller: str | None = None, prefix: str = DEFAULT_PREFIX,
                     duration_s: float | None = None) -> int:
    """``<prefix>/perception`` -> planner -> the guard (``go2-safety guard``: streaming, watchdog)
    until Ctrl-C / ``duration_s``. Between perception messages the last command is sent again
    every 10 ms (the planner's heartbeat); with ``controller.replan: tick`` it re-plans then instead."""
    if config.pose.source == "aruco":
        raise ConfigError("node planner: pose.source aruco needs the camera frames, which the planner node does not "
                          "see; use natnet, or zenoh with the pose published from the camera computer")
    session = open_session(session_config(config.bridge, what="planner node"))
    try:
        with GuardClient(config.bridge) as link:
            link.install_signal_handlers()
            pose = LivePose(config, link).start()  # refuses raw odometry without a registration
            print(link.rearm("planner node"), flush=True)
            node = PlannerNode(config, session, link, controller, prefix, pose=pose)
            t_end = None if duration_s is None else time.monotonic() + duration_s
            last = (0.0, 0.0, True)
            try:
                while t_end is None or time.monotonic() < t_end:
                    n = node.received
                    node.wait_received(n + 1, 0.01)
                    cmd = node.step(link.clock.now())
                    if cmd is not None:
                        last = (float(cmd.u[0]), float(cmd.u[1]), not cmd.fresh)
                    else:
                        link.submit(last[0], last[1], hold=last[2])  # the heartbeat between messages
            except KeyboardInterrupt:
                log.warning("planner node interrupted: stopping the robot")
            finally:
                link.stop("planner node ended")
                pose.close()
    finally:
        session.close()
    return 0
