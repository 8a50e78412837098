"""The floor grid shared with poisson_h: geometry, world <-> cell maps, the static layer.

Convention (``go2_safety/config/arena.py``): world x right, y up, metres. Cell (row i,
col j) has its centre at x = origin_x + (j + 0.5) * res, y = origin_y + (rows - 1 - i + 0.5)
* res; row 0 is the top (largest y). "Grid pixel" coordinates (col, row) are OpenCV's
pixel coordinates on the grid image: the centre of cell (i, j) is at (j, i).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as _MplPath
from numpy.typing import ArrayLike, NDArray

from go2_safety.config.arena import ArenaConfig
from go2_safety.errors import InputError


@dataclass(frozen=True)
class FloorGrid:
    """Geometry of the occupancy grid.

    Attributes:
        origin: world position of the grid's lower-left corner (x, y) [m].
        resolution: cell edge [m/cell].
        shape: (rows, cols).
    """

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    @classmethod
    def from_arena(cls, arena: ArenaConfig) -> "FloorGrid":
        return cls((float(arena.origin[0]), float(arena.origin[1])), float(arena.resolution), arena.shape)

    @property
    def world_to_grid(self) -> NDArray[np.float64]:
        """3x3 affine map (x, y, 1) [m] -> (col, row, 1) grid pixel coordinates."""
        r = self.resolution
        ox, oy = self.origin
        rows = self.shape[0]
        return np.array(
            [[1.0 / r, 0.0, -ox / r - 0.5], [0.0, -1.0 / r, rows - 0.5 + oy / r], [0.0, 0.0, 1.0]]
        )

    def world_to_cell(self, xy: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) world points [m] -> (N, 2) continuous (col, row) grid pixel coordinates."""
        p = _as_points(xy)
        a = self.world_to_grid
        return p @ a[:2, :2].T + a[:2, 2]

    def cell_to_world(self, colrow: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) (col, row) grid pixel coordinates -> (N, 2) world points [m]."""
        c = _as_points(colrow)
        r = self.resolution
        x = self.origin[0] + (c[:, 0] + 0.5) * r
        y = self.origin[1] + (self.shape[0] - 0.5 - c[:, 1]) * r
        return np.stack([x, y], axis=1)

    def cell_centres(self) -> NDArray[np.float64]:
        """World (x, y) of every cell centre, shape (rows, cols, 2) [m]."""
        rows, cols = self.shape
        jj, ii = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
        return self.cell_to_world(np.stack([jj.ravel(), ii.ravel()], axis=1)).reshape(rows, cols, 2)


def _as_points(xy: ArrayLike) -> NDArray[np.float64]:
    p = np.asarray(xy, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 2:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"expected points of shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("points contain NaN or inf")
    return p


def grid_geometry(arena: ArenaConfig):
    """The grid geometry object of poisson_h when that package is present, else FloorGrid.

    Both describe the same cells (same origin, resolution, shape and row convention).
    """
    try:
        from poisson_h import GridGeometry  # type: ignore[attr-defined]
    except ImportError:
        return FloorGrid.from_arena(arena)
    return GridGeometry.from_arena(arena)  # pragma: no cover - until poisson_h lands


def static_layer(
    grid: FloorGrid,
    safe_region: tuple[float, float, float, float],
    polygons: tuple[tuple[tuple[float, float], ...], ...] = (),
) -> NDArray[np.bool_]:
    """Static occupancy: cells outside the walled safe region and cells inside polygons.

    A cell is occupied when its centre lies outside ``safe_region`` (xmin, ymin, xmax, ymax)
    [m] or inside one of ``polygons`` (each a sequence of >= 3 floor vertices (x, y) [m],
    e.g. the ramp's footprint). Returns bool (rows, cols).
    """
    centres = grid.cell_centres()
    x, y = centres[..., 0], centres[..., 1]
    xmin, ymin, xmax, ymax = safe_region
    occ = (x < xmin) | (x > xmax) | (y < ymin) | (y > ymax)
    flat = centres.reshape(-1, 2)
    for k, poly in enumerate(polygons):
        verts = np.asarray(poly, dtype=np.float64)
        if verts.ndim != 2 or verts.shape[1] != 2 or verts.shape[0] < 3:
            raise InputError(f"static polygon {k} needs >= 3 (x, y) vertices, got shape {verts.shape}")
        occ |= _MplPath(verts).contains_points(flat).reshape(occ.shape)
    return occ
