"""Analytic safety functions h(p, t) with gradients, and the checked query the planners use.

Every class here implements :class:`go2_safety.safety_function.SafetyFunction`: points
``p`` of shape (M, d) [m], times ``t`` scalar or (M,) [s]; ``value`` -> (M,),
``gradient`` -> (M, d) [1 per m of h], ``time_derivative`` -> (M,) [h per s].
The planners accept these and any other object with the same three methods (e.g. the
Poisson ``poisson_h.SafetyField``) through :func:`query`, which checks what comes back.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.errors import InputError
from go2_safety.planning.field_query import field_value_gradient
from go2_safety.safety_function import SafetyFunction

Array = NDArray[np.float64]


def _points(points: ArrayLike, d: int) -> Array:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == d:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != d:
        raise InputError(f"points must have shape (M, {d}), got {p.shape}")
    return p


class TwoLobe:
    """Paper Ex. 1: h(p) = -b^4 + ||p - r1||^2 ||p - r2||^2 with r1 = (a, c2), r2 = (a, -c2).

    A Cassini oval; for b < c2 the unsafe set is two lobes around r1 and r2 (2-D, static).
    Defaults are the paper's printed a = 3, b = 1.05 a, c2 = 4; ``examples.ex1_h`` uses
    c2 = 2 (see :mod:`go2_safety.planning.examples` for why).
    """

    def __init__(self, a: float = 3.0, b: float | None = None, c2: float = 4.0) -> None:
        self.r1 = np.array([a, c2], dtype=np.float64)
        self.r2 = np.array([a, -c2], dtype=np.float64)
        self.b = 1.05 * a if b is None else float(b)

    def value(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        p = _points(points, 2)
        d1 = np.sum((p - self.r1) ** 2, axis=1)
        d2 = np.sum((p - self.r2) ** 2, axis=1)
        return d1 * d2 - self.b**4

    def gradient(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        p = _points(points, 2)
        e1, e2 = p - self.r1, p - self.r2
        d1 = np.sum(e1**2, axis=1, keepdims=True)
        d2 = np.sum(e2**2, axis=1, keepdims=True)
        return 2.0 * e1 * d2 + 2.0 * e2 * d1

    def time_derivative(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        return np.zeros(_points(points, 2).shape[0])


class HalfSpace:
    """h(p) = offset - normal . p (static), e.g. Ex. 2's h = 1 - x: ``HalfSpace([1.0], 1.0)``."""

    def __init__(self, normal: ArrayLike, offset: float) -> None:
        self.normal = np.atleast_1d(np.asarray(normal, dtype=np.float64))
        if self.normal.ndim != 1 or not np.all(np.isfinite(self.normal)):
            raise InputError(f"HalfSpace: normal must be a finite vector, got {normal!r}")
        self.offset = float(offset)

    def value(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        return self.offset - _points(points, self.normal.size) @ self.normal

    def gradient(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        p = _points(points, self.normal.size)
        return np.broadcast_to(-self.normal, p.shape).copy()

    def time_derivative(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        return np.zeros(_points(points, self.normal.size).shape[0])


class MovingDisk:
    """Outside of a disk moving at constant velocity: h(p, t) = ||p - c(t)|| - radius [m].

    c(t) = center + velocity * (t - t0); center [m] (2,), velocity [m/s] (2,), radius [m].
    """

    def __init__(self, center: ArrayLike, velocity: ArrayLike, radius: float, t0: float = 0.0) -> None:
        self.center = np.asarray(center, dtype=np.float64).reshape(2)
        self.velocity = np.asarray(velocity, dtype=np.float64).reshape(2)
        if radius <= 0:
            raise InputError(f"MovingDisk: radius must be > 0 m, got {radius!r}")
        self.radius = float(radius)
        self.t0 = float(t0)

    def _offset(self, points: ArrayLike, t: ArrayLike) -> tuple[Array, Array]:
        p = _points(points, 2)
        tt = np.broadcast_to(np.asarray(t, dtype=np.float64), (p.shape[0],))
        e = p - (self.center + np.outer(tt - self.t0, self.velocity))
        return e, np.maximum(np.linalg.norm(e, axis=1), 1e-12)

    def value(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        _, r = self._offset(points, t)
        return r - self.radius

    def gradient(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        e, r = self._offset(points, t)
        return e / r[:, None]

    def time_derivative(self, points: ArrayLike, t: ArrayLike = 0.0) -> Array:
        return -self.gradient(points, t) @ self.velocity


def as_list(h: SafetyFunction | Sequence[SafetyFunction], count: int) -> list[SafetyFunction]:
    """Normalise one h or a sequence of ``count`` h's; InputError if the count or type is wrong."""
    hs = list(h) if isinstance(h, (list, tuple)) else [h]
    if len(hs) != count:
        raise InputError(
            f"expected {count} safety function(s), got {len(hs)}; the planner was built with num_h={count}"
        )
    for f in hs:
        if type(f) in _CHECKED_TYPES:
            continue
        if not all(callable(getattr(f, name, None)) for name in ("value", "gradient", "time_derivative")):
            raise InputError(
                f"{type(f).__name__} is not a SafetyFunction: it needs value/gradient/time_derivative(points, t)"
            )
        if all(callable(getattr(type(f), name, None)) for name in ("value", "gradient", "time_derivative")):
            _CHECKED_TYPES.add(type(f))  # the class defines all three: later instances pass at once
    return hs


_CHECKED_TYPES: set[type] = set()


def query(h: SafetyFunction, points: Array, t: ArrayLike, gradient: bool = True) -> tuple[Array, Array | None]:
    """h and dh/dp at points (M, d) and times (M,) or scalar, with shapes and finiteness checked.

    A ``poisson_h.SafetyField`` is queried in one compiled pass (:mod:`.field_query`)."""
    fast = field_value_gradient(h, points, t)
    if fast is not None:
        return fast if gradient else (fast[0], None)
    m, d = points.shape
    val = np.asarray(h.value(points, t), dtype=np.float64)
    if val.shape != (m,):
        raise InputError(
            f"{type(h).__name__}.value returned shape {val.shape} for {m} points; it must return (M,) = ({m},)"
        )
    if not np.all(np.isfinite(val)):
        bad = points[~np.isfinite(val)][:3].tolist()
        raise InputError(f"{type(h).__name__}.value returned NaN/inf at points {bad}")
    if not gradient:
        return val, None
    grad = np.asarray(h.gradient(points, t), dtype=np.float64)
    if grad.shape != (m, d):
        raise InputError(
            f"{type(h).__name__}.gradient returned shape {grad.shape} for {m} points; "
            f"it must return (M, d) = ({m}, {d})"
        )
    if not np.all(np.isfinite(grad)):
        raise InputError(f"{type(h).__name__}.gradient returned NaN/inf")
    return val, grad


def query_rate(h: SafetyFunction, points: Array, t: ArrayLike) -> Array:
    """dh/dt at points (M, d) and times (M,) or scalar: shape (M,) [h per s], shape and finiteness checked."""
    hdot = np.asarray(h.time_derivative(points, t), dtype=np.float64).reshape(-1)
    if hdot.shape != (points.shape[0],) or not np.all(np.isfinite(hdot)):
        raise InputError(f"{type(h).__name__}.time_derivative must return a finite (M,) array")
    return hdot
