"""Floor geometry of a yawed rectangle: the robot's body footprint (and the scene's mats).

The one definition of the body rectangle the simulated world uses: :class:`World` reports
its clearance to the ball, the renderer draws it, and the experiment's ground-truth judge
(:mod:`go2_safety.experiment.outcome`) tests it against the ball and the walls.

A footprint is an ``length`` x ``width`` rectangle [m] centred on ``pose = (x, y, yaw)``
[m, m, rad], its length along the heading ``yaw`` (counter-clockwise from +x).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Corner order in the body frame: front-left, front-right, back-right, back-left (x forward, y left).
_UNIT_CORNERS = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]])


def footprint_corners(pose: ArrayLike, length: float, width: float) -> NDArray[np.float64]:
    """World corners of the rectangle.

    Args:
        pose: (x, y, yaw) [m, m, rad]; further entries are ignored.
        length, width: size along the heading and across it [m].
    Returns:
        (4, 2) corners [m]: front-left, front-right, back-right, back-left.
    """
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=float)[:3])
    c, s = math.cos(yaw), math.sin(yaw)
    local = _UNIT_CORNERS * [length, width]
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def footprint_clearance(point_xy: ArrayLike, radius: float, pose: ArrayLike, length: float, width: float) -> float:
    """Signed distance from a disk to the rectangle [m]: > 0 apart, <= 0 touching or overlapping.

    Args:
        point_xy: the disk's centre (x, y) [m] (further entries are ignored).
        radius: the disk's radius [m]; 0 gives the distance of a point.
        pose: the rectangle's (x, y, yaw) [m, m, rad].
        length, width: its size along the heading and across it [m].
    Returns:
        Euclidean distance from the centre to the rectangle, minus ``radius``. With the centre
        inside the rectangle the distance is minus its depth (the distance to the nearest edge).
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point_xy[0] - pose[0], point_xy[1] - pose[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy  # the centre in the body frame
    qx, qy = abs(lx) - 0.5 * length, abs(ly) - 0.5 * width
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    inside = min(max(qx, qy), 0.0)
    return float(outside + inside - radius)
