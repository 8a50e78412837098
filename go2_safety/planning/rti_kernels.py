"""Compiled helpers of the SQP-RTI planner's per-step bookkeeping (numba, compiled lazily).

Shifting the previous plan, its slack and its duals by the elapsed time is ~40 small numpy
operations in Python (110 us on the shared 2-core machine); these loops do it in one call
each. Both read rows ``whole + i`` and ``whole + i + 1`` (clamped to the last row) and mix
them with weights ``1 - frac``, ``frac``: linear interpolation at fractional step
``tau = whole + frac``, the last row held past the end.
"""

from __future__ import annotations

import numpy as np

_CACHE: dict[str, object] = {}


def _jit(fn):
    out = _CACHE.get(fn.__name__)
    if out is None:
        from numba import njit

        out = _CACHE[fn.__name__] = njit(cache=True, nogil=True)(fn)
    return out


def _interp_rows(src, whole, frac, out):
    k = src.shape[0]
    for i in range(out.shape[0]):
        a = min(whole + i, k - 1)
        b = min(a + 1, k - 1)
        for j in range(src.shape[1]):
            out[i, j] = (1.0 - frac) * src[a, j] + frac * src[b, j]


def _shift_blocks(v, starts, widths, rows, whole, frac):
    # in place: row i reads rows >= i, which no earlier row has overwritten
    for blk in range(starts.shape[0]):
        s0, w = starts[blk], widths[blk]
        for i in range(rows):
            a = min(whole + i, rows - 1)
            b = min(a + 1, rows - 1)
            for j in range(w):
                v[s0 + i * w + j] = (1.0 - frac) * v[s0 + a * w + j] + frac * v[s0 + b * w + j]


def interp_rows(src: np.ndarray, whole: int, frac: float, count: int) -> np.ndarray:
    """Rows (count, w) of ``src`` (K, w) read at steps whole + frac, whole + 1 + frac, ..."""
    out = np.empty((count, src.shape[1]))
    _jit(_interp_rows)(np.ascontiguousarray(src, dtype=np.float64), int(whole), float(frac), out)
    return out


def shift_blocks(v: np.ndarray, starts: np.ndarray, widths: np.ndarray, rows: int, whole: int, frac: float) -> None:
    """Shift, in place, the blocks of ``v`` (1-D, float64) that start at ``starts`` (B,) and hold
    ``rows`` rows of ``widths`` (B,) entries each (row-major)."""
    _jit(_shift_blocks)(v, starts, widths, int(rows), int(whole), float(frac))
