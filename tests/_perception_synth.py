"""Synthetic pinhole camera and test patterns for the perception tests (not the renderer).

The camera is written out from first principles (K [R | t]), independent of
perception.geometry, so the tests compare the code against an outside reference.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

DT = 1.0 / 60.0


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
    """Coverage (0..1 float32, (rows, cols)) of a floor disk on a poisson_h.GridGeometry.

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


def short_ramp_scenario(speed: float, **fields):
    """The 0.3 m x 0.6 m ramp these rendering tests were written for, with the ball at ``speed`` [m/s]
    at its foot: released at rest part way up when the ramp gives that speed (<= 1.66 m/s), else
    released at the top with a push (``release_speed``; perception does not care how it got going)."""
    from go2_safety.scene import scenario_from_dict

    data = {"ramp": {"height": 0.30, "length": 0.60}, "release_height": 0.30, **fields}
    top = scenario_from_dict(data)
    if speed <= top.foot_speed:
        data["release_height"] = top.release_height_for(speed)
    else:
        data["release_speed"] = math.sqrt(speed**2 - top.foot_speed**2)
    return scenario_from_dict(data)


def scene_config(segmenter="prompt", speed=3.0, robot_pose=(0.7, 2.9, 0.3), heading=None, scale=2, render=None,
                 **perception):
    """(Config, ScenarioConfig, OverheadCamera, SceneRenderer, World) of a dodgeball run.

    The robot stands off the ball's path (so the ball is never hidden by the robot mask);
    prompts and the ramp polygon come from go2_safety.scene.operator. ``render`` overrides fields
    of the scenario's render settings (exposure, noise).
    """
    from go2_safety.config import Config
    from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, World
    from go2_safety.scene.operator import configure_for_scenario

    sc = short_ramp_scenario(speed, robot_start=tuple(robot_pose[:2]), robot_yaw=robot_pose[2])
    if heading is not None:
        sc = sc.replace(ramp=sc.ramp.replace(heading=heading))
    if render:
        sc = sc.replace(render=sc.render.replace(**render))
    base = Config.model_validate({"camera": {"source": "sim"}})
    cfg = configure_for_scenario(base, sc, segmenter=segmenter, decode_scale=scale, **perception)
    cam = OverheadCamera.from_config(cfg.camera)
    return cfg, sc, cam, SceneRenderer(sc, cam), World(sc)


def render_run(segmenter, speed, seconds=1.6, tmp_path=None, **kw):
    """Render a run through the pipeline; yield (state, frame, result) for every frame after the first.

    The background segmenter gets the empty arena as ``perception.background_image``.
    """
    cfg, sc, cam, ren, world = scene_config(segmenter, speed, **kw)
    if segmenter == "background":
        path = tmp_path / "empty_arena.png"
        cv2.imwrite(str(path), ren.background)
        cfg = cfg.replace(perception=cfg.perception.replace(background_image=str(path)))
    from perception import PerceptionPipeline

    pipe = PerceptionPipeline(cfg)
    pipe.step(0.0, ren.render(world.state()).jpeg, tuple(world.state().robot_pose))
    while world.t < seconds:
        st = world.step(DT)
        fr = ren.render(st)
        yield st, fr, pipe.step(fr.stamp, fr.jpeg, tuple(st.robot_pose)), sc


def measure_run(segmenter, speed, **kw):
    """(IoU, floor position error [m], flow and KF relative velocity errors) per floor frame.

    IoU: full-resolution mask against the renderer's exact ball mask (coverage >= 1/2).
    Velocity errors only for frames >= 5 frames after the floor phase began or a bounce.
    """
    ious, pos, vflow, vkf = [], [], [], []
    run_len = 0  # frames since the floor phase began or the last wall bounce
    last_v = None
    for st, fr, res, sc in render_run(segmenter, speed, **kw):
        assert res.ok, res.detail
        v = st.ball_velocity[:2]
        if st.ball_phase != "floor":
            run_len, last_v = 0, None
            continue
        bounced = last_v is not None and np.dot(v, last_v) < 0.99 * np.dot(last_v, last_v)
        run_len = 0 if bounced else run_len + 1
        last_v = v
        gt = fr.truth.ball_mask
        m = res.full_resolution_mask(gt.shape[1], gt.shape[0])
        ious.append((m & gt).sum() / (m | gt).sum())
        assert len(res.centroids) == 1, f"expected one obstacle at t={st.t:.3f}, got {len(res.centroids)}"
        pos.append(np.linalg.norm(res.centroids[0] - st.ball_position[:2]))
        if run_len >= 5:
            sp = np.linalg.norm(v)
            vflow.append(np.linalg.norm(res.velocities_flow[0] - v) / sp)
            vkf.append(np.linalg.norm(res.velocities_kf[0] - v) / sp)
    return np.array(ious), np.array(pos), np.array(vflow), np.array(vkf)



def aruco_floor(markers, side=0.3, res=0.005, extent=3.6):
    """Floor texture (grey, white-bordered ArUco DICT_4X4_50 markers) and its origin, res.

    markers: {id: (x, y) centre [m]}.
    """
    n = int(round(extent / res))
    tex = np.full((n, n, 3), 150, np.uint8)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    px = int(round(side / res))
    quiet = px // 4
    for mid, (x, y) in markers.items():
        img = cv2.aruco.generateImageMarker(dictionary, mid, px)
        img = cv2.copyMakeBorder(img, quiet, quiet, quiet, quiet, cv2.BORDER_CONSTANT, value=255)
        col = int(round(x / res - 0.5)) - img.shape[1] // 2
        row = int(round((extent - y) / res - 0.5)) - img.shape[0] // 2
        tex[row:row + img.shape[0], col:col + img.shape[1]] = img[..., None]
    return tex, (0.0, 0.0), res
