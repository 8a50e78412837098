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
) -> Blobs:
    """Blobs of ``score >= threshold``, cleaned by a 3x3 opening and closing.

    Args:
        score: uint8 (h, w) obstacle evidence.
        threshold: detection threshold on ``score``.
        exclude: bool (h, w) pixels that are never obstacle (the robot), or None.
        min_area: smallest blob kept [px^2, working resolution].
        max_blobs: at most this many blobs (the largest) are kept.
    """
    if exclude is not None:
        score = np.where(exclude, np.uint8(0), score)
    binary = cv2.threshold(score, threshold - 1, 255, cv2.THRESH_BINARY)[1]
    return _components(_clean(binary), min_area, max_blobs)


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


def refine_blobs(image: NDArray[np.uint8], found: Blobs, background: NDArray[np.uint8] | None = None,
                 margin: int = 3) -> list[RefinedBlob]:
    """Sub-pixel edges of each blob by unmixing obstacle and floor colour.

    The obstacle colour is the median of the blob's core (the blob eroded once); the floor
    colour is ``background`` (an empty-arena image) when given, else the median of the
    ring of pixels just outside the blob. Coverage is computed in the blob's bounding box
    grown by ``margin`` px, and only near the detection (its dilation by ``margin``).
    """
    h, w = found.labels.shape
    out = []
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    for b in found.blobs:
        x, y, bw, bh = b.bbox
        x0, y0 = max(x - margin - 2, 0), max(y - margin - 2, 0)
        x1, y1 = min(x + bw + margin + 2, w), min(y + bh + margin + 2, h)
        det = (found.labels[y0:y1, x0:x1] == b.label).astype(np.uint8)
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
