"""Registered odometry: the Go2's SportModeState_ pose mapped into the arena frame.

The Go2 reports its pose in an odometry frame whose origin is where it booted; it drifts.
It is used only through a *registration*, the arena pose ``(x, y, yaw)`` of the odometry
frame's origin, measured by ``go2-safety calibrate-robot`` (the robot placed at known arena
points, or one ArUco pose) and stored in the YAML file ``pose.odometry.registration``.
A reboot of the robot invalidates it. Without one the source is refused.

    p_arena = R(yaw_r) p_odom + (x_r, y_r),   yaw_arena = yaw_odom + yaw_r
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from go2_safety.errors import ConfigError, InputError
from go2_safety.pose.types import PolledPoseSource, PoseSample

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Registration:
    """odom -> arena: the arena pose (x [m], y [m], yaw [rad]) of the odometry origin; fit residual [m]."""

    x: float
    y: float
    yaw: float
    residual_m: float = 0.0
    method: str = ""
    points: int = 0

    def apply(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.x + c * x - s * y, self.y + s * x + c * y, math.remainder(yaw + self.yaw, math.tau))

    def rotate(self, vx: float, vy: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * vx - s * vy, s * vx + c * vy)

    def to_yaml(self) -> str:
        return yaml.safe_dump({
            "odom_to_arena": [float(self.x), float(self.y), float(self.yaw)], "residual_m": float(self.residual_m),
            "method": self.method, "points": int(self.points),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "note": "valid until the robot reboots (its odometry restarts at zero)",
        }, sort_keys=False)


def load_registration(path: str) -> Registration:
    """Read a registration file; a missing one is a one-line ConfigError naming the fix."""
    fix = ("run `go2-safety calibrate-robot --config C --out REG.yaml` and set pose.odometry.registration: REG.yaml "
           "(or use --pose-source natnet/aruco/zenoh)")
    if not path:
        raise ConfigError(f"pose.source odometry refused: no odom -> arena registration (pose.odometry.registration is empty); {fix}")
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"pose.source odometry refused: registration file {p} does not exist; {fix}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
        x, y, yaw = (float(v) for v in data["odom_to_arena"])
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{p}: not a registration file (needs odom_to_arena: [x, y, yaw]): {err}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ConfigError(f"{p}: odom_to_arena must be finite")
    return Registration(x, y, yaw, float(data.get("residual_m", 0.0)), str(data.get("method", "")), int(data.get("points", 0)))


def fit_points(odom_xy, arena_xy) -> Registration:
    """Least-squares rigid 2-D fit (Kabsch) of arena = R odom + t from N >= 2 point pairs (N, 2) [m]."""
    a = np.asarray(odom_xy, dtype=float).reshape(-1, 2)
    b = np.asarray(arena_xy, dtype=float).reshape(-1, 2)
    if a.shape != b.shape or len(a) < 2:
        raise InputError(f"a registration needs >= 2 (odometry, arena) point pairs, got {len(a)} and {len(b)}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError("registration points must be finite")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    if np.max(np.linalg.norm(a - ca, axis=1)) < 0.2:
        raise InputError("registration points are within 0.2 m of each other: place the robot at points >= 0.5 m apart")
    h = (a - ca).T @ (b - cb)
    yaw = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(yaw), math.sin(yaw)
    r = np.array([[c, -s], [s, c]])
    t = cb - r @ ca
    res = float(np.sqrt(np.mean(np.sum((a @ r.T + t - b) ** 2, axis=1))))
    return Registration(float(t[0]), float(t[1]), yaw, res, "points", len(a))


def fit_pose(odom_pose, arena_pose) -> Registration:
    """The registration from one simultaneous (odometry pose, arena pose) pair, e.g. an ArUco pose."""
    xo, yo, yawo = (float(v) for v in odom_pose)
    xa, ya, yawa = (float(v) for v in arena_pose)
    yaw = math.remainder(yawa - yawo, math.tau)
    c, s = math.cos(yaw), math.sin(yaw)
    return Registration(xa - (c * xo - s * yo), ya - (s * xo + c * yo), yaw, 0.0, "aruco", 1)


class OdometryPoseSource(PolledPoseSource):
    """The link's newest SportModeState_ through a :class:`Registration`, stamped on receipt."""

    name = "odometry"

    def __init__(self, link, registration: Registration, max_extrapolation_s: float = 0.1) -> None:
        super().__init__(max_extrapolation_s)
        self.link, self.registration = link, registration

    def sample(self) -> PoseSample | None:
        state, rx = self.link.latest_state_stamped()
        if state is None or rx is None:
            return None
        x, y, yaw = self.registration.apply(state.x, state.y, state.yaw)
        vx, vy = self.registration.rotate(state.vx, state.vy)
        return PoseSample(rx, x, y, yaw, self.name, vx, vy, state.yaw_speed)


class DriftMonitor:
    """Warns (at most every ``every_s`` of its clock) when two sources' poses differ by more than ``warn_m``."""

    def __init__(self, warn_m: float, every_s: float = 5.0) -> None:
        self.warn_m, self.every_s = float(warn_m), float(every_s)
        self.worst_m = 0.0
        self.warnings = 0
        self._last_warn = -math.inf

    def check(self, t: float, a: PoseSample | None, b: PoseSample | None) -> float | None:
        """Distance [m] between ``a`` and ``b`` at ``t`` (None if either is missing); warns above ``warn_m``."""
        if a is None or b is None:
            return None
        d = math.hypot(a.x - b.x, a.y - b.y)
        self.worst_m = max(self.worst_m, d)
        if d > self.warn_m and t - self._last_warn >= self.every_s:
            self._last_warn = t
            self.warnings += 1
            log.warning("pose drift: %s and %s differ by %.3f m (> pose.odometry.drift_warn_m = %.3f m); "
                        "re-run go2-safety calibrate-robot", a.source, b.source, d, self.warn_m)
        return d
