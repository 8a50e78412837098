"""Score map -> obstacle blobs: threshold, morphology, outer contours; sub-pixel edges.

Every segmenter produces a uint8 score map (obstacle evidence 0..255 at the working
resolution) and the threshold that separates obstacle from floor; this module turns it
into blobs the same way for all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


@dataclass(frozen=True)
class Blob:
    """One connected obstacle region in the working-resolution image (holes filled).

    Attributes:
        area: pixel count [px^2].
        bbox: (x, y, w, h) [px].
        centroid: (u, v) [px] at the working resolution (pixel centres at integers).
        mask: bool (h, w) the blob's pixels inside ``bbox``.
        occluded: the blob touches the excluded region (the robot): part of it may be hidden.
    """

    area: int
    bbox: tuple[int, int, int, int]
    centroid: tuple[float, float]
    mask: NDArray[np.bool_]
    occluded: bool = False


def _clean(binary: NDArray[np.uint8]) -> NDArray[np.uint8]:
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, _KERNEL)
    return cv2.morphologyEx(binary, cv2.MORPH_CLOSE, _KERNEL)


def _touches(roi: NDArray[np.uint8], exclude: NDArray[np.bool_], x0: int, y0: int) -> bool:
    """Whether the blob ``roi`` (placed at x0, y0), grown by 2 px, meets ``exclude``."""
    h, w = exclude.shape
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + roi.shape[1], w), min(y0 + roi.shape[0], h)
    grown = cv2.dilate(roi, _KERNEL, iterations=2)[ya - y0:yb - y0, xa - x0:xb - x0]
    return bool(np.any(exclude[ya:yb, xa:xb] & (grown > 0)))


def extract_blobs(
    score: NDArray[np.uint8],
    threshold: int = 128,
    exclude: NDArray[np.bool_] | None = None,
    min_area: int = 8,
    max_blobs: int = 4,
) -> list[Blob]:
    """Blobs of ``score >= threshold``, cleaned by a 3x3 opening and closing, largest first.

    Regions are found by their outer contours (``cv2.findContours``, ~0.01 ms on 320x240
    against ~0.4 ms for connected-component labelling) and filled, so holes inside an
    obstacle count as obstacle.

    Args:
        score: uint8 (h, w) obstacle evidence.
        threshold: detection threshold on ``score``.
        exclude: bool (h, w) pixels that are never obstacle (the robot), or None.
        min_area: smallest blob kept [px^2, working resolution].
        max_blobs: at most this many blobs (the largest) are kept.
    """
    if exclude is not None:
        score = np.where(exclude, np.uint8(0), score)
    binary = _clean(cv2.threshold(score, threshold - 1, 255, cv2.THRESH_BINARY)[1])
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    blobs = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        roi = np.zeros((h + 4, w + 4), np.uint8)  # 2 px frame for the occlusion test
        cv2.drawContours(roi, [c - np.array([x - 2, y - 2], dtype=c.dtype)], -1, 1, -1)
        area = int(np.count_nonzero(roi))
        if area < min_area:
            continue
        m = cv2.moments(roi, binaryImage=True)
        centroid = (x - 2 + m["m10"] / m["m00"], y - 2 + m["m01"] / m["m00"])
        occluded = exclude is not None and _touches(roi, exclude, x - 2, y - 2)
        blobs.append(Blob(area, (x, y, w, h), centroid, roi[2:-2, 2:-2].astype(bool), occluded))
    blobs.sort(key=lambda b: -b.area)
    return blobs[:max_blobs]


def unmix_coverage(pixels: NDArray[np.float32], obstacle: NDArray[np.float32], floor: NDArray[np.float32]) -> NDArray[np.float32]:
    """Per-pixel obstacle coverage from the two-colour mixing model.

    A pixel that an obstacle covers by a fraction c shows ``a * obstacle + (1 - c) * floor``
    (``a`` absorbs the obstacle's shading, e.g. a ball's darker rim, and the exposure);
    (a, b = 1 - c) is the least-squares fit per pixel.

    Args:
        pixels: float32 (N, 3) colours.
        obstacle: float32 (3,) obstacle colour (any brightness).
        floor: float32 (N, 3) or (3,) floor colour behind each pixel.
    Returns:
        float32 (N,) coverage in [0, 1]; 0.5 where the two colours are (nearly) parallel
        and so cannot be told apart.
    """
    f = np.broadcast_to(floor, pixels.shape)
    bb = float(obstacle @ obstacle)
    bf = f @ obstacle
    ff = np.einsum("ij,ij->i", f, f)
    bp = pixels @ obstacle
    fp = np.einsum("ij,ij->i", f, pixels)
    det = bb * ff - bf * bf
    ok = det > 1e-3 * bb * ff
    b = np.where(ok, (bb * fp - bf * bp) / np.where(ok, det, 1.0), 0.5)
    return np.clip(1.0 - b, 0.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class RefinedBlob:
    """A blob's sub-pixel coverage.

    Attributes:
        blob: the detected blob.
        x0, y0: top-left of the coverage patch in the working image [px].
        coverage: float32 (h, w) coverage in [0, 1].
        centroid: coverage-weighted centroid (u, v) [px, working resolution].
    """

    blob: Blob
    x0: int
    y0: int
    coverage: NDArray[np.float32]
    centroid: tuple[float, float]


def refine_blobs(image: NDArray[np.uint8], blobs: list[Blob], background: NDArray[np.uint8] | None = None,
                 margin: int = 3) -> list[RefinedBlob]:
    """Sub-pixel edges of each blob by unmixing obstacle and floor colour.

    The obstacle colour is the median of the blob's core (the blob eroded once); the floor
    colour is ``background`` (an empty-arena image) when given, else the median of the
    ring of pixels just outside the blob. Coverage is computed in the blob's bounding box
    grown by ``margin`` + 2 px, and only near the detection (its dilation by ``margin``).
    """
    h, w = image.shape[:2]
    out = []
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    for b in blobs:
        x, y, bw, bh = b.bbox
        x0, y0 = max(x - margin - 2, 0), max(y - margin - 2, 0)
        x1, y1 = min(x + bw + margin + 2, w), min(y + bh + margin + 2, h)
        det = np.zeros((y1 - y0, x1 - x0), np.uint8)
        det[y - y0:y - y0 + bh, x - x0:x - x0 + bw] = b.mask
        near = cv2.dilate(det, grow).astype(bool)
        core = cv2.erode(det, _KERNEL).astype(bool)
        roi = image[y0:y1, x0:x1].astype(np.float32)
        obstacle = np.median(roi[core if core.any() else det.astype(bool)], axis=0)
        if background is not None:
            floor = background[y0:y1, x0:x1].astype(np.float32)[near]
        else:
            ring = ~near
            floor = np.median(roi[ring], axis=0) if ring.any() else np.median(roi.reshape(-1, 3), axis=0)
        cov = np.zeros(det.shape, np.float32)
        cov[near] = unmix_coverage(roi[near], obstacle, floor)
        cov[core] = np.maximum(cov[core], 0.5)  # the detected core is obstacle whatever its colour
        tot = float(cov.sum())
        if tot <= 0:
            continue
        vv, uu = np.mgrid[y0:y1, x0:x1]
        out.append(RefinedBlob(b, x0, y0, cov, (float((uu * cov).sum() / tot), float((vv * cov).sum() / tot))))
    return out
