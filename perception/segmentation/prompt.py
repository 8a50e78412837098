"""Prompt-based colour model: the operator clicks on and off the obstacle.

As one prompts a Track-Anything model, the operator gives positive pixels (on the
obstacle) and negative pixels (floor, walls, the ramp) on one image. A hue-saturation
histogram of the obstacle is learned from disks around the positive clicks, a background
histogram from disks around the negative clicks plus the rest of the image, and each
frame is scored by back-projecting the ratio P(obstacle | colour) (``cv2.calcBackProject``);
:mod:`perception.segmentation.blobs` then applies the morphology.

Limit: hue and saturation cannot tell a grey or black obstacle from a grey floor; use the
background or CNN segmenter for those.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.errors import InputError

H_BINS, S_BINS = 30, 32
_RANGES = [0, 180, 0, 256]


def _hist(hsv: NDArray[np.uint8], mask: NDArray[np.uint8]) -> NDArray[np.float32]:
    h = cv2.calcHist([hsv], [0, 1], mask, [H_BINS, S_BINS], _RANGES).astype(np.float32)
    # smooth over one bin (hue wraps around), so unseen neighbouring colours are not zero
    h = np.concatenate([h[-1:], h, h[:1]], axis=0)
    h = cv2.GaussianBlur(h, (3, 3), 0.8, borderType=cv2.BORDER_REPLICATE)[1:-1]
    return h / max(float(h.sum()), 1.0)


def _disks(shape: tuple[int, int], points: NDArray[np.float64], radius: float) -> NDArray[np.uint8]:
    m = np.zeros(shape, np.uint8)
    for u, v in points:
        cv2.circle(m, (int(round(u)), int(round(v))), max(int(round(radius)), 1), 255, -1)
    return m


class PromptSegmenter:
    """Colour-histogram back-projection learned from click prompts.

    Args:
        image: BGR uint8 (h, w, 3) prompt image at the working resolution.
        positive, negative: (N, 2) click pixels (u, v) at the working resolution.
        radius: disk radius around each click [px, working resolution].
        prior: assumed obstacle share of the pixels not clicked [-]; lowers false alarms.
    """

    threshold = 128
    background = None

    def __init__(self, image: NDArray[np.uint8], positive: ArrayLike, negative: ArrayLike = (),
                 radius: float = 3.0, prior: float = 0.5) -> None:
        pos = np.asarray(positive, dtype=np.float64).reshape(-1, 2)
        neg = np.asarray(negative, dtype=np.float64).reshape(-1, 2)
        if len(pos) == 0:
            raise InputError("the prompt segmenter needs at least one positive prompt "
                             "(perception.positive_prompts: pixels on the obstacle)")
        h, w = image.shape[:2]
        for name, pts in (("positive", pos), ("negative", neg)):
            if len(pts) and (pts.min() < 0 or np.any(pts[:, 0] >= w) or np.any(pts[:, 1] >= h)):
                raise InputError(f"a {name} prompt lies outside the {w}x{h} prompt image")
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        on = _disks((h, w), pos, radius)
        around = cv2.dilate(on, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (4 * int(radius) + 1,) * 2))
        off = cv2.bitwise_or(cv2.bitwise_not(around), _disks((h, w), neg, 2 * radius))
        p_on, p_off = _hist(hsv, on), _hist(hsv, off)
        ratio = p_on / (p_on + p_off * (1 - prior) / prior + 1e-9)
        self.ratio = np.clip(ratio * 255.0, 0, 255).astype(np.float32)

    def score(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        return cv2.calcBackProject([hsv], [0, 1], self.ratio, _RANGES, 1.0)

    def update(self, image, obstacle, robot) -> None:  # the colour model stays as prompted
        return None
