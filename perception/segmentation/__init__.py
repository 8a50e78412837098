"""Segmentation: BGR frame -> obstacle score map, behind one interface.

A :class:`Segmenter` maps a BGR uint8 (h, w, 3) working-resolution image to a uint8 (h, w)
score and says how to cut it (``threshold``, optional per-blob ``relative_threshold``);
:func:`perception.segmentation.blobs.extract_blobs` does the rest the same way for all.
Chosen by ``perception.segmenter``: ``prompt`` (colour histogram from operator clicks),
``background`` (difference to the empty arena) or ``cnn`` (small torch network).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray


class Segmenter(Protocol):
    threshold: int
    relative_threshold: float | None

    def score(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """uint8 (h, w) obstacle evidence of a BGR uint8 (h, w, 3) image."""
        ...

    def update(self, image: NDArray[np.uint8], obstacle: NDArray[np.bool_], robot: NDArray[np.bool_] | None) -> None:
        """Called after each frame with the final obstacle mask and the robot mask (may learn)."""
        ...
