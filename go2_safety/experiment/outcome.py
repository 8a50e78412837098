"""Ground-truth success test of a dodgeball trial (paper Sec. V).

A trial succeeds when, by the simulator's ground truth (never the perceived h), the robot's
physical footprint (an L x W rectangle at the robot's yaw, not the inflated planning
footprint) never touches the ball and never leaves the rectangular safe region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def footprint_corners(pose: ArrayLike, length: float, width: float) -> NDArray[np.float64]:
    """Corners of the body rectangle.

    Args:
        pose: (x, y, yaw) [m, m, rad].
        length, width: body size L along the heading, W across [m].
    Returns:
        (4, 2) world corners [m].
    """
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=float)[:3])
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float) * (0.5 * length, 0.5 * width)
    rot = np.array([[c, -s], [s, c]])
    return half @ rot.T + (x, y)


def distance_to_footprint(pose: ArrayLike, point: ArrayLike, length: float, width: float) -> float:
    """Euclidean distance from a world point to the body rectangle (0 inside) [m]."""
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=float)[:3])
    px, py = (float(v) for v in np.asarray(point, dtype=float)[:2])
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = px - x, py - y
    bx, by = c * dx + s * dy, -s * dx + c * dy  # point in the body frame
    ex = max(abs(bx) - 0.5 * length, 0.0)
    ey = max(abs(by) - 0.5 * width, 0.0)
    return float(np.hypot(ex, ey))


def region_margin(pose: ArrayLike, length: float, width: float, region: ArrayLike) -> float:
    """Smallest distance of a body corner to the safe region's edges; < 0 outside [m]."""
    xmin, ymin, xmax, ymax = (float(v) for v in region)
    corners = footprint_corners(pose, length, width)
    return float(np.min(np.concatenate([corners[:, 0] - xmin, xmax - corners[:, 0],
                                        corners[:, 1] - ymin, ymax - corners[:, 1]])))


@dataclass(frozen=True)
class TruthCheck:
    """One time step of the ground-truth safety check."""

    t: float
    ball_clearance: float   # body-to-ball-surface distance [m]; <= 0 is a collision
    region_margin: float    # body-to-wall distance [m]; < 0 is outside the safe region

    @property
    def safe(self) -> bool:
        return self.ball_clearance > 0.0 and self.region_margin >= 0.0


def check_truth(t: float, robot_pose: ArrayLike, ball_xy: ArrayLike | None, ball_radius: float,
                length: float, width: float, region: ArrayLike) -> TruthCheck:
    """Evaluate one step: ``ball_xy`` None means no ball in the arena (infinite clearance)."""
    clearance = np.inf if ball_xy is None else distance_to_footprint(robot_pose, ball_xy, length, width) - ball_radius
    return TruthCheck(float(t), float(clearance), region_margin(robot_pose, length, width, region))
