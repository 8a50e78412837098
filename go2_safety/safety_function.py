"""The interface every safety function h(x, t) offers to the planners.

Implemented by analytic functions (``go2_safety.planning.constraints``) and by the Poisson
``poisson_h.SafetyField``. Positions are world coordinates in metres, times in seconds
(absolute, on the same clock as the field's own time stamps). h >= 0 is the safe set;
h is in metres for the Poisson fields (slope 1 m/m at the boundary by construction).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray


@runtime_checkable
class SafetyFunction(Protocol):
    """h(p, t) with its spatial gradient and time derivative, vectorised over points.

    ``points`` has shape (M, d) (d = 2 for the floor); ``t`` is a scalar or shape (M,).
    """

    def value(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        """h at each point, shape (M,)."""
        ...

    def gradient(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        """dh/dp at each point, shape (M, d)."""
        ...

    def time_derivative(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        """dh/dt at each point, shape (M,); zero for static functions."""
        ...
