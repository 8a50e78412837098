"""Fast CPU Poisson solver: multigrid-preconditioned conjugate gradients, numba kernels.

Solves the 5-point problem of :mod:`poisson_h.direct` for a batch of slices (B, rows, cols),
each slice with its own CG iteration (slices stop independently), slices run in parallel
threads. Written as ``A e = r`` with ``A = 4 e - (sum of the 4 neighbours)`` on unknown
cells (symmetric positive definite, e = 0 on Dirichlet cells), i.e. ``A h = -r^2 f``.

Preconditioner: one V-cycle of cell-centred geometric multigrid, 2:1 coarsening (odd
sizes round up; missing children count as Dirichlet), red-black Gauss-Seidel smoothing
(red-black before, black-red after), 2 x 2 sum restriction, bilinear prolongation, the
stencil rediscretised on each level, and a coarse cell is Dirichlet if any child is
(thin boundary rings survive coarsening). Measured on the bench scene: plain V-cycles
reduce the error by about 0.4 per cycle (the coarse grids cannot correct next to the
boundary rings); as a CG preconditioner by about 0.15 per iteration. Extra "boundary
smoothing" sweeps near the Dirichlet cells cut the iterations from 6 to 4 but cost as
much CPU time as they saved, so they were left out.

Stopping rule per slice: ``max |r| <= tol * max |rhs|`` (max-norm relative residual).
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from go2_safety.errors import InputError, SolverError
from poisson_h.solve_info import SolveInfo

_OPTS = dict(cache=True, fastmath=True, nogil=True)


@njit(parallel=True, **_OPTS)
def _smooth(e, r, wgt, active, sweeps, forward):  # pragma: no cover - compiled
    """Red-black Gauss-Seidel on A e = r; wgt = 1.0 on unknown cells, 0.0 on Dirichlet cells."""
    nb, h, w = r.shape
    for k in prange(nb):
        if not active[k]:
            continue
        for _ in range(sweeps):
            for c in range(2):
                color = c if forward else 1 - c
                for i in range(h):
                    up, row, down, rr, ww = e[k, i], e[k, i + 1], e[k, i + 2], r[k, i], wgt[k, i]
                    for j in range((i + color) % 2, w, 2):
                        old = row[j + 1]
                        new = 0.25 * (rr[j] + up[j + 1] + down[j + 1] + row[j] + row[j + 2])
                        row[j + 1] = old + ww[j] * (new - old)


@njit(parallel=True, **_OPTS)
def _residual_restrict(e, r, u, rc, active):  # pragma: no cover - compiled
    """rc[I, J] = sum over the children of (r - A e); rc is (B, ceil(h/2), ceil(w/2))."""
    nb, h, w = u.shape
    hc, wc = rc.shape[1], rc.shape[2]
    for k in prange(nb):
        if not active[k]:
            continue
        for ic in range(hc):
            for jc in range(wc):
                s = 0.0
                for di in range(2):
                    i = 2 * ic + di
                    if i >= h:
                        continue
                    for dj in range(2):
                        j = 2 * jc + dj
                        if j < w and u[k, i, j]:
                            s += r[k, i, j] - 4.0 * e[k, i + 1, j + 1] + (
                                e[k, i, j + 1] + e[k, i + 2, j + 1] + e[k, i + 1, j] + e[k, i + 1, j + 2]
                            )
                rc[k, ic, jc] = s


@njit(parallel=True, **_OPTS)
def _prolong_add(e, ec, u, active):  # pragma: no cover - compiled
    """e += bilinear(ec) on unknown fine cells; ec haloed (B, hc+2, wc+2), zero halo."""
    nb, h, w = u.shape
    for k in prange(nb):
        if not active[k]:
            continue
        for i in range(h):
            ic = i // 2 + 1
            io = ic - 1 if i % 2 == 0 else ic + 1
            for j in range(w):
                if u[k, i, j]:
                    jc = j // 2 + 1
                    jo = jc - 1 if j % 2 == 0 else jc + 1
                    e[k, i + 1, j + 1] += 0.5625 * ec[k, ic, jc] + 0.1875 * (ec[k, io, jc] + ec[k, ic, jo]) + 0.0625 * ec[k, io, jo]


@njit(parallel=True, **_OPTS)
def _apply(p, u, ap, active, pap):  # pragma: no cover - compiled
    """ap = A p (p haloed), pap[k] = p . A p."""
    nb, h, w = u.shape
    for k in prange(nb):
        if not active[k]:
            continue
        s = 0.0
        for i in range(h):
            for j in range(w):
                if u[k, i, j]:
                    v = 4.0 * p[k, i + 1, j + 1] - (p[k, i, j + 1] + p[k, i + 2, j + 1] + p[k, i + 1, j] + p[k, i + 1, j + 2])
                    ap[k, i, j] = v
                    s += v * p[k, i + 1, j + 1]
                else:
                    ap[k, i, j] = 0.0
        pap[k] = s


@njit(parallel=True, **_OPTS)
def _update(x, p, r, ap, alpha, active, rmax):  # pragma: no cover - compiled
    """x += alpha p, r -= alpha A p; rmax[k] = max |r|."""
    nb, h, w = r.shape
    for k in prange(nb):
        if not active[k]:
            continue
        a = alpha[k]
        m = 0.0
        for i in range(h):
            for j in range(w):
                x[k, i + 1, j + 1] += a * p[k, i + 1, j + 1]
                v = r[k, i, j] - a * ap[k, i, j]
                r[k, i, j] = v
                if abs(v) > m:
                    m = abs(v)
        rmax[k] = m


@njit(parallel=True, **_OPTS)
def _direction(p, z, r, rz_old, active, rz_new):  # pragma: no cover - compiled
    """rz_new = r . z; p = z + (rz_new / rz_old) p (rz_old <= 0: restart p = z)."""
    nb, h, w = r.shape
    for k in prange(nb):
        if not active[k]:
            continue
        s = 0.0
        for i in range(h):
            for j in range(w):
                s += r[k, i, j] * z[k, i + 1, j + 1]
        beta = s / rz_old[k] if rz_old[k] > 0.0 else 0.0
        for i in range(h + 2):
            for j in range(w + 2):
                p[k, i, j] = z[k, i, j] + beta * p[k, i, j]
        rz_new[k] = s


@njit(parallel=True, **_OPTS)
def _initial_residual(x, b, u, r, rmax):  # pragma: no cover - compiled
    """r = b - A x on unknown cells (x holds the Dirichlet values), 0 elsewhere."""
    nb, h, w = u.shape
    for k in prange(nb):
        m = 0.0
        for i in range(h):
            for j in range(w):
                if u[k, i, j]:
                    v = b[k, i, j] - 4.0 * x[k, i + 1, j + 1] + (
                        x[k, i, j + 1] + x[k, i + 2, j + 1] + x[k, i + 1, j] + x[k, i + 1, j + 2]
                    )
                    r[k, i, j] = v
                    if abs(v) > m:
                        m = abs(v)
                else:
                    r[k, i, j] = 0.0
        rmax[k] = m


@njit(parallel=True, **_OPTS)
def _coarsen_mask(u, uc):  # pragma: no cover - compiled
    nb, h, w = u.shape
    hc, wc = uc.shape[1], uc.shape[2]
    for k in prange(nb):
        for ic in range(hc):
            for jc in range(wc):
                ok = 2 * ic + 1 < h and 2 * jc + 1 < w
                if ok:
                    ok = u[k, 2 * ic, 2 * jc] and u[k, 2 * ic + 1, 2 * jc] and u[k, 2 * ic, 2 * jc + 1] and u[k, 2 * ic + 1, 2 * jc + 1]
                uc[k, ic, jc] = ok


class CpuMultigridPCG:
    """Batched multigrid-preconditioned CG on the CPU (see the module docstring).

    Args:
        pre, post: Gauss-Seidel sweeps before / after the coarse correction.
        coarse_sweeps: sweeps on the coarsest level.
        coarsest: stop coarsening when a side is at most this many cells.
        threads: numba threads, slices run in parallel (None = numba's default, the number of
            cores). Default 1: on a loaded 2-core machine a parallel region waits for its
            slowest thread, which made 2 threads several times slower than 1 (see bench).
    """

    def __init__(self, pre: int = 2, post: int = 2, coarse_sweeps: int = 10, coarsest: int = 4,
                 threads: int | None = 1) -> None:
        self.pre, self.post, self.coarse_sweeps, self.coarsest = pre, post, coarse_sweeps, coarsest
        self.threads = threads

    def _vcycle(self, masks, weights, rhs, corr, lvl, active) -> None:
        u, wgt, r, e = masks[lvl], weights[lvl], rhs[lvl], corr[lvl]
        e.fill(0.0)
        if lvl == len(masks) - 1:
            _smooth(e, r, wgt, active, self.coarse_sweeps, True)
            _smooth(e, r, wgt, active, self.coarse_sweeps, False)
            return
        _smooth(e, r, wgt, active, self.pre, True)
        _residual_restrict(e, r, u, rhs[lvl + 1], active)
        self._vcycle(masks, weights, rhs, corr, lvl + 1, active)
        _prolong_add(e, corr[lvl + 1], u, active)
        _smooth(e, r, wgt, active, self.post, False)

    def solve(
        self,
        f: NDArray[np.floating],
        dirichlet: NDArray[np.bool_],
        resolution: float,
        values: NDArray[np.floating] | None = None,
        x0: NDArray[np.floating] | None = None,
        tol: float = 1e-5,
        max_cycles: int = 40,
        check: bool = True,
    ) -> tuple[NDArray[np.float64], SolveInfo]:
        """Solve ``Lap h = f`` on unknown cells, ``h = values`` (default 0) on Dirichlet cells.

        Args:
            f: forcing (B, rows, cols) [1/m]; dirichlet: (B, rows, cols) bool incl. the border.
            resolution: cell size [m]; values: Dirichlet data (B, rows, cols) [m] or None.
            x0: warm start (B, rows, cols) [m] or None (cold start from 0).
            tol: max-norm relative residual tolerance [-]; max_cycles: CG iteration limit.
            check: raise SolverError when a slice did not converge.

        Returns:
            (h (B, rows, cols) [m], SolveInfo with the worst slice's residual and iterations).
        """
        start = time.perf_counter()
        f = np.asarray(f, dtype=np.float64)
        if f.ndim != 3 or dirichlet.shape != f.shape or dirichlet.dtype != np.bool_:
            raise InputError(f"f and dirichlet must both be (B, rows, cols), dirichlet bool; got {f.shape}, {dirichlet.shape}")
        if self.threads is not None:
            numba.set_num_threads(self.threads)
        nb, rows, cols = f.shape
        masks = [np.ascontiguousarray(~dirichlet)]
        while min(masks[-1].shape[1:]) > self.coarsest:
            _, h, w = masks[-1].shape
            uc = np.empty((nb, (h + 1) // 2, (w + 1) // 2), np.bool_)
            _coarsen_mask(masks[-1], uc)
            masks.append(uc)
        weights = [m.astype(np.float64) for m in masks]
        r = np.zeros((nb, rows, cols))
        rhs = [r] + [np.zeros(m.shape) for m in masks[1:]]  # level 0's right-hand side is r itself
        corr = [np.zeros((nb, m.shape[1] + 2, m.shape[2] + 2)) for m in masks]

        x = np.zeros((nb, rows + 2, cols + 2))
        xi = x[:, 1:-1, 1:-1]
        if x0 is not None:
            xi[...] = np.where(masks[0], np.asarray(x0, np.float64), 0.0)
        if values is not None:
            xi[...] = np.where(dirichlet, np.asarray(values, np.float64), xi)
        b = -(resolution**2) * f
        scale = np.abs(np.where(masks[0], b, 0.0)).max(axis=(1, 2))
        if values is not None:
            scale = scale + 4.0 * np.abs(np.where(dirichlet, values, 0.0)).max(axis=(1, 2))
        scale = np.maximum(scale, 1e-300)

        rmax = np.zeros(nb)
        _initial_residual(x, b, masks[0], r, rmax)
        active = rmax > tol * scale
        iters = np.zeros(nb, np.int64)
        p = np.zeros_like(x)
        ap = np.zeros_like(r)
        rz = np.zeros(nb)
        rz_new = np.zeros(nb)
        pap = np.zeros(nb)
        while active.any():
            self._vcycle(masks, weights, rhs, corr, 0, active)
            _direction(p, corr[0], r, rz, active, rz_new)
            rz[active] = rz_new[active]
            _apply(p, masks[0], ap, active, pap)
            alpha = np.where(active & (pap > 0), rz / np.where(pap > 0, pap, 1.0), 0.0)
            _update(x, p, r, ap, alpha, active, rmax)
            iters += active
            active &= (rmax > tol * scale) & (iters < max_cycles)
        rel = rmax / scale
        worst = float(rel.max())
        info = SolveInfo(cycles=int(iters.max()), residual=worst, seconds=time.perf_counter() - start,
                         converged=bool(worst <= tol))
        if check and not info.converged:
            raise SolverError(
                f"multigrid-CG did not converge: relative residual {worst:.2e} > tol {tol:.1e} after "
                f"{info.cycles} iterations (raise poisson.max_cycles or use solver: direct)"
            )
        return xi.copy(), info
