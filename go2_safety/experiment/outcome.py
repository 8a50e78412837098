"""Ground-truth success test of a dodgeball trial (paper Sec. V).

A trial succeeds when, by the simulator's ground truth (never the perceived h), the robot's
physical footprint (an L x W rectangle at the robot's yaw, not the inflated planning
footprint) never touches the ball and never leaves the rectangular safe region. The footprint's
geometry is the simulated world's (:mod:`go2_safety.scene.footprint`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from go2_safety.scene.footprint import footprint_clearance, footprint_corners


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
    ball_clearance: float   # signed body-to-ball-surface distance [m]; <= 0 is a collision
    region_margin: float    # body-to-wall distance [m]; < 0 is outside the safe region

    @property
    def safe(self) -> bool:
        return self.ball_clearance > 0.0 and self.region_margin >= 0.0


def check_truth(t: float, robot_pose: ArrayLike, ball_xy: ArrayLike | None, ball_radius: float,
                length: float, width: float, region: ArrayLike) -> TruthCheck:
    """Evaluate one step: ``ball_xy`` None means no ball in the arena (infinite clearance)."""
    clearance = np.inf if ball_xy is None else footprint_clearance(ball_xy, ball_radius, robot_pose, length, width)
    return TruthCheck(float(t), float(clearance), region_margin(robot_pose, length, width, region))
