"""Grid -> h in one call, the ``.npz`` layout written by ``grid-to-h`` and its plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from go2_safety.config.arena import FootprintConfig
from go2_safety.config.poisson import PoissonConfig
from go2_safety.errors import InputError
from poisson_h.footprint import buffer_by_config
from poisson_h.geometry import GridGeometry, check_occupancy
from poisson_h.solve_info import SolveInfo
from poisson_h.problem import PoissonSolver


def grid_to_h(
    occupancy: NDArray[np.bool_],
    geometry: GridGeometry,
    footprint: FootprintConfig | None = None,
    poisson: PoissonConfig | None = None,
    yaw: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], SolveInfo]:
    """Static h (rows, cols) [m] of an occupancy grid; also the buffered grid and diagnostics.

    ``footprint=None`` takes the grid as already buffered (the grid is the safe region);
    ``yaw`` [rad]: the robot's yaw for a footprint with ``yaw_conservative: false``.
    """
    occ = check_occupancy(occupancy, geometry.shape)
    cfg = poisson or PoissonConfig()
    buffered = occ if footprint is None else buffer_by_config(occ, geometry.resolution, footprint, yaw)
    solver = PoissonSolver(cfg, geometry.resolution)
    f, dirichlet = solver.problem(buffered[None])
    h, info = solver.solve(f, dirichlet)
    return h[0], buffered, info


def spatial_gradient(h: NDArray[np.float64], resolution: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(dh/dx, dh/dy) at the cell centres by central differences (one-sided at the border) [m/m]."""
    d_row, d_col = np.gradient(h, resolution)
    return d_col, -d_row


def save_h(path: str | Path, h: NDArray[np.float64], geometry: GridGeometry, info: SolveInfo, poisson: PoissonConfig,
           footprint: str) -> Path:
    """Write h, grad_x, grad_y and metadata to an ``.npz`` (arrays in the input grid's orientation)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    gx, gy = spatial_gradient(h, geometry.resolution)
    np.savez_compressed(
        out, h=h, grad_x=gx, grad_y=gy,
        resolution=np.float64(geometry.resolution), origin=np.asarray(geometry.origin, np.float64),
        forcing=np.str_(poisson.forcing), solver=np.str_(poisson.solver), footprint=np.str_(footprint),
        residual=np.float64(info.residual), cycles=np.int64(info.cycles),
        axis_convention=np.str_("row 0 = largest y (top of the image), col 0 = smallest x; origin = lower-left corner [m]"),
    )
    return out


def plot_h(path: str | Path, h: NDArray[np.float64], geometry: GridGeometry, occupancy: NDArray[np.bool_]) -> Path:
    """PNG of h with its zero level set and the buffered obstacles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if h.shape != occupancy.shape:
        raise InputError(f"h {h.shape} and occupancy {occupancy.shape} differ in shape")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 5))
    lim = float(np.abs(h).max()) or 1.0
    im = ax.imshow(h, extent=geometry.extent, origin="upper", cmap="RdBu", vmin=-lim, vmax=lim)
    x, y = geometry.cell_centers()
    ax.contour(x, y, h, levels=[0.0], colors="k", linewidths=1.0)
    ax.contour(x, y, h, levels=np.linspace(0, lim, 8)[1:], colors="k", linewidths=0.3, alpha=0.5)
    ax.contourf(x, y, occupancy.astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
    fig.colorbar(im, ax=ax, label="h [m]")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Poisson safety function h (hatched: buffered obstacles)")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
