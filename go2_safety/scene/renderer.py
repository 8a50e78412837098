"""Overhead-camera renderer of the dodgeball scene (OpenCV drawing, numpy ray casting).

The static part (floor texture, lighting, walls, ramp) is drawn once. Each frame copies
it, draws the red ball and then the robot (dark grey box with a yellow head marker; it
hides the part of the ball behind it, also in the ball's ground-truth mask), adds
sensor noise and encodes JPEG. The ball is ray cast exactly: a pixel's coverage is the
anti-aliased fraction of its ray that hits the sphere, averaged over sub-samples of the
exposure (motion blur along the velocity). The frame is stamped at mid-exposure.

With a :class:`RobotMarker` the robot carries an ArUco marker (black square in a white
quiet zone one module wide) on its back, drawn by a perspective warp onto the top face; its
image "right" points along the robot's heading (minus ``yaw_offset``), its "up" to the left.

Ground truth per frame: ball and robot state, the projection of the ball centre, the
coverage-weighted ball centroid, binary ball and robot masks, and the exact floor
homography (constant per camera). Noise comes from a bank of precomputed noise images
(drawn per frame by a seeded generator) so that rendering stays within a few ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from go2_safety.errors import InputError
from go2_safety.scene.camera import OverheadCamera
from go2_safety.scene.footprint import footprint_corners
from go2_safety.scene.scenario import ScenarioConfig
from go2_safety.scene import variations as var
from go2_safety.scene.world import WorldState

FLOOR_BGR = (150, 128, 112)  # blue-grey foam tiles
OUTSIDE_BGR = (92, 92, 92)  # concrete around the arena
WALL_TOP_BGR = (225, 225, 220)
WALL_SIDE_BGR = (180, 182, 178)
RAMP_TOP_BGR = (120, 150, 170)  # painted plywood
RAMP_SIDE_BGR = (80, 100, 115)
ROBOT_TOP_BGR = (62, 62, 66)
ROBOT_SIDE_BGR = (40, 40, 42)
ROBOT_MARKER_BGR = (30, 210, 245)  # yellow head marker
_NOISE_BANK = 8


@dataclass(frozen=True)
class RobotMarker:
    """An ArUco marker on the robot's back.

    Attributes:
        dictionary: OpenCV dictionary name (e.g. 'DICT_4X4_50'); marker_id: its id.
        size_m: side of the black square [m]; height_m: its height above the floor [m].
        yaw_offset: robot heading minus the marker's x axis heading [rad].
        offset_xy: robot centre minus marker centre in the body frame (x fwd, y left) [m].
    """

    dictionary: str = "DICT_4X4_50"
    marker_id: int = 7
    size_m: float = 0.22
    height_m: float = 0.40
    yaw_offset: float = 0.0
    offset_xy: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_config(cls, cfg) -> "RobotMarker":
        """From a ``pose.aruco`` config section."""
        return cls(cfg.dictionary, cfg.marker_id, cfg.size_m, cfg.height_m, cfg.yaw_offset, tuple(cfg.offset_xy))

    def image(self, px_per_module: int = 8) -> np.ndarray:
        """The marker with its white quiet zone, uint8 (n, n) (255 white)."""
        if not hasattr(cv2.aruco, self.dictionary):
            raise InputError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        modules = d.markerSize + 2
        core = cv2.aruco.generateImageMarker(d, self.marker_id, modules * px_per_module)
        return cv2.copyMakeBorder(core, px_per_module, px_per_module, px_per_module, px_per_module,
                                  cv2.BORDER_CONSTANT, value=255)

    def world_corners(self, pose, with_quiet_zone: bool = True) -> np.ndarray:
        """(4, 3) world corners [m] (image top-left, top-right, bottom-right, bottom-left) at a robot pose."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        modules = d.markerSize + 2
        side = self.size_m * (modules + 2) / modules if with_quiet_zone else self.size_m
        x, y, yaw = (float(v) for v in pose)
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.offset_xy
        cx, cy = x - (c * ox - s * oy), y - (s * ox + c * oy)
        a = yaw - self.yaw_offset
        ca, sa = math.cos(a), math.sin(a)
        local = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]]) * side  # (right, up) of the image
        xy = np.column_stack([cx + ca * local[:, 0] - sa * local[:, 1], cy + sa * local[:, 0] + ca * local[:, 1]])
        return np.column_stack([xy, np.full(4, self.height_m)])


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame. Pixels (u, v) [px]; world [m], [m/s], [rad]."""

    stamp: float  # mid-exposure time [s]
    ball_position: np.ndarray  # (3,)
    ball_velocity: np.ndarray  # (3,)
    ball_phase: str
    robot_pose: np.ndarray  # (3,) x, y, yaw
    robot_velocity: np.ndarray  # (3,) vx, vy, wz
    ball_center_px: np.ndarray  # (2,) projection of the ball centre
    ball_centroid_px: np.ndarray | None  # (2,) coverage-weighted centroid of the visible ball; None if unseen
    ball_mask: np.ndarray  # (H, W) bool, visible coverage >= 0.5
    robot_mask: np.ndarray  # (H, W) bool
    floor_homography: np.ndarray  # (3, 3) undistorted pixel -> floor (z = 0)


@dataclass(frozen=True)
class RenderedFrame:
    bgr: np.ndarray  # (H, W, 3) uint8
    jpeg: bytes
    stamp: float  # [s]
    truth: FrameTruth


def _box_corners(cx: float, cy: float, yaw: float, length: float, width: float, z0: float, z1: float) -> np.ndarray:
    """Corners (8, 3) [m] of a yawed box on a footprint: first the 4 bottom, then the 4 top (same order)."""
    xy = footprint_corners((cx, cy, yaw), length, width)
    return np.vstack([np.column_stack([xy, np.full(4, z0)]), np.column_stack([xy, np.full(4, z1)])])


class SceneRenderer:
    """Renders :class:`WorldState` s of one scenario through one camera."""

    def __init__(self, scenario: ScenarioConfig, camera: OverheadCamera, jpeg_quality: int = 90,
                 robot_marker: RobotMarker | None = None) -> None:
        if not 10 <= jpeg_quality <= 100:
            raise InputError(f"jpeg_quality must be in [10, 100], got {jpeg_quality}")
        self.robot_marker = robot_marker
        self._marker_img = robot_marker.image() if robot_marker is not None else None
        self.scenario, self.camera, self.jpeg_quality = scenario, camera, int(jpeg_quality)
        rc = scenario.render
        self._rng = np.random.default_rng(rc.seed + 1)
        self._rays = camera.pixel_rays()
        self._gain = self._lighting()
        self.background = self._draw_background()
        self._maps = camera.distortion_maps()
        self.floor_homography = camera.pixel_to_plane_homography(0.0)
        self._noise = self._noise_bank(rc.noise_sigma)

    # --- static part ---------------------------------------------------------------
    def _lighting(self) -> np.ndarray:
        cam, rc = self.camera, self.scenario.render
        u, v = np.meshgrid(np.linspace(-1, 1, cam.width), np.linspace(-1, 1, cam.height))
        gain = 1.0 - rc.vignetting * (u * u + v * v) / 2.0 + rc.light_gradient * 0.5 * u
        return gain.astype(np.float32)

    def _floor_texture(self) -> tuple[np.ndarray, np.ndarray]:
        """Floor image in world coordinates at 6 mm/px over the visible floor, and the homography from it to the image."""
        sc, cam, rng = self.scenario, self.camera, np.random.default_rng(self.scenario.render.seed)
        res, tile = 0.006, 0.6
        xmin, ymin, xmax, ymax = sc.safe_region
        corners = np.array([[0, 0], [cam.width, 0], [0, cam.height], [cam.width, cam.height]], float)
        h = np.column_stack([corners, np.ones(4)]) @ cam.pixel_to_plane_homography(0.0).T
        seen = h[:, :2] / h[:, 2:3] if np.all(h[:, 2] > 0) else np.full((4, 2), np.nan)
        lo = np.nan_to_num(np.maximum(np.nanmin(seen, axis=0), [xmin - 4.0, ymin - 4.0]) - 0.1, nan=xmin - 4.0)
        hi = np.nan_to_num(np.minimum(np.nanmax(seen, axis=0), [xmax + 4.0, ymax + 4.0]) + 0.1, nan=xmax + 4.0)
        x0, y0 = float(lo[0]), float(lo[1])
        nx, ny = int(math.ceil((hi[0] - x0) / res)), int(math.ceil((hi[1] - y0) / res))
        jj, ii = np.meshgrid(np.arange(nx, dtype=np.float32), np.arange(ny, dtype=np.float32))
        x, y = x0 + (jj + 0.5) * res, y0 + (ny - 1 - ii + 0.5) * res
        tx, ty = np.floor((x - xmin) / tile).astype(int), np.floor((y - ymin) / tile).astype(int)
        shade = rng.normal(0.0, 6.0, size=(64, 64)).astype(np.float32)[tx % 64, ty % 64]
        seam = (np.minimum((x - xmin) % tile, (y - ymin) % tile) < 0.006)
        inside = (x > xmin) & (x < xmax) & (y > ymin) & (y < ymax)
        base = np.where(inside[..., None], np.array(sc.render.floor_bgr, np.float32), np.array(OUTSIDE_BGR, np.float32))
        grain = cv2.GaussianBlur(rng.normal(0.0, 10.0, size=(ny, nx)).astype(np.float32), (0, 0), 1.0)
        if sc.render.floor_texture == "tiles":
            pattern = shade * inside - 25.0 * (seam & inside)
        else:
            pattern = var.floor_pattern(sc.render.floor_texture, x, y, inside, rng)
        img = base + (pattern + grain)[..., None]
        img = np.clip(img, 0, 255).astype(np.uint8)
        # texture pixel (j, i) -> world (x, y): x = x0 + (j + 0.5) res, y = y0 + (ny - 0.5 - i) res
        tex_to_world = np.array([[res, 0.0, x0 + 0.5 * res], [0.0, -res, y0 + (ny - 0.5) * res], [0.0, 0.0, 1.0]])
        return img, self.camera.plane_to_pixel_homography(0.0) @ tex_to_world

    def _fill_solid(self, img: np.ndarray, points: np.ndarray, top: np.ndarray, side_bgr, top_bgr) -> None:
        """Draw a convex solid: its projected hull in the side colour, then its top face."""
        hull = cv2.convexHull(np.round(self.camera.project(points, distort=False) * 16).astype(np.int32))
        cv2.fillConvexPoly(img, hull, side_bgr, cv2.LINE_AA, shift=4)
        face = np.round(self.camera.project(top, distort=False) * 16).astype(np.int32)
        cv2.fillConvexPoly(img, face, top_bgr, cv2.LINE_AA, shift=4)

    def _draw_background(self) -> np.ndarray:
        sc, cam = self.scenario, self.camera
        tex, H = self._floor_texture()
        img = cv2.warpPerspective(tex, H, (cam.width, cam.height), flags=cv2.INTER_LINEAR)
        xmin, ymin, xmax, ymax = sc.safe_region
        w, hw = sc.wall_thickness, sc.wall_height
        walls = [(xmin - w, ymin - w, xmax + w, ymin), (xmin - w, ymax, xmax + w, ymax + w),
                 (xmin - w, ymin, xmin, ymax), (xmax, ymin, xmax + w, ymax)]
        ramp = sc.ramp.corners()
        wedge = np.vstack([ramp, ramp[2:] * [1.0, 1.0, 0.0]])
        self._fill_solid(img, wedge, ramp, RAMP_SIDE_BGR, RAMP_TOP_BGR)
        for k in range(1, 6):  # plank seams across the slope
            a, b = ramp[0] + (ramp[3] - ramp[0]) * k / 6, ramp[1] + (ramp[2] - ramp[1]) * k / 6
            pa, pb = np.round(cam.project(np.vstack([a, b]), distort=False) * 16).astype(np.int32)
            cv2.line(img, tuple(pa), tuple(pb), RAMP_SIDE_BGR, 1, cv2.LINE_AA, shift=4)
        for x0, y0, x1, y1 in walls:
            box = _box_corners((x0 + x1) / 2, (y0 + y1) / 2, 0.0, x1 - x0, y1 - y0, 0.0, hw)
            self._fill_solid(img, box, box[4:], WALL_SIDE_BGR, WALL_TOP_BGR)
        img = np.clip(img.astype(np.float32) * self._gain[..., None], 0, 255).astype(np.uint8)
        self._draw_distractors(img)
        return img

    def _draw_distractors(self, img: np.ndarray) -> None:
        """Static distractors (``render.distractors``) and their shadows, into the background."""
        rc = self.scenario.render
        if rc.shadows > 0:
            polys = []
            for d in rc.distractors:
                if d.kind == "ball":
                    r = 0.5 * d.size[0]
                    polys.append(var.ellipse_points(d.centre[0] + rc.light_slope[0] * r, d.centre[1] + rc.light_slope[1] * r,
                                                    2 * r, 2 * r, 0.0))
                elif d.kind == "shell":
                    polys.append(var.shadow_polygon(var.dome_points(*d.centre, d.size[0], d.size[1], d.height, d.yaw),
                                                    rc.light_slope))
            for poly in polys:
                var.darken(img, self.camera, [poly], rc.shadows)
        for d in rc.distractors:
            if d.kind == "mat":
                xy = footprint_corners((*d.centre, d.yaw), *d.size)
                px = self.camera.project(np.column_stack([xy, np.zeros(4)]), distort=False)
                u, v = np.clip(np.round(px.mean(axis=0)).astype(int), 0, [self.camera.width - 1, self.camera.height - 1])
                colour = tuple(float(k) * float(self._gain[v, u]) for k in d.colour_bgr)
                cv2.fillConvexPoly(img, np.round(px * 16).astype(np.int32), colour, cv2.LINE_AA, shift=4)
            elif d.kind == "ball":
                r = 0.5 * d.size[0]
                self._draw_ball(img, np.array([d.centre[0], d.centre[1], r]), np.zeros(3), radius=r, colour=d.colour_bgr)
            else:
                self._draw_shell(img, np.array([d.centre[0], d.centre[1], 0.0]), np.zeros(3),
                                 (d.size[0], d.size[1], d.height), d.colour_bgr, d.yaw)

    def _noise_bank(self, sigma: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Pairs (positive part, negative part) of Gaussian noise images, uint8 (H, W, 3)."""
        if sigma <= 0.0:
            return []
        rng = np.random.default_rng(self.scenario.render.seed + 2)
        bank = []
        for _ in range(_NOISE_BANK):
            n = np.clip(np.round(rng.normal(0.0, sigma, size=self.background.shape)), -255, 255)
            bank.append((np.maximum(n, 0).astype(np.uint8), np.maximum(-n, 0).astype(np.uint8)))
        return bank

    # --- dynamic part --------------------------------------------------------------
    def _draw_robot(self, img: np.ndarray, mask: np.ndarray, pose: np.ndarray) -> None:
        L, W, Ht = self.scenario.robot_size
        box = _box_corners(pose[0], pose[1], pose[2], L, W, 0.0, Ht)
        hull = cv2.convexHull(np.round(self.camera.project(box, distort=False) * 16).astype(np.int32))
        cv2.fillConvexPoly(img, hull, ROBOT_SIDE_BGR, cv2.LINE_AA, shift=4)
        cv2.fillConvexPoly(mask, hull, 1, cv2.LINE_8, shift=4)
        top = np.round(self.camera.project(box[4:], distort=False) * 16).astype(np.int32)
        cv2.fillConvexPoly(img, top, ROBOT_TOP_BGR, cv2.LINE_AA, shift=4)
        head = np.array([[pose[0] + 0.32 * L * math.cos(pose[2]), pose[1] + 0.32 * L * math.sin(pose[2]), Ht]])
        hp = self.camera.project(head, distort=False)[0]
        rad = 0.06 * self.camera.focal / (self.camera.C[2] - Ht)
        cv2.circle(img, tuple(np.round(hp * 16).astype(int)), int(round(rad * 16)), ROBOT_MARKER_BGR, -1,
                   cv2.LINE_AA, shift=4)
        if self.robot_marker is not None:
            self._draw_marker(img, pose)

    def _draw_marker(self, img: np.ndarray, pose: np.ndarray) -> None:
        """Warp the ArUco marker (with its quiet zone) onto the robot's back, anti-aliased."""
        mk = self._marker_img
        n = mk.shape[0]
        dst = self.camera.project(self.robot_marker.world_corners(pose), distort=False).astype(np.float32)
        u0, v0 = np.floor(dst.min(axis=0)).astype(int) - 1
        u1, v1 = np.ceil(dst.max(axis=0)).astype(int) + 2
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, img.shape[1]), min(v1, img.shape[0])
        if u1 <= u0 or v1 <= v0:
            return
        src = np.array([[0, 0], [n, 0], [n, n], [0, n]], np.float32) - 0.5
        H = cv2.getPerspectiveTransform(src, dst - np.array([u0, v0], np.float32))
        size = (u1 - u0, v1 - v0)
        tex = cv2.warpPerspective(mk.astype(np.float32), H, size, flags=cv2.INTER_LINEAR)
        cover = cv2.warpPerspective(np.ones_like(mk, np.float32), H, size, flags=cv2.INTER_LINEAR)
        shade = (22.0 + tex * (232.0 - 22.0) / 255.0)[..., None]
        roi = img[v0:v1, u0:u1].astype(np.float32)
        img[v0:v1, u0:u1] = np.clip(roi * (1.0 - cover[..., None]) + shade * cover[..., None], 0, 255).astype(np.uint8)

    def _draw_ball(self, img: np.ndarray, pos: np.ndarray, vel: np.ndarray, radius: float | None = None,
                   colour: tuple[int, int, int] | None = None) -> tuple[np.ndarray, int, int] | None:
        """Composite the blurred ball into img; returns (coverage (h, w) float32, u0, v0) of its ROI, or None if unseen."""
        cam, te = self.camera, self.scenario.render.exposure_s
        r = self.scenario.ball.radius if radius is None else radius
        f = cam.focal
        depth = cam.C[2] - pos[2]
        rad_px = f * r / max(depth - r, 1e-3)
        blur_px = f * float(np.linalg.norm(vel)) * te / max(depth, 1e-3)
        n = int(np.clip(math.ceil(blur_px / 0.5), 1, 24)) if te > 0 else 1
        taus = (np.arange(n) + 0.5) / n * te - 0.5 * te if n > 1 else np.zeros(1)
        centres = pos[None, :] + taus[:, None] * vel[None, :]
        cam_pts = centres @ cam.R.T + cam.t
        if np.any(cam_pts[:, 2] <= r):
            return None
        pix = cam_pts @ cam.K.T
        pix = pix[:, :2] / pix[:, 2:3]
        margin = rad_px * 1.3 + 2
        u0 = int(max(0, math.floor(pix[:, 0].min() - margin)))
        u1 = int(min(cam.width, math.ceil(pix[:, 0].max() + margin) + 1))
        v0 = int(max(0, math.floor(pix[:, 1].min() - margin)))
        v1 = int(min(cam.height, math.ceil(pix[:, 1].max() + margin) + 1))
        if u0 >= u1 or v0 >= v1:
            return None
        rays = self._rays[v0:v1, u0:u1]  # (h, w, 3)
        cover = np.zeros(rays.shape[:2], np.float32)
        shade = np.zeros(rays.shape[:2], np.float32)
        for c in centres:
            w = (c - cam.C).astype(np.float32)
            along = rays @ w  # (h, w) distance along the ray to the closest approach [m]
            d2 = float(w @ w) - along * along
            dist = np.sqrt(np.maximum(d2, 0.0))
            a = np.clip((r - dist) * f / np.maximum(along, 1e-3) + 0.5, 0.0, 1.0)
            cover += a
            shade += a * (0.55 + 0.45 * np.sqrt(np.clip(1.0 - (dist / r) ** 2, 0.0, 1.0)))
        cover /= n
        shade /= n
        return self._composite(img, cover, shade, u0, v0, self.scenario.ball.colour_bgr if colour is None else colour)

    def _composite(self, img: np.ndarray, cover: np.ndarray, shade: np.ndarray, u0: int, v0: int,
                   colour_bgr: tuple[int, int, int]) -> tuple[np.ndarray, int, int]:
        """Blend an object of coverage/shade (h, w) at (u0, v0) into img; returns (cover, u0, v0)."""
        v1, u1 = v0 + cover.shape[0], u0 + cover.shape[1]
        colour = np.array(colour_bgr, np.float32) * self._gain[v0:v1, u0:u1, None]
        roi = img[v0:v1, u0:u1].astype(np.float32)
        out = roi * (1.0 - cover[..., None]) + colour * shade[..., None]
        img[v0:v1, u0:u1] = np.clip(out, 0, 255).astype(np.uint8)
        return cover, u0, v0

    def _draw_shell(self, img: np.ndarray, pos: np.ndarray, vel: np.ndarray, size: tuple[float, float, float],
                    colour: tuple[int, int, int], yaw: float | None = None) -> tuple[np.ndarray, int, int] | None:
        """Composite a turtle-shell dome (length, width, height [m]) standing at pos[:2], blurred along vel.

        Its length axis points along the velocity (it slides head first), or along ``yaw``."""
        te = self.scenario.render.exposure_s
        speed = float(np.hypot(vel[0], vel[1]))
        if yaw is None:
            yaw = math.atan2(vel[1], vel[0]) if speed > 1e-6 else 0.0
        blur_px = speed * te / self.camera.metres_per_pixel(0.0)
        n = int(np.clip(math.ceil(blur_px / 0.5), 1, 24)) if te > 0 else 1
        taus = (np.arange(n) + 0.5) / n * te - 0.5 * te if n > 1 else np.zeros(1)
        centres = pos[None, :2] + taus[:, None] * np.asarray(vel[:2])[None, :]
        got = var.shell_coverage(self.camera, centres, size, yaw)
        if got is None:
            return None
        cover, shade, u0, v0 = got
        return self._composite(img, cover, shade, u0, v0, colour)

    def _draw_shadows(self, img: np.ndarray, state: WorldState) -> None:
        """Soft shadows of the moving obstacle and the robot on the floor (``render.shadows``)."""
        rc, sc = self.scenario.render, self.scenario
        L, W, Ht = sc.robot_size
        pose = state.robot_pose
        box = _box_corners(pose[0], pose[1], pose[2], L, W, 0.0, Ht)
        polys = [var.shadow_polygon(box, rc.light_slope)]
        p = state.ball_position
        if rc.obstacle_shape == "shell":
            v = state.ball_velocity
            yaw = math.atan2(v[1], v[0]) if float(np.hypot(v[0], v[1])) > 1e-6 else 0.0
            polys.append(var.shadow_polygon(var.dome_points(p[0], p[1], *rc.shell_size, yaw), rc.light_slope))
        else:
            r = sc.ball.radius
            polys.append(var.ellipse_points(p[0] + rc.light_slope[0] * p[2], p[1] + rc.light_slope[1] * p[2], 2 * r, 2 * r, 0.0))
        for poly in polys:
            var.darken(img, self.camera, [poly], rc.shadows)

    def render(self, state: WorldState) -> RenderedFrame:
        """Render a state; its time is the frame stamp (mid-exposure) [s]."""
        cam = self.camera
        img = self.background.copy()
        rc = self.scenario.render
        robot_mask = np.zeros((cam.height, cam.width), np.uint8)
        if rc.shadows > 0:
            self._draw_shadows(img, state)
        if rc.obstacle_shape == "shell":
            ball = self._draw_shell(img, state.ball_position, state.ball_velocity, rc.shell_size, self.scenario.ball.colour_bgr)
        else:
            ball = self._draw_ball(img, state.ball_position, state.ball_velocity)
        # the robot's body (0.4 m tall) is nearer the camera than the ball wherever their images overlap
        self._draw_robot(img, robot_mask, state.robot_pose)
        cover, u0, v0 = ball if ball is not None else (np.zeros((0, 0), np.float32), 0, 0)
        cover = cover * (1 - robot_mask[v0:v0 + cover.shape[0], u0:u0 + cover.shape[1]])
        if self._maps is not None:
            full = np.zeros((cam.height, cam.width), np.float32)
            full[v0:v0 + cover.shape[0], u0:u0 + cover.shape[1]] = cover
            img = cv2.remap(img, *self._maps, cv2.INTER_LINEAR)
            cover, u0, v0 = cv2.remap(full, *self._maps, cv2.INTER_LINEAR), 0, 0
            robot_mask = cv2.remap(robot_mask, *self._maps, cv2.INTER_NEAREST)
        gain = var.frame_gain(rc, state.t)
        if gain is not None:
            img = var.apply_gain(img, gain)
        if self._noise:
            pos, neg = self._noise[int(self._rng.integers(len(self._noise)))]
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise InputError("JPEG encoding failed")
        total = float(cover.sum())
        centroid = None
        if total > 1e-6:
            rows, cols = cover.sum(axis=1), cover.sum(axis=0)
            centroid = np.array([u0 + float(np.arange(cols.size) @ cols) / total,
                                 v0 + float(np.arange(rows.size) @ rows) / total])
        ball_mask = np.zeros((cam.height, cam.width), bool)
        ball_mask[v0:v0 + cover.shape[0], u0:u0 + cover.shape[1]] = cover >= 0.5
        truth = FrameTruth(
            stamp=state.t,
            ball_position=state.ball_position,
            ball_velocity=state.ball_velocity,
            ball_phase=state.ball_phase,
            robot_pose=state.robot_pose,
            robot_velocity=state.robot_velocity,
            ball_center_px=cam.project(state.ball_position[None, :])[0],
            ball_centroid_px=centroid,
            ball_mask=ball_mask,
            robot_mask=robot_mask.astype(bool),
            floor_homography=self.floor_homography,
        )
        return RenderedFrame(bgr=img, jpeg=buf.tobytes(), stamp=state.t, truth=truth)
