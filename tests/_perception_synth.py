"""Synthetic pinhole camera and test patterns for the perception tests (not the renderer).

The camera is written out from first principles (K [R | t]), independent of
perception.geometry, so the tests compare the code against an outside reference.
"""

from __future__ import annotations

import cv2
import numpy as np


class PinholeCamera:
    """Camera at ``centre`` (x, y, z) [m] looking down, optionally tilted about world x.

    Image u right = world +x, image v down = world -y when tilt = 0.
    """

    def __init__(self, centre=(1.8, 1.8, 3.2), f=330.0, size=(640, 480), tilt_rad=0.0):
        self.centre = np.asarray(centre, float)
        w, h = size
        self.size = size
        self.K = np.array([[f, 0, w / 2.0], [0, f, h / 2.0], [0, 0, 1.0]])
        down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # rows: camera axes in world
        c, s = np.cos(tilt_rad), np.sin(tilt_rad)
        tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        self.R = tilt @ down
        self.t = -self.R @ self.centre

    def project(self, pts3):
        """(N, 3) world points [m] -> (N, 2) pixels."""
        pc = np.asarray(pts3, float) @ self.R.T + self.t
        uv = pc @ self.K.T
        return uv[:, :2] / uv[:, 2:3]

    def floor_to_pixel(self, xy, z=0.0):
        xy = np.atleast_2d(np.asarray(xy, float))
        return self.project(np.c_[xy, np.full(len(xy), z)])

    def pixel_to_floor_h(self):
        """Exact 3x3 pixel -> floor homography: inverse of K [r1 r2 t]."""
        f2p = self.K @ np.c_[self.R[:, 0], self.R[:, 1], self.t]
        h = np.linalg.inv(f2p)
        return h / h[2, 2]


def render_floor(cam: PinholeCamera, texture: np.ndarray, texture_origin, texture_res):
    """Image of a flat floor texture (BGR, row 0 = largest y) seen by ``cam``.

    texture pixel (col, row) centre is at x = ox + (col + 0.5) res, y = oy + (rows - row - 0.5) res.
    """
    rows = texture.shape[0]
    ox, oy = texture_origin
    w2t = np.array([[1 / texture_res, 0, -ox / texture_res - 0.5],
                    [0, -1 / texture_res, rows - 0.5 + oy / texture_res], [0, 0, 1]])
    p2t = w2t @ cam.pixel_to_floor_h()
    w, h = cam.size
    return cv2.warpPerspective(texture, p2t, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=(90, 90, 90))


def checkerboard(n=8, square_px=40, res=0.005, origin=(1.0, 1.0)):
    """(texture, origin, inner-corner floor points (M, 2) [m]) of an n x n checkerboard.

    Squares are square_px texture pixels of res metres, so the side is square_px * res [m].
    """
    img = np.zeros((n * square_px, n * square_px, 3), np.uint8)
    for i in range(n):
        for j in range(n):
            if (i + j) % 2 == 0:
                img[i * square_px:(i + 1) * square_px, j * square_px:(j + 1) * square_px] = 255
    sq = square_px * res
    corners = np.array([(origin[0] + (j + 1) * sq, origin[1] + (i + 1) * sq)
                        for i in range(n - 1) for j in range(n - 1)])
    return img, origin, res, corners


def soft_disk_grid(centre_xy, radius, grid, supersample=8):
    """Coverage (0..1 float32, (rows, cols)) of a floor disk on a FloorGrid-like geometry.

    Computed by supersampling each cell, independently of the perception code.
    """
    rows, cols = grid.shape
    res = grid.resolution
    ox, oy = grid.origin
    n = supersample
    sub = (np.arange(n) + 0.5) / n
    xs = ox + (np.arange(cols)[:, None] + sub[None, :]).ravel() * res
    ys = oy + (rows - np.arange(rows)[:, None] - sub[None, :]).ravel() * res  # row 0 = top
    inside = ((xs[None, :] - centre_xy[0]) ** 2 + (ys[:, None] - centre_xy[1]) ** 2) <= radius**2
    return inside.reshape(rows, n, cols, n).mean(axis=(1, 3)).astype(np.float32)


def scene_config(segmenter="prompt", speed=3.0, robot_pose=(0.7, 2.9, 0.3), heading=None, scale=2, **perception):
    """(Config, ScenarioConfig, OverheadCamera, SceneRenderer, World) of a dodgeball run.

    The robot stands off the ball's path (so the ball is never hidden by the robot mask),
    and the prompts are clicked on the first frame: the ball held on the ramp (positive),
    floor, ramp, robot and wall (negative).
    """
    import math

    from go2_safety.config import Config
    from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, World

    sc = ScenarioConfig().model_copy(update={"foot_speed": speed})
    if heading is not None:
        sc = sc.model_copy(update={"ramp": sc.ramp.model_copy(update={"heading": heading})})
    base = Config.model_validate({"camera": {"source": "sim"}})
    cam = OverheadCamera.from_config(base.camera)
    world = World(sc)
    world.set_robot_pose(robot_pose)
    first = world.state()
    ball_px = cam.project(first.ball_position[None])[0]
    neg = cam.project(np.array([[1.0, 1.5, 0.0], [robot_pose[0], robot_pose[1], 0.4], [1.75 + 0.15, 0.3, 0.15],
                                [0.02, 1.8, 0.25], [2.6, 2.2, 0.0]]))
    ramp = sc.ramp.corners()[:, :2]
    p = {"segmenter": segmenter, "decode_scale": scale, "positive_prompts": [ball_px.tolist()],
         "negative_prompts": neg.tolist(), "static_polygons": [ramp.tolist()]}
    p.update(perception)
    cfg = Config.model_validate({"camera": {"source": "sim"}, "perception": p})
    assert math.isfinite(ball_px[0])
    return cfg, sc, cam, SceneRenderer(sc, cam), world
