"""Background subtraction against the empty arena.

Score = the largest per-channel absolute difference to the background image; blobs are
detected at ``threshold``. The background image is also the floor colour behind each
pixel when the blob edges are refined (``background`` attribute).

The background comes from ``perception.background_image`` or, if that is empty, from the
first frame; pixels hidden by the robot in that frame are filled in from later frames as
soon as the robot has moved off them (the robot itself never enters the model).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray


class BackgroundSegmenter:
    """Args:
        background: BGR uint8 (h, w, 3) empty-arena image at the working resolution, or
            None to take the first frame.
        threshold: detection threshold on the difference [grey levels].
    """

    def __init__(self, background: NDArray[np.uint8] | None = None, threshold: int = 40) -> None:
        self.threshold = int(threshold)
        self.background = None if background is None else background.copy()
        self.unknown: NDArray[np.bool_] | None = None

    def score(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        if self.background is None:
            return np.zeros(image.shape[:2], np.uint8)
        b, g, r = cv2.split(cv2.absdiff(image, self.background))
        score = cv2.max(cv2.max(b, g), r)
        if self.unknown is not None:
            score[self.unknown] = 0
        return score

    def update(self, image: NDArray[np.uint8], obstacle: NDArray[np.bool_], robot: NDArray[np.bool_] | None) -> None:
        if self.background is None:
            self.background = image.copy()
            self.unknown = robot.copy() if robot is not None else None
            return
        if self.unknown is None or not self.unknown.any():
            return
        fill = self.unknown & ~obstacle & (~robot if robot is not None else True)
        self.background[fill] = image[fill]
        self.unknown &= ~fill
