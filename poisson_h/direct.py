"""Reference solver: the 5-point Poisson problem as one sparse linear system (scipy SuperLU).

Unknown cells u satisfy ``(sum of the 4 neighbours - 4 h_u) / r^2 = f_u``; Dirichlet cells
hold their given value. Every border cell must be Dirichlet (so every unknown has 4
neighbours in the grid).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from go2_safety.errors import SolverError


def _solve_one(f: NDArray[np.float64], dirichlet: NDArray[np.bool_], values: NDArray[np.float64], resolution: float) -> NDArray[np.float64]:
    rows, cols = f.shape
    unknown = ~dirichlet
    idx = -np.ones(f.shape, np.int64)
    n = int(unknown.sum())
    idx[unknown] = np.arange(n)
    ui, uj = np.nonzero(unknown)
    rhs = resolution**2 * f[ui, uj]
    r_list = [np.arange(n)]
    c_list = [np.arange(n)]
    v_list = [np.full(n, -4.0)]
    for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        ni, nj = ui + di, uj + dj
        nidx = idx[ni, nj]
        inner = nidx >= 0
        r_list.append(np.arange(n)[inner])
        c_list.append(nidx[inner])
        v_list.append(np.ones(int(inner.sum())))
        rhs[~inner] -= values[ni[~inner], nj[~inner]]
    a = sp.csc_matrix(
        (np.concatenate(v_list), (np.concatenate(r_list), np.concatenate(c_list))), shape=(n, n)
    )
    try:
        sol = spla.splu(a, permc_spec="COLAMD").solve(rhs)
    except RuntimeError as err:  # singular factor
        raise SolverError(f"sparse direct Poisson solve failed: {err}") from None
    out = values.astype(np.float64, copy=True)
    out[ui, uj] = sol
    return out


def solve_direct(
    f: NDArray[np.float64],
    dirichlet: NDArray[np.bool_],
    resolution: float,
    values: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Solve a batch of Poisson problems exactly (up to round-off).

    Args:
        f: forcing (B, rows, cols) or (rows, cols) [1/m].
        dirichlet: Dirichlet cells, same shape as f (or (rows, cols) shared by the batch);
            must include the whole border.
        resolution: cell size [m].
        values: h on the Dirichlet cells (same shape as f); None = 0.

    Returns:
        h with the shape of f [m].
    """
    f = np.asarray(f, np.float64)
    single = f.ndim == 2
    fb = f[None] if single else f
    db = np.broadcast_to(dirichlet, fb.shape)
    vb = np.zeros_like(fb) if values is None else np.broadcast_to(np.asarray(values, np.float64), fb.shape)
    for d in db:
        if not (d[0].all() and d[-1].all() and d[:, 0].all() and d[:, -1].all()):
            raise SolverError("every border cell must be a Dirichlet cell")
    out = np.stack([_solve_one(fb[k], db[k], vb[k], resolution) for k in range(fb.shape[0])])
    return out[0] if single else out
