"""Pinhole model of the overhead camera: projection, exact plane homographies, pixel rays.

Frames: world x right, y up, z up [m]. With no tilt the camera looks straight down with
image u along world +x and image v along world -y (row 0 = largest y, as in
:class:`go2_safety.config.ArenaConfig`). ``R`` maps world to camera coordinates,
``X_cam = R (X_world - C)`` with ``C`` the camera centre. Pixels (u right, v down) [px].

Without distortion the floor (any horizontal plane z = z0) maps to the image by the
exact homography ``H_z0 = K [r1, r2, r3 z0 + t]`` with ``t = -R C``. With distortion the
homography applies to undistorted pixels (:meth:`OverheadCamera.undistort`).
"""

from __future__ import annotations

import cv2
import numpy as np

from go2_safety.config.camera import CameraConfig
from go2_safety.errors import InputError

#: World-to-camera rotation of a camera looking straight down, image top toward +y.
_LOOK_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def default_intrinsics(width: int, height: int) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) [px] of the simulated camera: f = 0.75 * height, principal point at the centre.

    At the default 3.2 m mount over a 640 x 480 image this sees about 5.7 m x 4.3 m of floor,
    the 3.6 m arena and its walls with a margin.
    """
    f = 0.75 * height
    return (f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def tilt_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """World-to-camera rotation of a downward camera tilted by roll/pitch/yaw about its own axes [rad]."""
    rx, _ = cv2.Rodrigues(np.array([pitch, 0.0, 0.0]))
    ry, _ = cv2.Rodrigues(np.array([0.0, roll, 0.0]))
    rz, _ = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))
    return rz @ ry @ rx @ _LOOK_DOWN


class OverheadCamera:
    """Pinhole camera at ``position`` (3,) [m] with rotation ``R`` (3, 3), intrinsics and optional distortion."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        intrinsics: tuple[float, float, float, float] | None = None,
        position: tuple[float, float, float] = (1.8, 1.8, 3.2),
        rotation: np.ndarray | None = None,
        distortion: tuple[float, ...] = (),
    ) -> None:
        if width < 16 or height < 16:
            raise InputError(f"image size must be at least 16 x 16 px, got {width} x {height}")
        self.width, self.height = int(width), int(height)
        fx, fy, cx, cy = intrinsics or default_intrinsics(width, height)
        if fx <= 0 or fy <= 0:
            raise InputError(f"focal lengths must be positive, got fx={fx}, fy={fy}")
        self.K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        self.C = np.asarray(position, dtype=float).reshape(3)
        self.R = _LOOK_DOWN.copy() if rotation is None else np.asarray(rotation, dtype=float)
        if self.R.shape != (3, 3) or not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6):
            raise InputError("rotation must be a 3x3 orthonormal matrix (world -> camera)")
        self.t = -self.R @ self.C
        self.dist = np.asarray(distortion, dtype=float)
        if self.dist.size not in (0, 4, 5, 8, 12, 14):
            raise InputError("distortion must have 0, 4, 5, 8, 12 or 14 coefficients (OpenCV layout)")
        self.has_distortion = bool(self.dist.size and np.any(self.dist != 0.0))

    @classmethod
    def from_config(cls, cfg: CameraConfig, tilt: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> "OverheadCamera":
        """The simulated camera of ``cfg`` (mount_xy, mount_height, intrinsics, distortion, size), optionally tilted (roll, pitch, yaw) [rad]."""
        return cls(
            width=cfg.width,
            height=cfg.height,
            intrinsics=cfg.intrinsics,
            position=(cfg.mount_xy[0], cfg.mount_xy[1], cfg.mount_height),
            rotation=tilt_rotation(*tilt),
            distortion=cfg.distortion,
        )

    @property
    def focal(self) -> float:
        """Mean focal length [px]."""
        return 0.5 * (self.K[0, 0] + self.K[1, 1])

    # --- projections -------------------------------------------------------------------
    def project(self, points: np.ndarray, distort: bool = True) -> np.ndarray:
        """World points (N, 3) [m] -> pixels (N, 2) [px], distorted as in the image unless ``distort=False``.

        Points must be in front of the camera.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        cam = pts @ self.R.T + self.t
        if np.any(cam[:, 2] <= 1e-9):
            raise InputError("cannot project points behind the camera")
        if distort and self.has_distortion:
            rvec, _ = cv2.Rodrigues(self.R)
            uv, _ = cv2.projectPoints(pts, rvec, self.t, self.K, self.dist)
            return uv.reshape(-1, 2)
        uvw = cam @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3]

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) -> ideal pinhole pixels (N, 2) [px] (identity without distortion)."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if not self.has_distortion:
            return px.copy()
        return cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.dist, P=self.K).reshape(-1, 2)

    def plane_to_pixel_homography(self, z: float = 0.0) -> np.ndarray:
        """Exact 3x3 homography from (x, y, 1) on the plane z [m] to undistorted (u, v, 1)."""
        M = np.column_stack([self.R[:, 0], self.R[:, 1], self.R[:, 2] * z + self.t])
        H = self.K @ M
        return H / H[2, 2]

    def pixel_to_plane_homography(self, z: float = 0.0) -> np.ndarray:
        """Exact 3x3 homography from undistorted (u, v, 1) to (x, y, 1) on the plane z [m]."""
        H = np.linalg.inv(self.plane_to_pixel_homography(z))
        return H / H[2, 2]

    def pixel_to_plane(self, pixels: np.ndarray, z: float = 0.0) -> np.ndarray:
        """Pixels (N, 2) [px] (distorted, as in the image) -> points (N, 2) on the plane z [m]."""
        und = self.undistort(pixels)
        h = np.column_stack([und, np.ones(len(und))]) @ self.pixel_to_plane_homography(z).T
        return h[:, :2] / h[:, 2:3]

    def pixel_rays(self) -> np.ndarray:
        """Unit world-frame ray directions through every ideal pixel centre, shape (H, W, 3) float32."""
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        pix = np.stack([u, v, np.ones_like(u)], axis=-1)
        cam = pix @ np.linalg.inv(self.K).T
        world = cam @ self.R  # R^T applied to each row vector
        world /= np.linalg.norm(world, axis=-1, keepdims=True)
        return world.astype(np.float32)

    def distortion_maps(self) -> tuple[np.ndarray, np.ndarray] | None:
        """cv2.remap maps (H, W) float32 giving, for each distorted output pixel, its ideal pixel; None if undistorted."""
        if not self.has_distortion:
            return None
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        und = self.undistort(np.column_stack([u.ravel(), v.ravel()]))
        return (und[:, 0].reshape(u.shape).astype(np.float32), und[:, 1].reshape(u.shape).astype(np.float32))

    def metres_per_pixel(self, z: float = 0.0) -> float:
        """Approximate floor footprint of one pixel at height z under the camera [m/px]."""
        return (self.C[2] - z) / self.focal


def calibrated_camera_config(cam: CameraConfig) -> CameraConfig:
    """``cam`` as an ordinary calibrated camera: for ``source: sim`` without a homography or floor
    points, the simulated camera's exact pixel -> floor homography and its intrinsics filled in
    (what a lab calibration writes); any other camera section is returned unchanged.

    Perception knows no simulator: this is how the simulator hands it its camera
    (:class:`perception.geometry.CameraModel.from_config` of the result).
    """
    if cam.source != "sim" or cam.homography is not None or cam.floor_points:
        return cam
    sim = OverheadCamera.from_config(cam)
    h = sim.pixel_to_plane_homography(0.0)
    k = sim.K
    return cam.replace(homography=tuple(tuple(float(v) for v in row) for row in h),
                       intrinsics=cam.intrinsics or (float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])))
