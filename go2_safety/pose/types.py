"""A stamped planar pose and the tracker that extrapolates it to a frame's capture time."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PoseSample:
    """Robot pose in the arena frame.

    Attributes:
        stamp: time the pose was true, on the frames' clock [s].
        x, y: position [m]; yaw: heading of the body's +x from arena +x [rad].
        source: which source produced it ('natnet', 'aruco', ...).
        vx, vy, yaw_rate: velocity estimate [m/s], [rad/s] (NaN when unknown).
    """

    stamp: float
    x: float
    y: float
    yaw: float
    source: str = ""
    vx: float = float("nan")
    vy: float = float("nan")
    yaw_rate: float = float("nan")

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.stamp, self.x, self.y, self.yaw))


class PoseTracker:
    """The newest pose of one source plus a velocity from the two newest distinct samples.

    :meth:`at` extrapolates linearly (constant velocity and yaw rate) to a time ``t`` [s],
    by at most ``max_extrapolation_s``; samples older than the newest are ignored (UDP can
    reorder). Thread-safe: a receiver thread calls :meth:`update`, the planner :meth:`at`.
    """

    def __init__(self, max_extrapolation_s: float = 0.1, min_dt_s: float = 1e-3) -> None:
        self.max_extrapolation_s = float(max_extrapolation_s)
        self.min_dt_s = float(min_dt_s)
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._last: PoseSample | None = None
        self._prev: PoseSample | None = None
        self.count = 0

    def update(self, sample: PoseSample) -> bool:
        """Add a sample; returns False (and ignores it) when it is not finite or older than the newest."""
        if not sample.is_finite():
            return False
        with self._cond:
            last = self._last
            if last is not None and sample.stamp < last.stamp:
                return False
            if last is not None and sample.stamp - last.stamp >= self.min_dt_s:
                self._prev = last
            elif last is None:
                self._prev = None
            self._last = sample
            self.count += 1
            self._cond.notify_all()
        return True

    def wait_count(self, count: int, timeout: float) -> bool:
        """Block until ``count`` samples were accepted or ``timeout`` [s] of real time passes."""
        with self._cond:
            return self._cond.wait_for(lambda: self.count >= count, timeout)

    def latest(self) -> PoseSample | None:
        with self._lock:
            return self._last

    def velocity(self) -> tuple[float, float, float]:
        """(vx, vy, yaw_rate) [m/s, rad/s]: the sample's own when given, else the finite difference; zeros if unknown."""
        with self._lock:
            last, prev = self._last, self._prev
        if last is None:
            return (0.0, 0.0, 0.0)
        if all(math.isfinite(v) for v in (last.vx, last.vy, last.yaw_rate)):
            return (last.vx, last.vy, last.yaw_rate)
        if prev is None:
            return (0.0, 0.0, 0.0)
        dt = last.stamp - prev.stamp
        return ((last.x - prev.x) / dt, (last.y - prev.y) / dt, math.remainder(last.yaw - prev.yaw, math.tau) / dt)

    def at(self, t: float) -> PoseSample | None:
        """The pose extrapolated to ``t`` [s] (clamped to ``max_extrapolation_s`` ahead; never backwards)."""
        last = self.latest()
        if last is None:
            return None
        h = min(max(t - last.stamp, 0.0), self.max_extrapolation_s)
        vx, vy, r = self.velocity()
        return PoseSample(last.stamp + h, last.x + vx * h, last.y + vy * h,
                          math.remainder(last.yaw + r * h, math.tau), last.source, vx, vy, r)

    def age(self, now: float) -> float:
        """now - stamp of the newest sample [s] (inf before the first)."""
        last = self.latest()
        return math.inf if last is None else now - last.stamp


class PolledPoseSource:
    """A pose source read when the pipeline asks for a pose, with nothing running in the
    background (the simulator's truth, the robot's odometry): a subclass sets ``name`` and
    gives :meth:`sample`; :meth:`pose_at` feeds it to the ``tracker`` and extrapolates."""

    name = ""

    def __init__(self, max_extrapolation_s: float = 0.1) -> None:
        self.tracker = PoseTracker(max_extrapolation_s)

    def sample(self) -> PoseSample | None:
        """The newest pose (stamped [s]), or None when there is none yet."""
        raise NotImplementedError

    def start(self) -> "PolledPoseSource":
        return self

    def on_frame(self, stamp: float, image) -> None:
        return None

    def pose_at(self, t: float) -> PoseSample | None:
        """The newest sample, extrapolated to t [s]; None while :meth:`sample` has none."""
        s = self.sample()
        if s is None:
            return None
        self.tracker.update(s)
        return self.tracker.at(t)

    def close(self) -> None:
        return None
