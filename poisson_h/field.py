"""``SafetyField``: a time-varying Poisson safety function h(p, t) on a grid.

Holds slices ``h_k`` (K+1, rows, cols) [m] at times ``t_k = t0 + k*dt`` [s]. Queries:

* space: bilinear interpolation between the four surrounding cell centres; the returned
  gradient is the exact derivative of that interpolant (so finite differences of
  :meth:`value` agree with :meth:`gradient` inside a cell). Between the outermost cell
  centres and the grid edge the border value is held (it is 0: the border is Dirichlet).
  Outside the grid ``h = -(distance to the grid)`` with gradient pointing back to the grid.
* time: linear interpolation between slices; before ``t0`` and after ``t_K`` the end slice
  is held (clamped) and dh/dt = 0 there.

Implements :class:`go2_safety.safety_function.SafetyFunction`. Each query is a handful of
vectorised numpy operations over the M points (tens of microseconds for M ~ 40).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.errors import InputError
from poisson_h.geometry import GridGeometry


class SafetyField:
    """h(p, t) from Poisson slices. See the module docstring for the interpolation rules.

    Args:
        slices: (K+1, rows, cols) or (rows, cols) h values at the cell centres [m].
        geometry: the grid the slices live on.
        t0: time of slice 0 [s].
        dt: time between slices [s] (> 0; ignored for a single slice).
    """

    def __init__(self, slices: ArrayLike, geometry: GridGeometry, t0: float = 0.0, dt: float = 0.1) -> None:
        arr = np.asarray(slices, dtype=np.float64)
        if arr.ndim == 2:
            arr = arr[None]
        if arr.ndim != 3 or arr.shape[1:] != geometry.shape:
            raise InputError(f"slices must be (K+1, {geometry.shape[0]}, {geometry.shape[1]}), got {np.shape(slices)}")
        if not np.isfinite(arr).all():
            raise InputError("slices hold NaN or inf values")
        if not (np.isfinite(t0) and np.isfinite(dt) and dt > 0):
            raise InputError(f"t0 must be finite and dt > 0 s, got t0={t0}, dt={dt}")
        self.slices: NDArray[np.float64] = arr
        self.slices.setflags(write=False)
        self.geometry = geometry
        self.t0 = float(t0)
        self.dt = float(dt)
        self._flat = arr.reshape(-1)
        self._rows, self._cols = geometry.shape

    @property
    def num_slices(self) -> int:
        """K + 1."""
        return self.slices.shape[0]

    @property
    def times(self) -> NDArray[np.float64]:
        """Slice times t0 + k*dt, shape (K+1,) [s]."""
        return self.t0 + self.dt * np.arange(self.num_slices)

    def dhdt_slices(self) -> NDArray[np.float64]:
        """Forward differences (h_{k+1} - h_k)/dt, shape (K, rows, cols) [m/s]."""
        return np.diff(self.slices, axis=0) / self.dt

    def evaluate(self, points: ArrayLike, t: ArrayLike = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(h (M,), grad h (M, 2), dh/dt (M,)) at world points (M, 2) [m] and times t [s]."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1 and p.shape[0] == 2:
            p = p[None]
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"points must have shape (M, 2) (world x, y in m), got {np.shape(points)}")
        m = p.shape[0]
        g = self.geometry
        res = g.resolution
        rows, cols = self._rows, self._cols
        x0, y0 = g.origin
        # continuous cell coordinates (cell centres at integers)
        cf = (p[:, 0] - x0) / res - 0.5
        rf = rows - 0.5 - (p[:, 1] - y0) / res
        cc = np.clip(cf, 0.0, cols - 1.0)
        rc = np.clip(rf, 0.0, rows - 1.0)
        j0 = np.minimum(cc.astype(np.int64), cols - 2)
        i0 = np.minimum(rc.astype(np.int64), rows - 2)
        u = cc - j0
        w = rc - i0
        # time
        tt = np.broadcast_to(np.asarray(t, dtype=np.float64), (m,))
        nk = self.num_slices
        if nk == 1:
            k0 = np.zeros(m, np.int64)
            s = np.zeros(m)
            in_time = np.zeros(m, bool)
        else:
            tk = (tt - self.t0) / self.dt
            tkc = np.clip(tk, 0.0, nk - 1.0)
            k0 = np.minimum(tkc.astype(np.int64), nk - 2)
            s = tkc - k0
            in_time = (tk > 0.0) & (tk < nk - 1.0)
        base = (k0 * rows + i0) * cols + j0
        nxt = rows * cols if nk > 1 else 0
        idx = np.stack([base, base + 1, base + cols, base + cols + 1])  # (4, M): h00 h01 h10 h11
        a = self._flat[idx]
        b = self._flat[idx + nxt] if nk > 1 else a
        hs = (1.0 - s) * a + s * b  # (4, M) corner values at time t
        h00, h01, h10, h11 = hs
        top = h00 + u * (h01 - h00)
        bot = h10 + u * (h11 - h10)
        val = top + w * (bot - top)
        dcol = (1.0 - w) * (h01 - h00) + w * (h11 - h10)
        drow = bot - top
        gx = np.where((cf > 0.0) & (cf < cols - 1.0), dcol / res, 0.0)
        gy = np.where((rf > 0.0) & (rf < rows - 1.0), -drow / res, 0.0)
        d = (b - a) / self.dt
        d00, d01, d10, d11 = d
        dtop = d00 + u * (d01 - d00)
        dbot = d10 + u * (d11 - d10)
        dhdt = np.where(in_time, dtop + w * (dbot - dtop), 0.0)
        # outside the grid: h = -(distance to the grid rectangle)
        xmin, xmax, ymin, ymax = g.extent
        qx = np.clip(p[:, 0], xmin, xmax)
        qy = np.clip(p[:, 1], ymin, ymax)
        ex, ey = p[:, 0] - qx, p[:, 1] - qy
        dist = np.hypot(ex, ey)
        out = dist > 0.0
        if out.any():
            val = np.where(out, -dist, val)
            safe = np.where(out, dist, 1.0)
            gx = np.where(out, -ex / safe, gx)
            gy = np.where(out, -ey / safe, gy)
            dhdt = np.where(out, 0.0, dhdt)
        return val, np.stack([gx, gy], axis=1), dhdt

    def value(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        """h at each point, shape (M,) [m]."""
        return self.evaluate(points, t)[0]

    def gradient(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        """dh/dp at each point, shape (M, 2) [m/m]."""
        return self.evaluate(points, t)[1]

    def time_derivative(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        """dh/dt at each point, shape (M,) [m/s]."""
        return self.evaluate(points, t)[2]
