"""Compiled helpers of the SQP-RTI planner's per-step bookkeeping (numba, compiled lazily).

Shifting the previous plan, its slack and its duals by the elapsed time is ~40 small numpy
operations in Python (110 us on the shared 2-core machine); these loops do it in one call
each. Both read rows ``whole + i`` and ``whole + i + 1`` (clamped to the last row) and mix
them with weights ``1 - frac``, ``frac``: linear interpolation at fractional step
``tau = whole + frac``, the last row held past the end.
"""

from __future__ import annotations

import numpy as np

from go2_safety.planning.field_query import warm_up as warm_field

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


def _extend_linear(xs, u_last, A, B, extra, out):
    k, n = xs.shape
    out[:k] = xs
    for r in range(k, k + extra):
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += A[a, b] * out[r - 1, b]
            for b in range(u_last.shape[0]):
                acc += B[a, b] * u_last[b]
            out[r, a] = acc


def extend_linear(xs: np.ndarray, u_last: np.ndarray, A: np.ndarray, B: np.ndarray, extra: int) -> np.ndarray:
    """xs (K, n) followed by ``extra`` rows x+ = A x + B u_last: shape (K + extra, n)."""
    out = np.empty((xs.shape[0] + extra, xs.shape[1]))
    _jit(_extend_linear)(xs, u_last, A, B, int(extra), out)
    return out


def _position_rows(G, hv, alpha, abuf, off_next, off_prev, off_term, margin, l, u, r_cbf, C, CA, xbar, box_l, box_u):
    n1, nh, d = G.shape
    N = n1 - 1
    for i in range(N):  # DCBF row i in the deviation d from xbar: g_{i+1} d_{i+1} - alpha g_i d_i >= alpha h_i - h_{i+1}
        for j in range(nh):
            l[r_cbf + i * nh + j] = alpha * hv[i, j] - hv[i + 1, j]
            for c in range(d):
                abuf[off_next + (i * nh + j) * d + c] = G[i + 1, j, c]
                if i >= 1:
                    abuf[off_prev + ((i - 1) * nh + j) * d + c] = -alpha * G[i, j, c]
    if off_term >= 0:
        for j in range(nh):
            l[r_cbf + N * nh + j] = margin - hv[N, j]
            for c in range(d):
                abuf[off_term + j * d + c] = G[N, j, c]
    m, n = C.shape
    for i in range(N):  # box rows: C (xi_{i+1} - A xi_i) of the linearisation point leaves the bounds
        for b in range(m):
            v = 0.0
            for a in range(n):
                v += C[b, a] * xbar[i + 1, a] - CA[b, a] * xbar[i, a]
            l[i * m + b] = box_l[i * m + b] - v
            u[i * m + b] = box_u[i * m + b] - v


def position_rows(G, hv, alpha, abuf, off_next, off_prev, off_term, margin, l, u, r_cbf, C, CA, xbar, box_l,
                  box_u) -> None:
    """The linearised rows of ``qp_layout.PositionLayout`` written in place (see its ``linearise``)."""
    _jit(_position_rows)(G, hv, float(alpha), abuf, int(off_next), int(off_prev), int(off_term), float(margin), l,
                         u, int(r_cbf), C, CA, xbar, box_l, box_u)


def _merit_linear(xs, us, xg, w_rows, r, r_rate, u_prev, A, B, hv, alpha, margin, has_margin, mu):
    n1, n = xs.shape
    N, m = us.shape
    cost = 0.0
    for i in range(n1):
        for a in range(n):
            e = xs[i, a] - xg[a]
            cost += e * e * w_rows[i, a]
    uu = 0.0
    for i in range(N):
        for b in range(m):
            uu += us[i, b] * us[i, b]
    cost += r * uu
    if r_rate > 0.0:
        rr = 0.0
        for b in range(m):
            d = us[0, b] - u_prev[b]
            rr += d * d
        for i in range(1, N):
            for b in range(m):
                d = us[i, b] - us[i - 1, b]
                rr += d * d
        cost += r_rate * rr
    defect = 0.0
    for i in range(N):
        for a in range(n):
            v = xs[i + 1, a]
            for c in range(n):
                v -= A[a, c] * xs[i, c]
            for b in range(m):
                v -= B[a, b] * us[i, b]
            defect += abs(v)
    viol = 0.0
    for j in range(hv.shape[1]):
        for i in range(N):
            viol += max(0.0, alpha * hv[i, j] - hv[i + 1, j])
        if has_margin:
            viol += max(0.0, margin - hv[N, j])
    return cost + mu * (defect + viol)


def merit_linear(xs, us, xg, w_rows, r, r_rate, u_prev, A, B, hv, alpha, margin, mu) -> float:
    """The RTI line search's L1 merit for a linear model x+ = A x + B u (``RTIPlanner._merit``):
    sum of stage and terminal costs (weights ``w_rows`` (N+1, n)) + mu (||defect||_1 + DCBF
    violation of h (N+1, nh) [+ terminal margin, None = none])."""
    return _jit(_merit_linear)(xs, us, xg, w_rows, float(r), float(r_rate), u_prev, A, B, hv, float(alpha),
                               0.0 if margin is None else float(margin), margin is not None, float(mu))


_WARM = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel here and in ``field_query`` with the
    argument types the planner passes, once per process: the first in-loop step would
    otherwise pay 10-40 ms per kernel (plus numba's own start-up, ~0.6 s, where no other
    numba code ran before), and that time is charged to the simulated clock."""
    global _WARM
    if _WARM:
        return

    N, n = 2, 2
    xs, us, eye = np.zeros((N + 1, n)), np.zeros((N, n)), np.eye(n)
    interp_rows(xs, 0, 0.5, N + 1)
    shift_blocks(np.zeros(8), np.array([0]), np.array([1]), N, 0, 0.5)
    ext = extend_linear(xs, us[-1], eye, eye, 1)
    hv = np.zeros(N + 1)[:, None]
    G = np.zeros((N + 1, n))[:, None, :]
    buf = np.zeros(32)
    position_rows(G, hv, 0.5, buf, 0, 4, -1, 0.0, np.zeros(16), np.zeros(16), 4, eye, eye, ext[: N + 1], np.zeros(4),
                  np.zeros(4))
    merit_linear(xs, us, np.zeros(n), np.ones((N + 1, n)), 1.0, 0.0, np.zeros(n), eye, eye, hv, 0.5, None, 1.0)
    warm_field()
    _WARM = True
