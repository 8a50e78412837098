"""FALLBACK ONLY: a minimal gridded Poisson h for ``bench mpc`` when ``poisson_h`` is absent.

Not the project's Poisson engine (that is ``poisson_h.SafetyField``); used by the benchmark
only when ``poisson_h`` cannot be imported, and the benchmark says so in its output.
Per slice: 5-point Laplacian, h = 0 on the border and on free cells 4-adjacent to the
obstacle, average-flux forcing f = -dh0 * L / A in free space and +dh0 * L / A_obstacle
inside the obstacle (so h < 0 there, with a gradient), scipy sparse LU.
Queries: bilinear in space, linear in time (clamped).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray


def solve_slice(occ: NDArray[np.bool_], res: float, dh0: float = 1.0) -> NDArray[np.float64]:
    rows, cols = occ.shape
    near = occ.copy()
    near[1:] |= occ[:-1]
    near[:-1] |= occ[1:]
    near[:, 1:] |= occ[:, :-1]
    near[:, :-1] |= occ[:, 1:]
    dirichlet = near & ~occ
    dirichlet[[0, -1], :] = True
    dirichlet[:, [0, -1]] = True
    free = ~occ
    boundary = (dirichlet & free).sum() * res
    f = np.full(occ.shape, -dh0 * boundary / (free.sum() * res**2))
    if occ.any():
        f[occ] = dh0 * (dirichlet & near).sum() * res / (occ.sum() * res**2)
    unknown = ~dirichlet
    idx = -np.ones(occ.shape, np.int64)
    n = int(unknown.sum())
    idx[unknown] = np.arange(n)
    ui, uj = np.nonzero(unknown)
    r, c, v = [np.arange(n)], [np.arange(n)], [np.full(n, -4.0)]
    for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        nb = idx[ui + di, uj + dj]
        ok = nb >= 0
        r.append(np.arange(n)[ok])
        c.append(nb[ok])
        v.append(np.ones(int(ok.sum())))
    A = sp.csc_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(n, n))
    h = np.zeros(occ.shape)
    h[ui, uj] = spla.splu(A).solve(res**2 * f[ui, uj])
    return h


class GridSafetyField:
    """h(p, t) from slices (K, rows, cols) at times t0 + k dt; row 0 is the largest y."""

    def __init__(self, slices: NDArray[np.float64], origin: tuple[float, float], res: float, t0: float, dt: float):
        self.h, self.origin, self.res, self.t0, self.dt = slices, origin, res, t0, dt

    def _eval(self, points: ArrayLike, t: ArrayLike):
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        K, rows, cols = self.h.shape
        tt = np.broadcast_to(np.asarray(t, dtype=np.float64), (p.shape[0],))
        s = np.clip((tt - self.t0) / self.dt, 0.0, K - 1 - 1e-9)
        k = np.floor(s).astype(int)
        wt = s - k
        gx = np.clip((p[:, 0] - self.origin[0]) / self.res - 0.5, 0.0, cols - 1 - 1e-9)
        gy = np.clip(rows - 1 - ((p[:, 1] - self.origin[1]) / self.res - 0.5), 0.0, rows - 1 - 1e-9)
        j, i = np.floor(gx).astype(int), np.floor(gy).astype(int)
        fx, fy = gx - j, gy - i
        out = []
        for kk in (k, np.minimum(k + 1, K - 1)):
            h00, h01 = self.h[kk, i, j], self.h[kk, i, j + 1]
            h10, h11 = self.h[kk, i + 1, j], self.h[kk, i + 1, j + 1]
            val = (1 - fy) * ((1 - fx) * h00 + fx * h01) + fy * ((1 - fx) * h10 + fx * h11)
            dgx = (1 - fy) * (h01 - h00) + fy * (h11 - h10)
            dgy = (1 - fx) * (h10 - h00) + fx * (h11 - h01)
            out.append((val, np.c_[dgx, -dgy] / self.res))
        (v0, g0), (v1, g1) = out
        return (1 - wt) * v0 + wt * v1, (1 - wt)[:, None] * g0 + wt[:, None] * g1, (v1 - v0) / self.dt

    def value(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        return self._eval(points, t)[0]

    def gradient(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        return self._eval(points, t)[1]

    def time_derivative(self, points: ArrayLike, t: ArrayLike = 0.0) -> NDArray[np.float64]:
        return self._eval(points, t)[2]
