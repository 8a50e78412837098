"""Dirichlet boundary and right-hand side f of the Poisson problem Laplacian(h) = f.

Given a buffered occupancy grid (True = occupied, shape (rows, cols)):

* Dirichlet cells (h fixed): free cells 8-adjacent to an occupied cell (the "boundary
  cells", h = 0) and every cell of the grid border (h = 0). All other cells, free or
  occupied, are unknowns.
* Average-flux forcing (``forcing: average_flux``): on each 8-connected free component F,
  ``f = -dh0 * L(F) / A(F)``; on each 8-connected obstacle component O,
  ``f = +dh0 * L(O) / A(O)``. A is the cell count times r^2; L is the Euclidean length of
  the component's contours (outer and holes), traced through the centres of its outermost
  cells (which, for free space, are exactly the Dirichlet cells) and straightened by a
  polygon fit of tolerance ``CONTOUR_TOLERANCE`` cells. Counting boundary cells or summing
  the raw 8-connected chain instead overestimates a circle's perimeter (by ~25 % and ~4.5 %).
  By the divergence theorem the mean outward slope of h on the boundary is then dh0, and
  h < 0 inside obstacles. For a disk of radius R: f = -2/R, h = (R^2 - r^2)/(2R).
* Guidance forcing (the default, the authors' method): :mod:`poisson_h.guidance`.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray

from go2_safety.errors import GridError, InputError

#: polygon-fit tolerance used to straighten the staircase of a contour [cells].
CONTOUR_TOLERANCE = 0.7

_RING = np.ones((3, 3), np.uint8)


def dirichlet_mask(occupancy: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Cells where h = 0 is imposed: free cells 8-adjacent to occupied ones, and the border."""
    near_occ = cv2.dilate(occupancy.astype(np.uint8), _RING, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    mask = near_occ & ~occupancy
    mask[0, :] = mask[-1, :] = True
    mask[:, 0] = mask[:, -1] = True
    return mask


def contour_length(mask: NDArray[np.bool_], resolution: float) -> float:
    """Euclidean length of all contours of a bool mask (outer boundaries and holes) [m]."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return resolution * sum(
        cv2.arcLength(cv2.approxPolyDP(c, CONTOUR_TOLERANCE, True), True) for c in contours
    )


@njit(cache=True, nogil=True)
def _paint_ratios(labels, n, length, resolution, out, sign, block):  # pragma: no cover - compiled
    """out += sign * length / (area * resolution) of each cell's component (label 0 = background).

    labels (B * block, cols) holds B grids (out (B, rows, cols)) one below the other, each
    followed by block - rows empty separator rows, which are skipped.
    """
    flat = labels.ravel()
    counts = np.zeros((4, n), np.int64)  # 4 interleaved counters: no store-to-load chain on runs of one label
    m = len(flat) // 4 * 4
    for k in range(0, m, 4):
        counts[0, flat[k]] += 1
        counts[1, flat[k + 1]] += 1
        counts[2, flat[k + 2]] += 1
        counts[3, flat[k + 3]] += 1
    for k in range(m, len(flat)):
        counts[0, flat[k]] += 1
    ratio = np.empty(n, np.float64)
    for i in range(n):
        area = counts[0, i] + counts[1, i] + counts[2, i] + counts[3, i]
        ratio[i] = length[i] / max(area, 1) / resolution
    ratio[0] = 0.0
    ratio *= sign
    rows = out.shape[1]
    for i in range(labels.shape[0]):
        k, r = i // block, i % block
        if r < rows:
            lab, o = labels[i], out[k, r]
            for j in range(labels.shape[1]):
                o[j] += ratio[lab[j]]


def _add_component_ratios(mask: NDArray[np.bool_], resolution: float, out: NDArray[np.float64], sign: float) -> None:
    """out += sign * (contour length / area) of each 8-connected component of ``mask`` [1/m].

    ``mask`` is (B * block, cols): the B grids of ``out`` (B, rows, cols), each followed by
    ``block - rows`` empty rows. One contour pass over the whole mask; each contour is
    credited to the component its first point belongs to (contour points are pixels of the
    mask). Areas are counted and painted by a compiled loop (``connectedComponentsWithStats``
    plus numpy painting took 4x longer: 0.33 ms -> 0.08 ms per call on a 120 x 120 grid).
    """
    if not mask.any():
        return
    m8 = mask.view(np.uint8)
    n, labels = cv2.connectedComponents(m8, connectivity=8, ltype=cv2.CV_32S)
    contours, _ = cv2.findContours(m8, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    length = np.zeros(n, np.float64)
    for c in contours:
        x, y = c[0, 0]
        length[labels[y, x]] += cv2.arcLength(cv2.approxPolyDP(c, CONTOUR_TOLERANCE, True), True)
    _paint_ratios(labels, n, length, float(resolution), out, float(sign), mask.shape[0] // out.shape[0])


def check_grid_for_poisson(occupancy: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Reject grids with no Poisson problem; return the Dirichlet mask."""
    if not occupancy.any():
        raise GridError(
            "the occupancy grid has no occupied cell: there is no obstacle to be safe from "
            "(add the arena walls, or check the threshold / that True means occupied)"
        )
    if occupancy.all():
        raise GridError("the occupancy grid has no free cell (check that True means occupied, or shrink the footprint)")
    dmask = dirichlet_mask(occupancy)
    if not (~occupancy & ~dmask).any():
        raise GridError(
            "no free cell lies more than one cell from an obstacle or the border: the safe set is "
            "empty at this resolution (shrink the footprint or refine the grid)"
        )
    return dmask


@njit(cache=True, nogil=True)
def _dirichlet_batch(occ, out, counts, t):  # pragma: no cover - compiled
    """out[k] = dirichlet_mask(occ[k]) (uint8 views of bool arrays); counts[k] = (occupied cells,
    free non-Dirichlet cells); t: scratch (cols + 2,) uint8. Row-wise loops without branches (they
    vectorise): a 3-row OR into t, then a 3-column OR of t."""
    nb, rows, cols = occ.shape
    t[0] = 0
    t[cols + 1] = 0
    tt = t[1 : cols + 1]
    for k in range(nb):
        o, d = occ[k], out[k]
        n_occ, n_unknown = 0, 0
        for i in range(rows):
            a, b, c = o[max(i - 1, 0)], o[i], o[min(i + 1, rows - 1)]
            dr = d[i]
            for j in range(cols):
                tt[j] = a[j] | b[j] | c[j]
            for j in range(cols):
                dr[j] = (t[j] | t[j + 1] | t[j + 2]) & (1 - b[j])
            if i == 0 or i == rows - 1:
                dr[:] = 1
            dr[0] = 1
            dr[cols - 1] = 1
            for j in range(cols):
                n_occ += b[j]
                n_unknown += (1 - b[j]) & (1 - dr[j])
        counts[k, 0] = n_occ
        counts[k, 1] = n_unknown


def check_grids_for_poisson(occupancy: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """:func:`check_grid_for_poisson` of every grid of a stack (B, rows, cols), in one compiled pass.

    Returns the Dirichlet masks (B, rows, cols); raises the first failing grid's GridError.
    """
    occ = np.ascontiguousarray(occupancy, bool)
    nb, rows, cols = occ.shape
    out = np.empty(occ.shape, bool)
    counts = np.empty((nb, 2), np.int64)
    _dirichlet_batch(occ.view(np.uint8), out.view(np.uint8), counts, np.zeros(cols + 2, np.uint8))
    bad = np.flatnonzero((counts[:, 0] == 0) | (counts[:, 0] == rows * cols) | (counts[:, 1] == 0))
    if bad.size:
        check_grid_for_poisson(occ[bad[0]])  # raises the grid's own error
    return out


def average_flux_forcing(occupancy: NDArray[np.bool_], resolution: float, dh0: float = 1.0) -> NDArray[np.float64]:
    """f (rows, cols) [1/m]: -dh0*L/A per free component, +dh0*L/A per obstacle component."""
    return average_flux_forcing_batch(occupancy[None], resolution, dh0)[0]


def average_flux_forcing_batch(occupancy: NDArray[np.bool_], resolution: float, dh0: float = 1.0) -> NDArray[np.float64]:
    """:func:`average_flux_forcing` of every grid of a stack (B, rows, cols), in one pass.

    The grids are stacked into one tall image with an empty row after each (so no
    8-connected component or contour crosses from one grid to the next, and each grid's
    top and bottom rows border empty cells, as the image edge does for a single grid):
    the same components, contours and f as grid by grid, with one OpenCV call per mask
    instead of one per grid (11 bench slices: about 2.5 ms -> 1 ms).
    """
    if not dh0 > 0:
        raise InputError(f"dh0 must be > 0 (mean boundary slope, m/m), got {dh0}")
    nb, rows, cols = occupancy.shape
    tall = np.zeros((nb, rows + 1, cols), bool)
    out = np.zeros((nb, rows, cols))
    tall[:, :rows] = occupancy
    _add_component_ratios(tall.reshape(-1, cols), resolution, out, dh0)
    tall[:, :rows] = ~occupancy
    _add_component_ratios(tall.reshape(-1, cols), resolution, out, -dh0)
    return out
