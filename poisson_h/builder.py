"""``SafetyFieldBuilder``: occupancy + obstacle velocities -> time-varying ``SafetyField``.

Each :meth:`SafetyFieldBuilder.step`:

1. buffers the static grid and each dynamic layer by the footprint (once each, at t0);
2. advects each buffered dynamic layer to ``t_k = t0 + k*dt`` (k = 0..K) by ``v * k * dt``
   (a sub-cell shift marks every cell the shifted layer overlaps, so it errs towards
   occupied; cells shifted off the grid are dropped). Buffering commutes with translation,
   so buffering once before advecting equals advecting then buffering;
3. solves, in one batch warm-started from the previous step's slices, every slice whose
   buffered occupancy changed since the previous step (a slice equal to the previous step's
   slice of the same index keeps its solution: a still scene costs only the setup), and of
   several identical slices only the first (no moving obstacle, or one that has left the
   grid: the later slices copy its solution);
4. returns a :class:`SafetyField` and records :attr:`last_diagnostics`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from go2_safety.config.arena import FootprintConfig
from go2_safety.config.poisson import PoissonConfig
from go2_safety.errors import InputError
from poisson_h.field import SafetyField
from poisson_h.footprint import config_kernel, dilate
from poisson_h.geometry import GridGeometry, check_occupancy
from poisson_h.problem import PoissonSolver


@dataclass(frozen=True)
class BuildDiagnostics:
    """What one builder step did."""

    residual: float  #: final relative residual of the solve [-]
    cycles: int  #: V-cycles (0 for the direct solver)
    solve_s: float  #: wall time of the Poisson solve [s]
    setup_s: float  #: wall time of buffering, advection and forcing [s]
    converged: bool
    warm: bool  #: the solve was warm-started
    solved_slices: int = -1  #: slices solved this step (the others were unchanged and kept); -1 = not recorded


def _cell_shifts(d: float) -> tuple[int, ...]:
    """Integer shifts whose union covers a shift by d cells: (round(d),) or (floor(d), floor(d) + 1)."""
    if abs(d - round(d)) < 1e-9:
        return (int(round(d)),)
    lo = int(np.floor(d))
    return (lo, lo + 1)


def _or_shifted(out: NDArray[np.bool_], src: NDArray[np.bool_], row0: int, col0: int, dr: float, dc: float) -> None:
    """out |= src placed with its corner at (row0, col0) and shifted by (dr, dc) cells, clipped to out."""
    rows, cols = out.shape
    h, w = src.shape
    for sr in _cell_shifts(dr):
        for sc in _cell_shifts(dc):
            r0, c0 = row0 + sr, col0 + sc
            a0, b0 = max(r0, 0), max(c0, 0)
            a1, b1 = min(r0 + h, rows), min(c0 + w, cols)
            if a0 < a1 and b0 < b1:
                out[a0:a1, b0:b1] |= src[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0]


@njit(cache=True, nogil=True)
def _paint_shifted(out, box, row0, col0, dr, dc):  # pragma: no cover - compiled
    """out[k] |= box placed at (row0, col0) shifted by (dr[k], dc[k]) cells, the union over the
    integer shifts of :func:`_cell_shifts`, clipped to the grid (uint8 views); one call for all slices."""
    nb, rows, cols = out.shape
    h, w = box.shape
    for k in range(nb):
        r_lo = int(np.floor(dr[k]))
        r_hi = r_lo if abs(dr[k] - np.round(dr[k])) < 1e-9 else r_lo + 1
        if r_hi == r_lo:
            r_lo = r_hi = int(np.round(dr[k]))
        c_lo = int(np.floor(dc[k]))
        c_hi = c_lo if abs(dc[k] - np.round(dc[k])) < 1e-9 else c_lo + 1
        if c_hi == c_lo:
            c_lo = c_hi = int(np.round(dc[k]))
        o = out[k]
        for sr in range(r_lo, r_hi + 1):
            for sc in range(c_lo, c_hi + 1):
                r0, c0 = row0 + sr, col0 + sc
                a0, b0 = max(r0, 0), max(c0, 0)
                a1, b1 = min(r0 + h, rows), min(c0 + w, cols)
                for i in range(a0, a1):
                    orow, brow = o[i], box[i - r0]
                    for j in range(b0, b1):
                        orow[j] |= brow[j - c0]


def _occupied_box(layer: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], int, int]:
    """(the smallest sub-array holding every occupied cell, its first row, its first column)."""
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(layer).view(np.uint8))
    return layer[y : y + h, x : x + w], y, x


def shift_layer(layer: NDArray[np.bool_], shift_xy: tuple[float, float], resolution: float) -> NDArray[np.bool_]:
    """Translate a bool grid (rows, cols) by a world displacement (dx, dy) [m].

    A cell is occupied after the shift if the shifted layer overlaps it at all: a sub-cell
    shift d marks the union of the shifts floor(d) and floor(d) + 1 (per axis), so it errs
    towards occupied; integer-cell shifts are exact. Cells moved off the grid are dropped.
    (The union of up to 4 integer shifts of the occupied bounding box replaced an OpenCV
    bilinear warp of the whole grid: 27 us -> about 5 us per layer and slice.)
    """
    out = np.zeros_like(layer)
    box, r0, c0 = _occupied_box(layer)
    _or_shifted(out, box, r0, c0, -shift_xy[1] / resolution, shift_xy[0] / resolution)  # rows run along -y
    return out


class SafetyFieldBuilder:
    """Stateful occupancy -> SafetyField stage (one :meth:`step` per perception frame).

    Args:
        geometry: the grid.
        footprint: robot footprint used to buffer the inputs; None = inputs are already buffered.
        poisson: solver, forcing, number of slices (``slices`` = K+1) and ``slice_dt``.
    """

    def __init__(self, geometry: GridGeometry, footprint: FootprintConfig | None, poisson: PoissonConfig) -> None:
        self.geometry = geometry
        self.footprint = footprint
        self.poisson = poisson
        self.solver = PoissonSolver(poisson, geometry.resolution)
        self._previous: NDArray[np.float64] | None = None
        self._previous_slices: NDArray[np.bool_] | None = None
        self._previous_residual = 0.0
        self._previous_guidance: NDArray[np.float64] | None = None  # guidance field of each slice (warm start)
        self._static_cache: dict[tuple[bytes, int], NDArray[np.bool_]] = {}  # (static grid, kernel id) -> buffered
        self.last_diagnostics: BuildDiagnostics | None = None

    def reset(self) -> None:
        """Forget the warm start and the kept slices (e.g. after a scene change)."""
        self._previous = None
        self._previous_slices = None
        self._previous_guidance = None

    def _kernel(self, yaw: float | None) -> NDArray[np.uint8] | None:
        if self.footprint is None:
            return None
        return config_kernel(self.footprint, self.geometry.resolution, yaw)

    def _buffer_static(self, static: NDArray[np.bool_], kernel: NDArray[np.uint8] | None) -> NDArray[np.bool_]:
        """Buffered static grid, cached per (grid, kernel): a few entries, so a yaw flickering
        between two bins does not re-buffer the whole grid every frame."""
        if kernel is None:
            return static
        key = (static.tobytes(), id(kernel))  # kernels are cached and read-only: id names one
        out = self._static_cache.get(key)
        if out is None:
            if len(self._static_cache) >= 8:
                self._static_cache.pop(next(iter(self._static_cache)))
            out = self._static_cache[key] = dilate(static, kernel)
        return out

    def buffered_slices(
        self,
        static_occupancy: NDArray[np.bool_],
        dynamic_layers: Sequence[NDArray[np.bool_]],
        velocities: ArrayLike,
        yaw: float | None = None,
    ) -> NDArray[np.bool_]:
        """Buffered, advected occupancy of every slice, shape (K+1, rows, cols).

        ``yaw``: the robot's current yaw [rad] for a footprint with ``yaw_conservative: false``
        (None: the yaw-conservative disk, safe for any yaw).
        """
        shape = self.geometry.shape
        static = check_occupancy(static_occupancy, shape, "static_occupancy")
        layers = [check_occupancy(layer, shape, f"dynamic_layers[{i}]") for i, layer in enumerate(dynamic_layers)]
        try:
            vel = np.asarray(velocities, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"velocities must be a numeric ({len(layers)}, 2) array in m/s") from None
        if vel.size == 0 and not layers:
            vel = np.zeros((0, 2))
        if vel.shape != (len(layers), 2):
            raise InputError(f"velocities must be ({len(layers)}, 2) m/s, one per dynamic layer, got {np.shape(velocities)}")
        if not np.isfinite(vel).all():
            raise InputError("velocities hold NaN or inf: the obstacle velocity estimate failed (stop and re-estimate)")
        kernel = self._kernel(yaw)
        n = self.poisson.slices
        out = np.empty((n,) + shape, bool)
        out[:] = self._buffer_static(static, kernel)
        cells = self.poisson.slice_dt / self.geometry.resolution  # [cells per (m/s)] per slice
        k = np.arange(n) * cells
        out8 = out.view(np.uint8)
        for layer, v in zip(layers, vel):
            box, r0, c0 = _occupied_box(layer if kernel is None else dilate(layer, kernel))
            if box.size:
                # rows run along -y; the same shifts as _or_shifted, one compiled call for all slices
                _paint_shifted(out8, np.ascontiguousarray(box).view(np.uint8), r0, c0, -v[1] * k, v[0] * k)
        return out

    def step(
        self,
        static_occupancy: NDArray[np.bool_],
        dynamic_layers: Sequence[NDArray[np.bool_]],
        velocities: ArrayLike,
        t0: float,
        yaw: float | None = None,
    ) -> SafetyField:
        """Buffer, advect, solve; return the field with slices at t0 + k*slice_dt.

        Args:
            static_occupancy: (rows, cols) bool, True = occupied, not yet buffered.
            dynamic_layers: one (rows, cols) bool mask per moving obstacle, not yet buffered.
            velocities: (n, 2) world-frame obstacle velocities [m/s].
            t0: time of the occupancy [s].
            yaw: the robot's current yaw [rad]; every slice is buffered by the footprint at this
                yaw when ``footprint.yaw_conservative`` is false (None: the yaw-swept disk).
        """
        start = time.perf_counter()
        slices = self.buffered_slices(static_occupancy, dynamic_layers, velocities, yaw)
        return self._solve(slices, t0, start)

    def step_buffered(self, buffered: NDArray[np.bool_], t0: float) -> SafetyField:
        """Solve already-buffered slices (K+1, rows, cols) or one grid (rows, cols) (True = occupied)."""
        start = time.perf_counter()
        arr = np.asarray(buffered)
        if arr.ndim == 2:
            arr = arr[None]
        if arr.ndim != 3:
            raise InputError(f"buffered must be (K+1, rows, cols) or (rows, cols), got shape {arr.shape}")
        for k in range(arr.shape[0]):
            check_occupancy(arr[k], self.geometry.shape, f"buffered[{k}]")
        return self._solve(arr, t0, start)

    def _solve(self, slices: NDArray[np.bool_], t0: float, start: float) -> SafetyField:
        if not np.isfinite(t0):
            raise InputError(f"t0 must be a finite time in seconds, got {t0}")
        n = len(slices)
        prev, prev_slices = self._previous, self._previous_slices
        warm = prev is not None and prev_slices is not None and prev.shape == slices.shape
        if warm:
            changed = (slices != prev_slices).reshape(n, -1).any(axis=1)
        else:
            changed = np.ones(n, bool)
        # identical slices (no moving obstacle, or one that has left the grid by slice k) are
        # solved once: rep[k] is a kept (unchanged) slice equal to slice k if there is one, else
        # the first changed slice equal to it
        first: dict[bytes, int] = {}
        keys = [sl.tobytes() for sl in slices]
        for k in np.flatnonzero(~changed):
            first.setdefault(keys[k], int(k))
        rep = np.array([first.setdefault(key, k) for k, key in enumerate(keys)])
        todo = changed & (rep == np.arange(n))  # the slices solved now
        h = prev if warm else np.zeros(slices.shape)  # replaced, or copied before a partial update
        # worst residual over the slices returned: the kept slices' (from earlier steps) and the new ones
        residual = self._previous_residual if warm and not todo.all() else 0.0
        cycles, solve_s, converged = 0, 0.0, True
        setup = time.perf_counter() - start
        if todo.any():
            prev_v = self._previous_guidance
            every = bool(todo.all())  # the usual case with moving obstacles: no fancy-index copies
            warm_v = None
            if warm and prev_v is not None and prev_v.shape[0] == n:
                warm_v = prev_v if every else prev_v[todo]
            f, dirichlet = self.solver.problem(slices if every else slices[todo], warm_v)
            v = self.solver.last_guidance
            if v is not None:
                if every:
                    self._previous_guidance = v
                else:
                    full = prev_v.copy() if warm_v is not None else np.zeros((n,) + v.shape[1:])
                    full[todo] = v
                    self._previous_guidance = full
            setup = time.perf_counter() - start
            h_new, info = self.solver.solve(f, dirichlet, (prev if every else prev[todo]) if warm else None)
            if every:
                h = h_new
            else:  # a copy: the previous step's field still holds prev
                h = h.copy()
                h[todo] = h_new
            residual = max(residual, info.residual)
            cycles, solve_s, converged = info.cycles, info.seconds, info.converged
        dup = np.flatnonzero(changed & (rep != np.arange(n)))
        if dup.size:
            if h is prev:
                h = h.copy()
            h[dup] = h[rep[dup]]  # representatives are kept or solved slices: final
            g = self._previous_guidance
            if g is not None and g.shape[0] == n:
                g[dup] = g[rep[dup]]
        self._previous, self._previous_slices, self._previous_residual = h, slices.copy(), residual
        self.last_diagnostics = BuildDiagnostics(
            residual=residual, cycles=cycles, solve_s=solve_s, setup_s=setup,
            converged=converged, warm=warm, solved_slices=int(todo.sum()),
        )
        return SafetyField(h, self.geometry, t0, self.poisson.slice_dt)
