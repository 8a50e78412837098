"""The static layer of the occupancy grid shared with poisson_h.

The grid geometry is :class:`poisson_h.GridGeometry` (origin, resolution, shape; row 0 =
largest y, as documented in ``go2_safety/config/arena.py``).
"""

from __future__ import annotations

import numpy as np
from matplotlib.path import Path as _MplPath
from numpy.typing import NDArray

from go2_safety.errors import InputError
from poisson_h import GridGeometry


def cell_centres(grid: GridGeometry) -> NDArray[np.float64]:
    """World (x, y) of every cell centre, shape (rows, cols, 2) [m]."""
    x, y = grid.cell_centers()
    return np.stack([x, y], axis=-1)


def static_layer(
    grid: GridGeometry,
    safe_region: tuple[float, float, float, float],
    polygons: tuple[tuple[tuple[float, float], ...], ...] = (),
) -> NDArray[np.bool_]:
    """Static occupancy: cells outside the walled safe region and cells inside polygons.

    A cell is occupied when its centre lies outside ``safe_region`` (xmin, ymin, xmax, ymax)
    [m] or inside one of ``polygons`` (each a sequence of >= 3 floor vertices (x, y) [m],
    e.g. the ramp's footprint). Returns bool (rows, cols).
    """
    x, y = grid.cell_centers()
    xmin, ymin, xmax, ymax = safe_region
    occ = (x < xmin) | (x > xmax) | (y < ymin) | (y > ymax)
    flat = np.stack([x.ravel(), y.ravel()], axis=1)
    for k, poly in enumerate(polygons):
        verts = np.asarray(poly, dtype=np.float64)
        if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
            raise InputError(f"static polygon {k} needs >= 3 (x, y) vertices, got shape {verts.shape}")
        occ |= _MplPath(verts).contains_points(flat).reshape(occ.shape)
    return occ
