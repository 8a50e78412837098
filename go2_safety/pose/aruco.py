"""Robot pose from the ArUco marker on its back, seen by the overhead camera.

The marker's four corners are detected (sub-pixel) in the full-resolution frame and mapped
through the camera calibration onto the horizontal plane at the marker's height
(``CameraModel.pixel_to_floor(..., height)``, the plane trick perception uses for the ball's
centre). The marker centre is the mean of the mapped corners (exact: the plane map is
projective and the corners lie on that plane); its heading is the mean direction of its
top and bottom edges. The robot's pose follows from ``pose.aruco.yaw_offset`` and
``offset_xy``. Each pose is stamped with its frame's capture stamp, so pose and obstacles
come from the same instant.
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np

from go2_safety.config import Config
from go2_safety.errors import ConfigError
from go2_safety.pose.types import PoseSample, PoseTracker
from go2_safety.scene.camera import calibrated_camera_config
from perception.geometry import CameraModel

log = logging.getLogger(__name__)


def make_detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    if not hasattr(cv2.aruco, dictionary):
        raise ConfigError(f"pose.aruco.dictionary: unknown ArUco dictionary {dictionary!r} (e.g. DICT_4X4_50)")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.minMarkerPerimeterRate = 0.02
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)


class ArucoPoseSource:
    """``on_frame(stamp, image)`` detects the marker and adds the robot's arena pose to ``tracker``.

    Args:
        cfg: the whole Config (``pose.aruco`` and ``camera`` for the calibration).
        camera: a :class:`perception.geometry.CameraModel` (default: from ``cfg.camera``; an
            uncalibrated ``source: sim`` camera gets the simulated camera's calibration).
    """

    name = "aruco"

    def __init__(self, cfg: Config, camera=None, max_extrapolation_s: float = 0.1) -> None:
        self.cfg = cfg.pose.aruco
        self.camera = camera or CameraModel.from_config(calibrated_camera_config(cfg.camera))
        self.camera.plane_homography(self.cfg.height_m)  # fails now (ConfigError) if the centre is unknown
        self.detector = make_detector(self.cfg.dictionary)
        self.tracker = PoseTracker(max_extrapolation_s)
        self.width, self.height = cfg.camera.width, cfg.camera.height
        self.detections = 0
        self.misses = 0

    def start(self) -> "ArucoPoseSource":
        return self

    def detect(self, gray: np.ndarray) -> np.ndarray | None:
        """(4, 2) raw pixel corners of the robot's marker (top-left, top-right, bottom-right, bottom-left) or None."""
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None:
            return None
        for c, i in zip(corners, ids.ravel()):
            if int(i) == self.cfg.marker_id:
                return np.asarray(c, dtype=np.float64).reshape(4, 2)
        return None

    def _roi(self, stamp: float, shape) -> tuple[int, int, int, int] | None:
        """Pixel window (u0, v0, u1, v1) around the marker predicted from the last pose (None: no recent pose)."""
        last = self.tracker.latest()
        if last is None or abs(stamp - last.stamp) > 0.2:
            return None
        pred = self.tracker.at(stamp)
        try:
            centre = self.camera.floor_to_pixel(np.array([[pred.x, pred.y]]), self.cfg.height_m)[0]
            edge = self.camera.floor_to_pixel(np.array([[pred.x + self.cfg.size_m, pred.y]]), self.cfg.height_m)[0]
        except ValueError:
            return None
        half = int(np.ceil(1.6 * np.linalg.norm(edge - centre) + 8))
        u, v = int(round(centre[0])), int(round(centre[1]))
        u0, v0, u1, v1 = max(u - half, 0), max(v - half, 0), min(u + half, shape[1]), min(v + half, shape[0])
        return (u0, v0, u1, v1) if u1 - u0 > 16 and v1 - v0 > 16 else None

    def pose_from_corners(self, corners_px: np.ndarray) -> tuple[float, float, float] | None:
        """Robot (x, y, yaw) [m, m, rad] from the marker's pixel corners; None if the square's size is off by > 25 %."""
        w = self.camera.pixel_to_floor(corners_px, self.cfg.height_m)
        sides = np.linalg.norm(w - np.roll(w, -1, axis=0), axis=1)
        if not np.all(np.abs(sides / self.cfg.size_m - 1.0) < 0.25):
            return None
        centre = w.mean(axis=0)
        d = (w[1] - w[0]) + (w[2] - w[3])
        yaw = math.atan2(d[1], d[0]) + self.cfg.yaw_offset
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.cfg.offset_xy
        return (float(centre[0] + c * ox - s * oy), float(centre[1] + s * ox + c * oy), math.remainder(yaw, math.tau))

    def on_frame(self, stamp: float, image) -> PoseSample | None:
        """Detect in one frame (JPEG/PNG bytes or a BGR/gray array); returns the pose found, if any."""
        if image is None:
            return None
        if isinstance(image, (bytes, bytearray, memoryview)):
            gray = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_GRAYSCALE)
        else:
            arr = np.asarray(image)
            gray = cv2.cvtColor(arr, cv2.COLOR_BGR2GRAY) if arr.ndim == 3 else arr
        if gray is None:
            self.misses += 1
            return None
        corners = None
        roi = self._roi(stamp, gray.shape)
        if roi is not None:  # search near the predicted marker first (a few times faster), then the frame
            u0, v0, u1, v1 = roi
            c = self.detect(gray[v0:v1, u0:u1])
            corners = None if c is None else c + np.array([u0, v0], dtype=np.float64)
        if corners is None:
            corners = self.detect(gray)
        pose = None if corners is None else self.pose_from_corners(corners)
        if pose is None:
            self.misses += 1
            if self.misses == 1 or self.misses % 100 == 0:
                log.warning("ArUco: marker %d not found in the frame at %.3f s (%d misses)",
                            self.cfg.marker_id, stamp, self.misses)
            return None
        self.detections += 1
        sample = PoseSample(float(stamp), *pose, self.name)
        self.tracker.update(sample)
        return sample

    def pose_at(self, t: float) -> PoseSample | None:
        return self.tracker.at(t)

    def close(self) -> None:
        return None
