"""Buffering an occupancy grid by the robot's superellipse footprint.

The footprint is ``S = {(x, y): |x/a|^p + |y/b|^p <= 1}`` in the body frame (x forward),
``a = m*L/2``, ``b = m*W/2`` (Go2: L = 0.74 m, W = 0.37 m, m = 1.35, p = 2). A robot whose
centre is at ``c`` with yaw ``psi`` covers ``c + R(psi) S``; it touches an occupied cell iff
``c`` lies in the cell dilated by ``R(psi) S`` (S is point-symmetric). Buffering therefore
dilates the occupancy by ``R(psi) S``; afterwards the robot is treated as its centre point.

Cells are squares, not points: a kernel offset is included when any point of the offset
cell's square could meet the footprint (the disk: the offset shrunk towards the origin by
half a cell per axis; a footprint at a yaw: that point or any of a 9 x 9 lattice of the
cell's points, corners and edges included), so buffering errs towards occupied.

Yaw-conservative default: the single-integrator planner does not control yaw, so by default
the grid is dilated by the union of ``R(psi) S`` over every ``psi``, which is the disk of
radius ``r_max = max_{s in S} |s|`` (``= a`` for p <= 2, larger for p > 2 where the corners
bulge). Any yaw of the real robot is then safe.

At the robot's current yaw (``yaw_conservative: false``, what the authors do: one footprint
per solve at the measured yaw): the yaw is binned to ``YAW_BIN`` (1 degree; S has period pi)
and the bin's kernel is the union of the exact kernels at the bin's centre and both edges,
so a yaw anywhere in the bin is covered up to ``r_max * YAW_BIN / 4`` (about 2 mm for the
authors' footprint, under a tenth of a 0.03 m cell). Binning lets the builder keep the
buffered static map while the yaw stays in a bin (buffering the whole grid costs about a
millisecond).
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray

from go2_safety.config.arena import FootprintConfig
from go2_safety.errors import InputError
from poisson_h.geometry import check_occupancy


def semi_axes(footprint: FootprintConfig) -> tuple[float, float]:
    """(a, b) = (m*L/2, m*W/2) [m]."""
    return footprint.margin * footprint.length / 2.0, footprint.margin * footprint.width / 2.0


def max_radius(footprint: FootprintConfig) -> float:
    """Largest distance from the centre to a footprint point [m] (radius of the yaw-swept disk)."""
    a, b = semi_axes(footprint)
    p = footprint.exponent
    th = np.linspace(0.0, np.pi / 2.0, 20001)
    c, s = np.cos(th), np.sin(th)
    # boundary point along direction (c, s): t with (t c / a)^p + (t s / b)^p = 1
    t = ((c / a) ** p + (s / b) ** p) ** (-1.0 / p)
    return float(t.max())


#: Largest kernel half-size [cells]: the kernel is (2n+1)^2 bytes and each dilation costs as much per cell.
MAX_KERNEL_HALF = 4096


def kernel_half_size(footprint: FootprintConfig, resolution: float) -> int:
    """Half-size n of the (2n+1, 2n+1) dilation kernel of ``footprint`` at ``resolution`` [m/cell]."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution must be a finite number > 0 m/cell, got {resolution}")
    return int(np.ceil(max_radius(footprint) / resolution + 0.5))


def check_fits(footprint: FootprintConfig, resolution: float, shape: tuple[int, int]) -> None:
    """Raise InputError when the footprint is larger than the whole grid (rows, cols) at ``resolution`` [m/cell].

    Beyond the grid diagonal every obstacle cell would cover every cell: there is no free
    space left, and the dilation would only burn time and memory ((2n+1)^2 per cell).
    """
    n = kernel_half_size(footprint, resolution)
    diagonal = float(np.hypot(*shape))
    if n > diagonal:
        raise InputError(
            f"footprint radius {max_radius(footprint):.3g} m ({n} cells of {resolution:g} m) exceeds the grid "
            f"({shape[0]} x {shape[1]} cells, diagonal {diagonal * resolution:.3g} m): every cell would be occupied; "
            "check the footprint (L,W in metres, margin, exponent) and --resolution")


YAW_BIN = math.pi / 180.0  #: yaw bin of the current-yaw footprint [rad]
_YAW_BINS = 180  #: bins over the period pi of the (point-symmetric) footprint

#: the authors' Go2 footprint (PoissonTRO ``inflate_occupancy_grid``): L 0.80 m, W 0.40 m,
#: margin 1.2, exponent 4, at the robot's current yaw
PAPER_FOOTPRINT = FootprintConfig(length=0.80, width=0.40, margin=1.2, exponent=4.0, yaw_conservative=False)


def yaw_bin(yaw: float) -> int:
    """Index of the yaw bin (0 .. 179) holding ``yaw`` [rad]."""
    if not math.isfinite(yaw):
        raise InputError(f"robot yaw must be a finite angle in rad, got {yaw}")
    return int(round(yaw / YAW_BIN)) % _YAW_BINS


@lru_cache(maxsize=256)
def yaw_bin_kernel(footprint: FootprintConfig, resolution: float, bin_index: int) -> NDArray[np.uint8]:
    """Kernel covering every yaw of a bin: the union of the exact kernels at its centre and edges (read-only)."""
    c = bin_index * YAW_BIN
    k = np.zeros_like(footprint_kernel(footprint, resolution, c))
    for yaw in (c - YAW_BIN / 2, c, c + YAW_BIN / 2):
        k |= footprint_kernel(footprint, resolution, yaw)
    k.setflags(write=False)
    return k


@lru_cache(maxsize=64)
def footprint_kernel(footprint: FootprintConfig, resolution: float, yaw: float | None = None) -> NDArray[np.uint8]:
    """Dilation kernel (2n+1, 2n+1) uint8, rows = -y as in the grid, 1 where the footprint reaches.

    Args:
        footprint: the superellipse.
        resolution: cell size [m].
        yaw: body yaw [rad]; None = the yaw-conservative disk (every yaw).

    Cached (the config is frozen); the returned array is read-only.
    """
    n = kernel_half_size(footprint, resolution)
    if n > MAX_KERNEL_HALF:
        raise InputError(f"footprint radius {max_radius(footprint):.3g} m is {n} cells of {resolution:g} m: more than "
                         f"{MAX_KERNEL_HALF} cells; check the footprint (metres) and the resolution")
    a, b = semi_axes(footprint)
    r_max = max_radius(footprint)
    off = np.arange(-n, n + 1) * resolution
    dx, dy = np.meshgrid(off, -off)  # row offset i -> dy = -i * resolution
    sx = np.sign(dx) * np.maximum(np.abs(dx) - resolution / 2.0, 0.0)
    sy = np.sign(dy) * np.maximum(np.abs(dy) - resolution / 2.0, 0.0)
    if yaw is None:
        inside = np.hypot(sx, sy) <= r_max
    else:
        c, s = np.cos(yaw), np.sin(yaw)
        p = footprint.exponent

        def reaches(px, py):  # world offsets -> body frame R(-yaw), superellipse test
            return np.abs((c * px + s * py) / a) ** p + np.abs((-s * px + c * py) / b) ** p <= 1.0

        # the point of the cell nearest the centre (exact when the footprint is axis-aligned),
        # and a 9 x 9 lattice of the cell's points, corners and edges included (a rotated
        # footprint can reach a cell through a corner that is not its nearest point)
        inside = reaches(sx, sy)
        u = (np.arange(9) / 8.0 - 0.5) * resolution
        for ux in u:
            for uy in u:
                inside |= reaches(dx + ux, dy + uy)
    kernel = inside.astype(np.uint8)
    kernel.setflags(write=False)
    return kernel


def buffer_occupancy(
    occupancy: NDArray[np.bool_], resolution: float, footprint: FootprintConfig | None, yaw: float | None = None
) -> NDArray[np.bool_]:
    """Dilate a bool occupancy grid (rows, cols) by the footprint; ``footprint=None`` copies it.

    Cells outside the grid are not treated as occupied here (the grid border is a Dirichlet
    boundary of the Poisson problem anyway).
    """
    occ = check_occupancy(occupancy)
    if footprint is None:
        return occ.copy()
    check_fits(footprint, resolution, occ.shape)
    return dilate(occ, footprint_kernel(footprint, resolution, yaw))


@lru_cache(maxsize=512)
def _row_runs(kernel_bytes: bytes, size: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(first, last) column of each kernel row's run of ones (-1, -2 for an empty row), or None
    when some row has more than one run (then OpenCV dilates)."""
    k = np.frombuffer(kernel_bytes, np.uint8).reshape(size, size)
    lo, hi = np.full(size, -1, np.int64), np.full(size, -2, np.int64)
    for a in range(size):
        idx = np.flatnonzero(k[a])
        if idx.size:
            if idx[-1] - idx[0] + 1 != idx.size:
                return None
            lo[a], hi[a] = idx[0], idx[-1]
    return lo, hi


@njit(cache=True, nogil=True)
def _dilate_runs(src, out, lo, hi, cs):  # pragma: no cover - compiled
    """out = dilation of src (uint8 (rows, cols)) by a kernel whose row a is the run lo[a]..hi[a]
    (OpenCV's convention: out[i, j] = max over kernel cells (a, b) of src[i + a - n, j + b - n],
    cells outside src are 0), from prefix sums cs (rows, cols + 1) of the rows of src."""
    rows, cols = src.shape
    n = len(lo) // 2
    for i in range(rows):
        c = cs[i]
        c[0] = 0
        acc = 0
        for j in range(cols):
            acc += src[i, j]
            c[j + 1] = acc
    out[:, :] = 0
    for i in range(rows):
        o = out[i]
        for a in range(len(lo)):
            s = i + a - n
            if s < 0 or s >= rows or lo[a] > hi[a]:
                continue
            c = cs[s]
            if c[cols] == 0:
                continue
            dl, dr = lo[a] - n, hi[a] - n + 1  # the window of out[j] is src columns j + dl .. j + dr - 1
            j0 = min(max(-dl, 0), cols)  # below j0 the window starts left of the grid
            j1 = max(min(cols - dr, cols), j0)  # from j1 on it ends right of it
            for j in range(j0):
                o[j] |= np.uint8(c[min(max(j + dr, 0), cols)] > 0)
            cl, cr = c[j0 + dl : j1 + dl], c[j0 + dr : j1 + dr]
            om = o[j0:j1]
            for m in range(j1 - j0):
                om[m] |= np.uint8(cr[m] > cl[m])
            for j in range(j1, cols):
                o[j] |= np.uint8(c[cols] > c[min(max(j + dl, 0), cols)])


def dilate(occupancy: NDArray[np.bool_], kernel: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Dilate a bool grid (rows, cols) by a centred odd-sized kernel (cells outside the grid are free).

    Kernels whose rows are single runs of ones (every convex footprint: the disk, the
    superellipse at any yaw) dilate by prefix sums along each row, O(kernel rows) per cell
    instead of OpenCV's O(kernel cells) for a non-rectangular kernel (a moving obstacle's box
    with the Go2 disk kernel of 37 x 37: about 120 us -> 25 us); other kernels go to OpenCV.
    """
    occ = np.ascontiguousarray(occupancy)
    out = np.zeros(occ.shape, bool)
    x, y, w, h = cv2.boundingRect(occ.view(np.uint8))
    if w == 0:
        return out
    # dilate only the occupied bounding box grown by the kernel radius: exact (nothing outside
    # it can be reached) and 3-6x cheaper for a small moving obstacle than the whole grid
    n = kernel.shape[0] // 2
    r0, r1 = max(0, y - n), min(occ.shape[0], y + h + n)
    c0, c1 = max(0, x - n), min(occ.shape[1], x + w + n)
    roi_in = np.ascontiguousarray(occ[r0:r1, c0:c1]).view(np.uint8)
    runs = _row_runs(np.ascontiguousarray(kernel, np.uint8).tobytes(), kernel.shape[0]) if kernel.shape[0] == kernel.shape[1] else None
    if runs is None:
        roi = cv2.dilate(roi_in, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    else:
        roi = np.empty_like(roi_in)
        _dilate_runs(roi_in, roi, runs[0], runs[1], np.empty((roi_in.shape[0], roi_in.shape[1] + 1), np.int32))
    out[r0:r1, c0:c1] = roi.view(bool)
    return out


def buffer_yaw_stack(
    occupancy: NDArray[np.bool_], resolution: float, footprint: FootprintConfig, n_yaw: int | None = None
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Buffered grids for ``n_yaw`` yaws ``psi_k = k*pi/n_yaw`` (S is symmetric: period pi).

    Returns:
        (grids (n_yaw, rows, cols) bool, yaws (n_yaw,) [rad]).
    """
    n = footprint.yaw_slices if n_yaw is None else int(n_yaw)
    if n < 1:
        raise InputError(f"n_yaw must be >= 1, got {n}")
    yaws = np.arange(n) * np.pi / n
    return np.stack([buffer_occupancy(occupancy, resolution, footprint, float(y)) for y in yaws]), yaws


def config_kernel(footprint: FootprintConfig, resolution: float, yaw: float | None = None) -> NDArray[np.uint8]:
    """The kernel the config asks for: the yaw-conservative disk, or the robot's current yaw's bin.

    ``yaw=None`` (unknown yaw) gives the disk even when ``yaw_conservative`` is false: safe for every yaw.
    """
    if footprint.yaw_conservative or yaw is None:
        return footprint_kernel(footprint, resolution, None)
    return yaw_bin_kernel(footprint, resolution, yaw_bin(float(yaw)))


def buffer_by_config(
    occupancy: NDArray[np.bool_], resolution: float, footprint: FootprintConfig, yaw: float | None = None
) -> NDArray[np.bool_]:
    """Buffer by :func:`config_kernel` (the disk, or the footprint at the robot's yaw [rad])."""
    return dilate(check_occupancy(occupancy), config_kernel(footprint, resolution, yaw))
