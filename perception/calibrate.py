"""Calibration: floor points (typed or ArUco markers) -> pixel -> floor homography.

Used by ``go2-safety calibrate IMAGE --points U,V,X,Y ... | --aruco ID:X,Y ...``, which
writes the homography and the points into a config file and reports the reprojection
error (pixels, the floor points drawn back on the image by the fitted homography).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from go2_safety.errors import InputError
from perception.geometry import CameraModel, HomographyFit, fit_homography


@dataclass(frozen=True)
class Correspondence:
    """A calibration point: raw image pixel (u, v) [px], floor (x, y) [m], a label."""

    pixel: tuple[float, float]
    floor: tuple[float, float]
    label: str


def parse_point(text: str) -> Correspondence:
    """``"U,V,X,Y"`` -> a correspondence (pixel (U, V) [px], floor (X, Y) [m])."""
    try:
        u, v, x, y = (float(t) for t in text.split(","))
    except ValueError:
        raise InputError(f"--points {text!r}: expected U,V,X,Y (pixel u, v [px], floor x, y [m]), e.g. 80,420,0,0") from None
    return Correspondence((u, v), (x, y), f"point {text}")


def parse_marker(text: str) -> tuple[int, tuple[float, float]]:
    """``"ID:X,Y"`` -> (marker id, floor position of its centre (X, Y) [m])."""
    try:
        mid, xy = text.split(":")
        x, y = (float(t) for t in xy.split(","))
        return int(mid), (x, y)
    except ValueError:
        raise InputError(f"--aruco {text!r}: expected ID:X,Y (marker id, its centre on the floor [m]), e.g. 7:0.5,0.5") from None


def _diagonal_intersection(c: NDArray[np.float64]) -> tuple[float, float]:
    """Centre of a marker seen in perspective: where its diagonals cross (corners (4, 2))."""
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    denom = r[0] * s[1] - r[1] * s[0]
    if abs(denom) < 1e-9:
        m = c.mean(axis=0)
        return float(m[0]), float(m[1])
    t = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / denom
    x = p + t * r
    return float(x[0]), float(x[1])


def detect_markers(image: NDArray[np.uint8], markers: dict[int, tuple[float, float]],
                   dictionary: str = "DICT_4X4_50") -> list[Correspondence]:
    """Find the listed ArUco markers; their centres pair with the given floor positions.

    Raises InputError naming the markers that were not found.
    """
    if not hasattr(cv2.aruco, dictionary):
        raise InputError(f"unknown ArUco dictionary {dictionary!r} (e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = det.detectMarkers(gray)
    found = {} if ids is None else {int(i): c.reshape(4, 2).astype(np.float64) for i, c in zip(ids.ravel(), corners)}
    missing = sorted(set(markers) - set(found))
    if missing:
        raise InputError(f"ArUco marker(s) {missing} not found in the image ({dictionary}; found {sorted(found)}): "
                         "check the ids, the dictionary and that the markers are in view and in focus")
    return [Correspondence(_diagonal_intersection(found[m]), markers[m], f"marker {m}") for m in sorted(markers)]


def calibrate(points: list[Correspondence], camera: CameraModel | None = None,
              ransac_px: float | None = 3.0) -> HomographyFit:
    """Fit the homography to the correspondences (pixels undistorted by ``camera`` first)."""
    if len(points) < 4:
        raise InputError(f"calibration needs >= 4 floor points, got {len(points)}")
    px = np.array([p.pixel for p in points], dtype=np.float64)
    if camera is not None:
        px = camera.undistort(px)
    return fit_homography(px, np.array([p.floor for p in points], dtype=np.float64), ransac_px)
