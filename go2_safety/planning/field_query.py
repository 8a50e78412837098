"""One compiled pass for h and dh/dp of a Poisson ``SafetyField`` at a plan's points.

``poisson_h.SafetyField.value`` then ``.gradient`` cost about 40 numpy calls for the 21
points of an MPC horizon (80 us on the shared 2-core machine, a third of the in-loop step);
:func:`field_value_gradient` computes both in one numba loop (a few microseconds) with the
same interpolation rules, operation for operation (see ``poisson_h/field.py``):

* space: bilinear between the 4 surrounding cell centres (the border value is held in the
  half cell outside the outermost centres, where the gradient component is 0);
* time: linear between slices, the end slice held outside [t0, t_K];
* off the grid: h = -(distance to the grid), gradient pointing back to the grid.

``tests/test_planning_field_query.py`` checks it against ``SafetyField.value``/``gradient``
on and off the grid and before/after the slice range. Only an exact ``SafetyField`` takes
this path (a subclass may redefine its queries); anything else goes through its methods.
"""

from __future__ import annotations

import math

import numpy as np

from go2_safety.errors import InputError

_COMPILED = None  # numba is imported, and the kernel compiled (or loaded from its cache), on first use


def _compiled():
    global _COMPILED
    if _COMPILED is None:
        from numba import njit

        _COMPILED = njit(cache=True, nogil=True)(_kernel)
    return _COMPILED


def _kernel(flat, nk, rows, cols, x0, y0, inv_res, lo_x, lo_y, hi_x, hi_y, t0, dt, pts, t, val, grad):
    stride = rows * cols
    row_top = rows - 0.5
    ok = True
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        cf = (x - x0) * inv_res - 0.5
        rf = row_top - (y - y0) * inv_res
        cc = min(max(cf, 0.0), cols - 1.0)
        rc = min(max(rf, 0.0), rows - 1.0)
        j0 = min(int(cc), cols - 2)
        i0 = min(int(rc), rows - 2)
        u = cc - j0
        w = rc - i0
        if nk > 1:
            tk = (t[i] - t0) / dt
            tkc = min(max(tk, 0.0), nk - 1.0)
            k0 = min(int(tkc), nk - 2)
            s = tkc - k0
            base = (k0 * rows + i0) * cols + j0
            a00, a01, a10, a11 = flat[base], flat[base + 1], flat[base + cols], flat[base + cols + 1]
            b = base + stride
            h00 = a00 + s * (flat[b] - a00)
            h01 = a01 + s * (flat[b + 1] - a01)
            h10 = a10 + s * (flat[b + cols] - a10)
            h11 = a11 + s * (flat[b + cols + 1] - a11)
        else:
            base = i0 * cols + j0
            h00, h01, h10, h11 = flat[base], flat[base + 1], flat[base + cols], flat[base + cols + 1]
        top = h00 + u * (h01 - h00)
        v = top + w * (h10 + u * (h11 - h10) - top)
        dcol = (h01 - h00) + w * (h11 - h10 - h01 + h00)
        drow = (h10 - h00) + u * (h11 - h10 - h01 + h00)
        ax = dcol * inv_res if (cf > 0.0 and cf < cols - 1.0) else 0.0
        ay = -drow * inv_res if (rf > 0.0 and rf < rows - 1.0) else 0.0
        ex = x - min(max(x, lo_x), hi_x)
        ey = y - min(max(y, lo_y), hi_y)
        if ex != 0.0 or ey != 0.0:
            dist = math.hypot(ex, ey)
            if dist > 0.0:
                v = -dist
                ax = -ex / dist
                ay = -ey / dist
        if not (math.isfinite(v) and math.isfinite(ax) and math.isfinite(ay)):
            ok = False
        val[i] = v
        grad[i, 0] = ax
        grad[i, 1] = ay
    return ok


_LAST: tuple = (None, None)  # (field, its kernel arguments): a step queries the same field 1-20 times


def _field_args(h) -> tuple:
    global _LAST
    last = _LAST  # one tuple, so that a concurrent query never pairs a field with another's arguments
    if last[0] is h:
        return last[1]
    g = h.geometry
    rows, cols = g.shape
    res = float(g.resolution)
    xo, yo = float(g.origin[0]), float(g.origin[1])
    args = (h.slices.reshape(-1), h.slices.shape[0], rows, cols, xo, yo, 1.0 / res, xo, yo, xo + cols * res,
            yo + rows * res, float(h.t0), float(h.dt))
    _LAST = (h, args)
    return args


def field_value_gradient(h, points: np.ndarray, t) -> tuple[np.ndarray, np.ndarray] | None:
    """(h (M,), dh/dp (M, 2)) of a ``poisson_h.SafetyField`` at points (M, 2) [m] and times
    (M,) or a scalar [s]; None when ``h`` is not exactly a SafetyField (use its methods)."""
    cls = type(h)
    if cls.__name__ != "SafetyField" or cls.__module__ != "poisson_h.field":
        return None
    if points.ndim != 2 or points.shape[1] != 2:
        raise InputError(f"SafetyField queries take points of shape (M, 2), got {points.shape}")
    m = points.shape[0]
    args = _field_args(h)
    tt = t if isinstance(t, np.ndarray) and t.shape == (m,) and t.dtype == np.float64 else \
        np.broadcast_to(np.asarray(t, dtype=np.float64), (m,)).copy()
    val = np.empty(m)
    grad = np.empty((m, 2))
    ok = _compiled()(*args, np.asarray(points, dtype=np.float64), tt, val, grad)
    if not ok:
        raise InputError(f"SafetyField query returned NaN/inf at points {points[:3].tolist()} (non-finite points?)")
    return val, grad


def warm_up() -> None:
    """Compile / load the kernel for the argument types of :func:`field_value_gradient`."""
    flat = np.zeros(8)
    flat.setflags(write=False)  # SafetyField's slices are read-only (another numba type than writable)
    _compiled()(flat, 2, 2, 2, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 2.0, 0.0, 0.1, np.zeros((3, 2)), np.zeros(3),
                np.empty(3), np.empty((3, 2)))
