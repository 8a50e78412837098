"""Camera geometry: optional intrinsics/distortion and the pixel -> floor homography.

Pixels are (u right, v down) [px] in the full-resolution camera image; floor points are
world (x, y) [m] on the plane z = 0. With intrinsics, pixels are undistorted before the
homography is applied (the homography then maps *undistorted* pixels to the floor).

Raised objects (a ball's centre 0.11 m up, the robot's back) are seen at a parallax: the
ray through an object point at height z meets the floor further from the camera. With the
camera centre C = (cx, cy, H) known, the map from a pixel to the point at height z on that
pixel's ray is the floor homography followed by a scaling about (cx, cy) by s = (H - z) / H
(see :meth:`CameraModel.plane_homography`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.config.camera import CameraConfig
from go2_safety.errors import ConfigError, InputError

Mat3 = NDArray[np.float64]


def _points(a: ArrayLike, name: str) -> NDArray[np.float64]:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 2:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"{name}: expected shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name}: contains NaN or inf")
    return p


def apply_homography(h: Mat3, pts: ArrayLike) -> NDArray[np.float64]:
    """Map (N, 2) points through the 3x3 homography ``h``; returns (N, 2)."""
    p = _points(pts, "points")
    q = p @ h[:, :2].T + h[:, 2]
    w = q[:, 2:3]
    if np.any(np.abs(w) < 1e-12):
        raise InputError("a point maps to infinity (it lies on the homography's horizon line)")
    return q[:, :2] / w


@dataclass(frozen=True)
class HomographyFit:
    """Result of a calibration fit.

    Attributes:
        homography: 3x3 pixel -> floor map (undistorted pixels).
        rms_px: RMS reprojection error of the points used [px].
        max_px: largest reprojection error [px].
        residuals_px: per-point reprojection error, shape (N,) [px].
        inliers: bool (N,), False for points RANSAC rejected.
    """

    homography: Mat3
    rms_px: float
    max_px: float
    residuals_px: NDArray[np.float64]
    inliers: NDArray[np.bool_]


def fit_homography(pixels: ArrayLike, floor: ArrayLike, ransac_px: float | None = None) -> HomographyFit:
    """Fit the pixel -> floor homography to N >= 4 correspondences.

    The fit minimises the reprojection error in the image (floor -> pixel, Levenberg-
    Marquardt refined by OpenCV) and is then inverted, so ``rms_px`` is the error an
    operator sees when the floor points are drawn back on the image.

    Args:
        pixels: (N, 2) image points [px] (undistorted when the camera has intrinsics).
        floor: (N, 2) floor points [m].
        ransac_px: RANSAC inlier threshold [px]; None for plain least squares (N >= 4),
            which also is what is used for exactly 4 points.
    """
    px = _points(pixels, "pixels")
    fl = _points(floor, "floor points")
    if px.shape[0] != fl.shape[0]:
        raise InputError(f"got {px.shape[0]} pixels but {fl.shape[0]} floor points: give them in pairs")
    if px.shape[0] < 4:
        raise InputError(f"a homography needs >= 4 point pairs, got {px.shape[0]}")
    method = cv2.RANSAC if (ransac_px is not None and px.shape[0] > 4) else 0
    f2p, mask = cv2.findHomography(fl, px, method, ransac_px or 3.0)
    if f2p is None or not np.all(np.isfinite(f2p)) or abs(np.linalg.det(f2p)) < 1e-12:
        raise InputError(
            "the points do not determine a homography: check that no 3 of them are collinear "
            "and that each pixel is paired with its floor point"
        )
    res = np.linalg.norm(apply_homography(f2p, fl) - px, axis=1)
    # only RANSAC drops points; a plain least-squares fit uses (and reports) all of them (OpenCV's mask
    # for method 0 flags points beyond the threshold, which would hide the worst ones from rms_px)
    inl = mask.ravel().astype(bool) if (mask is not None and method == cv2.RANSAC) else np.ones(len(px), bool)
    p2f = np.linalg.inv(f2p)
    p2f /= p2f[2, 2]
    used = res[inl]
    return HomographyFit(p2f, float(np.sqrt(np.mean(used**2))), float(used.max()), res, inl)


class CameraModel:
    """Pixel <-> floor maps of one overhead camera.

    Args:
        homography: 3x3 map from (undistorted) pixels to floor (x, y) [m].
        intrinsics: (fx, fy, cx, cy) [px] or None.
        distortion: OpenCV distortion coefficients or () (needs intrinsics).
        centre: camera centre (x, y, z) [m] in the world, needed for raised objects. When
            None and intrinsics are given it is recovered from the homography.
    """

    def __init__(
        self,
        homography: ArrayLike,
        intrinsics: tuple[float, float, float, float] | None = None,
        distortion: tuple[float, ...] = (),
        centre: tuple[float, float, float] | None = None,
    ) -> None:
        h = np.asarray(homography, dtype=np.float64)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-15:
            raise InputError(f"homography must be a finite invertible 3x3 matrix, got shape {h.shape}")
        self.homography: Mat3 = h / h[2, 2]
        self.inverse: Mat3 = np.linalg.inv(self.homography)
        self.K: Mat3 | None = None
        self.dist: NDArray[np.float64] | None = None
        if intrinsics is not None:
            fx, fy, cx, cy = intrinsics
            self.K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
            if distortion:
                self.dist = np.asarray(distortion, dtype=np.float64)
        if centre is None and self.K is not None:
            centre = camera_centre_from_homography(self.homography, self.K)
        self.centre = None if centre is None else tuple(float(c) for c in centre)

    @classmethod
    def from_config(cls, cam: CameraConfig) -> "CameraModel":
        """Build from ``camera``: its homography, else a fit to its floor_points.

        The camera centre comes from the homography when intrinsics are known, else from
        ``mount_xy`` / ``mount_height``. A simulated camera is calibrated like any other: the
        simulator fills in its exact homography and intrinsics
        (``go2_safety.scene.calibrated_camera_config``).
        """
        intrinsics = cam.intrinsics
        if cam.homography is not None:
            h = np.asarray(cam.homography, dtype=np.float64)
        elif cam.floor_points:
            px = np.array([p.pixel for p in cam.floor_points], dtype=np.float64)
            fl = np.array([p.floor for p in cam.floor_points], dtype=np.float64)
            model = cls(np.eye(3), intrinsics, cam.distortion)
            h = fit_homography(model.undistort(px), fl).homography
        else:
            sim = (" (camera.source sim: go2_safety.scene.calibrated_camera_config(cfg.camera) gives the "
                   "simulated camera's calibration)") if cam.source == "sim" else ""
            raise ConfigError(
                "camera: neither homography nor floor_points is set; run `go2-safety calibrate IMAGE "
                f"--points ...` (or --aruco ...) and use the config it writes{sim}"
            )
        centre = None if intrinsics is not None else (*cam.mount_xy, cam.mount_height)
        return cls(h, intrinsics, cam.distortion, centre)

    # -- distortion -----------------------------------------------------------------
    def undistort(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) raw image pixels -> undistorted pixels (identity without distortion)."""
        p = _points(pixels, "pixels")
        if self.dist is None:
            return p
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
        out = cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, self.dist, None, None, self.K, crit)
        return out.reshape(-1, 2).astype(np.float64)

    def distort(self, pixels: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) undistorted pixels -> raw image pixels (identity without distortion)."""
        p = _points(pixels, "pixels")
        if self.dist is None:
            return p
        norm = np.c_[(p - self.K[:2, 2]) / np.diag(self.K)[:2], np.ones(len(p))]
        out, _ = cv2.projectPoints(norm.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
        return out.reshape(-1, 2).astype(np.float64)

    # -- planes ---------------------------------------------------------------------
    def plane_homography(self, height: float = 0.0) -> Mat3:
        """3x3 map from undistorted pixels to the (x, y) [m] of the ray's point at ``height``."""
        if height == 0.0:
            return self.homography
        if self.centre is None:
            raise ConfigError(
                "camera: objects above the floor need the camera centre: give camera.intrinsics "
                "(the centre is then recovered from the homography) or camera.mount_xy/mount_height"
            )
        cx, cy, ch = self.centre
        if not 0.0 <= height < ch:
            raise InputError(f"height {height} m must lie between the floor and the camera ({ch} m)")
        s = (ch - height) / ch
        scale = np.array([[s, 0.0, (1 - s) * cx], [0.0, s, (1 - s) * cy], [0.0, 0.0, 1.0]])
        return scale @ self.homography

    def pixel_to_floor(self, pixels: ArrayLike, height: float = 0.0) -> NDArray[np.float64]:
        """(N, 2) raw pixels -> (N, 2) world (x, y) [m] of the ray's point at ``height`` [m]."""
        return apply_homography(self.plane_homography(height), self.undistort(pixels))

    def floor_to_pixel(self, xy: ArrayLike, height: float = 0.0) -> NDArray[np.float64]:
        """(N, 2) world (x, y) [m] at ``height`` [m] -> (N, 2) raw image pixels."""
        return self.distort(apply_homography(np.linalg.inv(self.plane_homography(height)), xy))


def camera_centre_from_homography(p2f: Mat3, K: Mat3) -> tuple[float, float, float]:
    """Camera centre (x, y, z) [m] from the pixel -> floor homography and intrinsics K.

    floor -> pixel = K [r1 r2 t] up to scale; the centre is -R^T t with r3 = r1 x r2 and
    the sign chosen so that the camera is above the floor (z > 0).
    """
    m = np.linalg.inv(K) @ np.linalg.inv(p2f)
    lam = 2.0 / (np.linalg.norm(m[:, 0]) + np.linalg.norm(m[:, 1]))
    r1, r2, t = lam * m[:, 0], lam * m[:, 1], lam * m[:, 2]
    if t[2] < 0:  # the floor must lie in front of the camera
        r1, r2, t = -r1, -r2, -t
    r = np.stack([r1, r2, np.cross(r1, r2)], axis=1)
    u, _, vt = np.linalg.svd(r)  # nearest rotation
    r = u @ vt
    c = -r.T @ t
    return (float(c[0]), float(c[1]), float(abs(c[2])))
