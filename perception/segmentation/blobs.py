"""Score map -> obstacle blobs: threshold, morphology, connected components.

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
    """One connected obstacle region in the working-resolution image.

    Attributes:
        label: its value in :attr:`Blobs.labels`.
        area: pixel count [px^2].
        bbox: (x, y, w, h) [px].
        centroid: (u, v) [px] at the working resolution (pixel centres at integers).
    """

    label: int
    area: int
    bbox: tuple[int, int, int, int]
    centroid: tuple[float, float]


@dataclass(frozen=True)
class Blobs:
    """The blobs of one frame, largest first; ``labels`` int32 (h, w), 0 = none."""

    labels: NDArray[np.int32]
    blobs: list[Blob]

    @property
    def mask(self) -> NDArray[np.bool_]:
        """bool (h, w): pixels of the kept blobs."""
        keep = np.zeros(int(self.labels.max()) + 1, bool)
        keep[[b.label for b in self.blobs]] = True
        keep[0] = False
        return keep[self.labels]


def _clean(binary: NDArray[np.uint8]) -> NDArray[np.uint8]:
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, _KERNEL)
    return cv2.morphologyEx(binary, cv2.MORPH_CLOSE, _KERNEL)


def _components(binary: NDArray[np.uint8], min_area: int, max_blobs: int) -> Blobs:
    _, labels, stats, cents = cv2.connectedComponentsWithStats(binary, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = [int(k) + 1 for k in np.argsort(-areas, kind="stable") if areas[k] >= min_area][:max_blobs]
    blobs = [
        Blob(k, int(stats[k, cv2.CC_STAT_AREA]), tuple(int(v) for v in stats[k, :4]), (float(cents[k, 0]), float(cents[k, 1])))
        for k in order
    ]
    return Blobs(labels, blobs)


def extract_blobs(
    score: NDArray[np.uint8],
    threshold: int = 128,
    exclude: NDArray[np.bool_] | None = None,
    min_area: int = 8,
    max_blobs: int = 4,
    relative_threshold: float | None = None,
) -> Blobs:
    """Blobs of ``score >= threshold``, cleaned by a 3x3 opening and closing.

    Args:
        score: uint8 (h, w) obstacle evidence.
        threshold: detection threshold on ``score``.
        exclude: bool (h, w) pixels that are never obstacle (the robot), or None.
        min_area: smallest blob kept [px^2, working resolution].
        max_blobs: at most this many blobs (the largest) are kept.
        relative_threshold: when set, each detected blob's neighbourhood is re-cut at this
            fraction of the blob's own peak (95th percentile): a motion-blurred edge at
            half coverage has half the contrast of the blob's core, whatever that is.
    """
    if exclude is not None:
        score = np.where(exclude, np.uint8(0), score)
    found = _components(_clean(cv2.threshold(score, threshold - 1, 255, cv2.THRESH_BINARY)[1]), min_area, max_blobs)
    if relative_threshold is None or not found.blobs:
        return found
    h, w = score.shape
    recut = np.zeros_like(score)
    for b in found.blobs:
        x, y, bw, bh = b.bbox
        m = 2 + max(bw, bh) // 4
        x0, y0, x1, y1 = max(x - m, 0), max(y - m, 0), min(x + bw + m, w), min(y + bh + m, h)
        roi = score[y0:y1, x0:x1]
        peak = float(np.percentile(roi[found.labels[y0:y1, x0:x1] == b.label], 95))
        cut = max(relative_threshold * peak, float(threshold) / 2)
        np.maximum(recut[y0:y1, x0:x1], cv2.threshold(roi, cut - 0.5, 255, cv2.THRESH_BINARY)[1], out=recut[y0:y1, x0:x1])
    return _components(_clean(recut), min_area, max_blobs)
