"""Batched Poisson solver for torch devices (CUDA): geometric multigrid V-cycles, warm-startable.

Solves the same 5-point problem as :mod:`poisson_h.direct` for a batch of slices at once
(one tensor (B, rows, cols)), on any torch device; used when ``poisson.device`` is not
``cpu`` (on the CPU :mod:`poisson_h.mg_cpu` is several times faster: torch's per-operation
overhead dominates on grids this small).

Scheme (cell-centred, 2:1 coarsening, grid zero-padded with Dirichlet cells to a multiple of
2^(levels-1)):

* smoother: red-black Gauss-Seidel (``pre`` sweeps before, ``post`` after the coarse correction),
  masked so Dirichlet cells keep their values;
* restriction: 2 x 2 sum of the scaled residual; prolongation: bilinear;
* coarse operator: the 5-point stencil rediscretised at 2r; a coarse cell is Dirichlet
  (correction 0) if any of its 4 children is, so thin boundary rings survive coarsening;
* coarsest level (<= 8 cells a side): ``coarse_sweeps`` Gauss-Seidel sweeps.

Stopping: the max-norm of the residual ``r^2 (f - Lap h)`` relative to ``max |r^2 f|``
(plus the Dirichlet data) falls below ``tol``, or ``max_cycles`` V-cycles ran.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from numpy.typing import NDArray

from go2_safety.errors import InputError, SolverError
from poisson_h.solve_info import SolveInfo


class _Level:
    """Masks of one multigrid level; arrays (B, H, W), ``x`` buffers carry a 1-cell halo."""

    def __init__(self, unknown: torch.Tensor, omega: float) -> None:
        b, h, w = unknown.shape
        self.shape = (b, h, w)
        self.unknown = unknown
        ii = torch.arange(h, device=unknown.device).view(h, 1)
        jj = torch.arange(w, device=unknown.device).view(1, w)
        red = ((ii + jj) % 2 == 0).to(unknown.dtype)
        self.w_red = unknown * red * omega
        self.w_black = unknown * (1.0 - red) * omega


def _neighbour_sum(x: torch.Tensor) -> torch.Tensor:
    t = x[:, :-2, 1:-1] + x[:, 2:, 1:-1]
    t += x[:, 1:-1, :-2]
    t += x[:, 1:-1, 2:]
    return t


def _smooth(x: torch.Tensor, b: torch.Tensor, lv: _Level, sweeps: int) -> None:
    xi = x[:, 1:-1, 1:-1]
    for _ in range(sweeps):
        for w in (lv.w_red, lv.w_black):
            t = _neighbour_sum(x)
            t -= b
            t *= 0.25
            t -= xi
            xi.addcmul_(t, w)


def _residual(x: torch.Tensor, b: torch.Tensor, lv: _Level) -> torch.Tensor:
    """r = b - (neighbour sum - 4 x) on unknown cells, 0 elsewhere, shape (B, H, W)."""
    t = _neighbour_sum(x)
    t.sub_(x[:, 1:-1, 1:-1], alpha=4.0)
    r = b - t
    r *= lv.unknown
    return r


def _prolong(e: torch.Tensor) -> torch.Tensor:
    """Bilinear cell-centred prolongation of a haloed (B, h+2, w+2) tensor to (B, 2h, 2w)."""
    bsz, hp, wp = e.shape
    h, w = hp - 2, wp - 2
    mid = 0.75 * e[:, 1:-1, :]
    rows = torch.stack([mid + 0.25 * e[:, :-2, :], mid + 0.25 * e[:, 2:, :]], dim=2).view(bsz, 2 * h, wp)
    mid = 0.75 * rows[:, :, 1:-1]
    return torch.stack([mid + 0.25 * rows[:, :, :-2], mid + 0.25 * rows[:, :, 2:]], dim=3).view(bsz, 2 * h, 2 * w)


class MultigridSolver:
    """Batched, warm-startable multigrid Poisson solver (see the module docstring).

    Args:
        device: torch device ('cpu', 'cuda', ...).
        dtype: torch.float32 (default, fast) or torch.float64.
        pre, post: smoothing sweeps per level before / after the coarse correction.
        coarse_sweeps: sweeps on the coarsest level.
        omega: over-relaxation of the smoother (1 = Gauss-Seidel).
    """

    def __init__(
        self,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        pre: int = 2,
        post: int = 2,
        coarse_sweeps: int = 8,
        omega: float = 1.0,
        coarsest: int = 8,
    ) -> None:
        try:
            self.device = torch.device(device)
            torch.empty(1, device=self.device)
        except (RuntimeError, AssertionError) as err:
            raise InputError(f"torch device {device!r} is not available ({err}); use 'cpu'") from None
        self.dtype = dtype
        self.pre, self.post, self.coarse_sweeps, self.omega = pre, post, coarse_sweeps, omega
        self.coarsest = coarsest

    def _levels(self, unknown: torch.Tensor) -> list[_Level]:
        levels = [_Level(unknown, self.omega)]
        while min(levels[-1].shape[1:]) > self.coarsest:
            u = levels[-1].unknown
            b, h, w = u.shape
            uc = u.view(b, h // 2, 2, w // 2, 2).amin(dim=(2, 4))
            levels.append(_Level(uc, self.omega))
        return levels

    def _vcycle(self, levels: list[_Level], k: int, x: torch.Tensor, b: torch.Tensor) -> None:
        lv = levels[k]
        if k == len(levels) - 1:
            _smooth(x, b, lv, self.coarse_sweeps)
            return
        _smooth(x, b, lv, self.pre)
        r = _residual(x, b, lv)
        bsz, h, w = r.shape
        bc = r.view(bsz, h // 2, 2, w // 2, 2).sum(dim=(2, 4))
        ec = torch.zeros((bsz, h // 2 + 2, w // 2 + 2), dtype=x.dtype, device=x.device)
        self._vcycle(levels, k + 1, ec, bc)
        x[:, 1:-1, 1:-1].addcmul_(_prolong(ec), lv.unknown)
        _smooth(x, b, lv, self.post)

    def solve(
        self,
        f: NDArray[np.floating],
        dirichlet: NDArray[np.bool_],
        resolution: float,
        values: NDArray[np.floating] | None = None,
        x0: NDArray[np.floating] | None = None,
        tol: float = 1e-5,
        max_cycles: int = 30,
    ) -> tuple[NDArray[np.float64], SolveInfo]:
        """Solve ``Lap h = f`` on unknown cells, ``h = values`` on Dirichlet cells.

        Args:
            f: forcing (B, rows, cols) [1/m].
            dirichlet: (B, rows, cols) bool, True = Dirichlet; must include the border.
            resolution: cell size [m].
            values: h on Dirichlet cells (B, rows, cols) [m]; None = 0.
            x0: warm start (B, rows, cols) [m]; None = cold start from 0.
            tol: relative residual tolerance [-].
            max_cycles: V-cycle limit.

        Returns:
            (h (B, rows, cols) float64 [m], SolveInfo).

        Raises:
            SolverError: the residual did not reach ``tol`` (the solution is still returned
            by :meth:`solve_unchecked`).
        """
        h, info = self.solve_unchecked(f, dirichlet, resolution, values, x0, tol, max_cycles)
        if not info.converged:
            raise SolverError(
                f"multigrid did not converge: relative residual {info.residual:.2e} > tol {tol:.1e} "
                f"after {info.cycles} V-cycles (raise poisson.max_cycles or use solver: direct)"
            )
        return h, info

    def solve_unchecked(
        self,
        f: NDArray[np.floating],
        dirichlet: NDArray[np.bool_],
        resolution: float,
        values: NDArray[np.floating] | None = None,
        x0: NDArray[np.floating] | None = None,
        tol: float = 1e-5,
        max_cycles: int = 30,
    ) -> tuple[NDArray[np.float64], SolveInfo]:
        """As :meth:`solve`, but returns a non-converged result with ``info.converged = False``."""
        start = time.perf_counter()
        f = np.asarray(f)
        if f.ndim != 3 or dirichlet.shape != f.shape:
            raise InputError(f"f and dirichlet must both be (B, rows, cols), got {f.shape} and {dirichlet.shape}")
        bsz, rows, cols = f.shape
        depth = 1
        while max(rows, cols) / depth > self.coarsest:
            depth *= 2
        hp, wp = -(-rows // depth) * depth, -(-cols // depth) * depth
        dev, dt = self.device, self.dtype

        unknown = torch.zeros((bsz, hp, wp), dtype=dt, device=dev)
        unknown[:, :rows, :cols] = torch.as_tensor(~dirichlet, device=dev).to(dt)
        b = torch.zeros((bsz, hp, wp), dtype=dt, device=dev)
        b[:, :rows, :cols] = torch.as_tensor(f, device=dev).to(dt) * resolution**2
        b *= unknown
        x = torch.zeros((bsz, hp + 2, wp + 2), dtype=dt, device=dev)
        xi = x[:, 1 : rows + 1, 1 : cols + 1]
        if x0 is not None:
            xi.copy_(torch.as_tensor(np.asarray(x0), device=dev).to(dt))
        if values is not None:
            vals = torch.as_tensor(np.asarray(values), device=dev).to(dt)
            known = torch.as_tensor(dirichlet, device=dev)
            xi.copy_(torch.where(known, vals, xi))
        else:
            xi.mul_(unknown[:, :rows, :cols])

        levels = self._levels(unknown)
        scale = b.abs().amax()
        if values is not None:
            scale = scale + 4.0 * torch.where(known, vals, 0.0).abs().amax()
        scale = torch.clamp(scale, min=1e-30)
        cycles, res = 0, float("inf")
        while True:
            res = float((_residual(x, b, levels[0]).abs().amax() / scale).item())
            if res <= tol or cycles >= max_cycles or not np.isfinite(res):
                break
            self._vcycle(levels, 0, x, b)
            cycles += 1
        h = xi.to(torch.float64).cpu().numpy()
        return h, SolveInfo(cycles=cycles, residual=res, seconds=time.perf_counter() - start, converged=res <= tol)
