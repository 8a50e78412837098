"""Image masks -> floor grid layers, and the robot's image mask.

The warp from the working-resolution image to the grid is precomputed once as a
``cv2.remap`` table: for every cell centre on the plane z = ``height`` the (distorted)
image position that sees it. Remapping a blob mask then costs a 120 x 120 lookup. The
mask is box-blurred over about one cell's footprint first, so the result approximates
the cell's coverage (soft 0..255), which the flow needs; the layer is coverage >= 1/2.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.geometry import CameraModel
from perception.grid import cell_centres
from poisson_h import GridGeometry


def to_working(pixels: NDArray[np.float64], scale: int) -> NDArray[np.float64]:
    """Full-resolution pixels -> working-resolution pixels (pixel centres at integers)."""
    return (pixels + 0.5) / scale - 0.5


def to_full(pixels: NDArray[np.float64], scale: int) -> NDArray[np.float64]:
    """Working-resolution pixels -> full-resolution pixels."""
    return (pixels + 0.5) * scale - 0.5


class GridWarp:
    """Warps working-resolution masks onto the floor grid at one plane height.

    Args:
        camera: the camera model.
        grid: the occupancy grid geometry.
        scale: working-resolution divisor.
        height: plane height [m] (the obstacle silhouettes' plane).
    """

    def __init__(self, camera: CameraModel, grid: GridGeometry, scale: int, height: float) -> None:
        rows, cols = grid.shape
        centres = cell_centres(grid).reshape(-1, 2)
        px = to_working(camera.floor_to_pixel(centres, height=height), scale)
        self.map_x = px[:, 0].reshape(rows, cols).astype(np.float32)
        self.map_y = px[:, 1].reshape(rows, cols).astype(np.float32)
        # one cell's footprint in working pixels, near the grid centre
        r, c = rows // 2, cols // 2
        step = math.hypot(self.map_x[r, c + 1] - self.map_x[r, c], self.map_y[r, c + 1] - self.map_y[r, c])
        self.ksize = max(1, int(round(step)))
        self.shape = (rows, cols)

    def soft(self, mask_u8: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """uint8 (rows, cols) cell coverage of a uint8 0/255 (h, w) working-resolution mask."""
        if self.ksize > 1:
            mask_u8 = cv2.blur(mask_u8, (self.ksize, self.ksize))
        return cv2.remap(mask_u8, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def robot_image_mask(
    camera: CameraModel,
    pose: tuple[float, float, float],
    length: float,
    width: float,
    height: float,
    shape: tuple[int, int],
    scale: int,
) -> NDArray[np.bool_]:
    """bool (h, w) working-resolution pixels covered by the robot's box.

    The box is the footprint ``length`` x ``width`` [m] at pose (x [m], y [m], yaw [rad])
    extruded from the floor to ``height`` [m]; its 8 corners are projected (with parallax
    and distortion) and their convex hull is filled.
    """
    x, y, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]]) * [length, width]
    xy = local @ np.array([[c, s], [-s, c]]) + [x, y]
    px = np.vstack([camera.floor_to_pixel(xy, 0.0), camera.floor_to_pixel(xy, height)])
    hull = cv2.convexHull(np.round(to_working(px, scale) * 16).astype(np.int32))
    mask = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(mask, hull, 1, cv2.LINE_8, shift=4)
    return mask.astype(bool)
