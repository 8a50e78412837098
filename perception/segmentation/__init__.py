"""Segmentation: BGR frame -> obstacle score map, behind one interface.

A :class:`Segmenter` maps a BGR uint8 (h, w, 3) working-resolution image to a uint8 (h, w)
score and says where to cut it; :mod:`perception.segmentation.blobs` does the rest the
same way for all: morphology, connected components, then sub-pixel edges by unmixing
obstacle and floor colour (a motion-blurred or anti-aliased edge pixel is a mixture).
Chosen by ``perception.segmenter``: ``prompt`` (colour histogram from operator clicks),
``background`` (difference to the empty arena) or ``cnn`` (small torch network).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray


class Segmenter(Protocol):
    """``threshold``: detection cut on the score. ``background``: BGR (h, w, 3) image of the
    empty floor used to refine blob edges, or None (then the floor colour around each blob
    is used)."""

    threshold: int
    background: NDArray[np.uint8] | None

    def score(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """uint8 (h, w) obstacle evidence of a BGR uint8 (h, w, 3) image."""
        ...

    def update(self, image: NDArray[np.uint8], obstacle: NDArray[np.bool_], robot: NDArray[np.bool_] | None) -> None:
        """Called after each frame with the final obstacle mask and the robot mask (may learn)."""
        ...
