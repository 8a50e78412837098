"""The two QP layouts of the SQP-RTI planner (:mod:`go2_safety.planning.mpc_osqp`).

Both pose the same FTOCP+DCBF QP (:mod:`go2_safety.planning.problem`) linearised at a plan
(xbar, ubar); their optima are the same plan (``tests/test_planning_layout.py``: 1e-7 at
eps 1e-10). The sparsity pattern of each is fixed at construction: a step writes numbers
into the value buffer ``abuf`` (natural order; ``abuf[perm]`` is the CSC data array), ``q``,
``l`` and ``u`` in place, and OSQP is updated in place.

``FullLayout`` (any model): variables (xi_0..xi_N, nu_0..nu_{N-1}, s) in absolute
coordinates; rows x0 (n, xi_0 = x_k), dyn (N n, xi_{i+1} = A_i xi_i + B_i nu_i + c_i), cbf
(n_slack), box (N m), sl (n_slack, s >= 0).

``PositionLayout`` (linear models with a square invertible B, e.g. the Go2's single
integrator): the inputs and xi_0 are eliminated, nu_i = B^-1 (xi_{i+1} - A xi_i), and the
variables are the deviations d_i = xi_i - xbar_i (i = 1..N) and s, so there are no
equality rows and every row reads in the units of a change of the plan: DCBF rows
g_{i+1} d_{i+1} - alpha g_i d_i + s_i >= alpha h_i - h_{i+1} (d_0 = 0), box rows
D B^-1 (d_{i+1} - A d_i) in D [u_lower, u_upper] - D B^-1 (xbar_{i+1} - A xbar_i), D a
positive row scale (1 / the largest entry of each row of B^-1: for the single integrator
the rows read in metres, like the others). The cost is the same function of the plan up to
a constant. Why, measured on the 209 QPs of one captured in-loop dodgeball trial (N = 20,
eps 1e-4, rho 0.02, every QP warm started as in the loop): OSQP needs p50 / p99 / max
25 / 622 / 1000 (max_iter) ADMM iterations in the full layout, whose 42 equality rows (rho
x 1e3 there) and 102 variables slow ADMM where DCBF rows are active, against 25 / 253 / 435
here; and OSQP's relative tolerance (eps_rel x the largest row value) is taken against row
values of the size of h's change instead of g . p (metres times the gradient), so the
returned DCBF rows are violated by at most 3.6e-5 m of h there against 6.5e-4 m in the full
layout (absolute coordinates, as the planner solved before).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from go2_safety.planning.problem import Array, MPCSpec
from go2_safety.planning.rti_kernels import position_rows

INF = 1e30  # OSQP's infinity


class _Pattern:
    """COO entries appended block by block; ``slices`` remember where each block lives."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.size = 0
        self.slices: dict[str, slice] = {}

    def add(self, name: str, rows: np.ndarray, cols: np.ndarray, vals: float | np.ndarray = 0.0) -> None:
        rows, cols = np.ravel(rows), np.ravel(cols)
        self.rows.append(rows)
        self.cols.append(cols)
        self.vals.append(np.broadcast_to(np.asarray(vals, dtype=np.float64), rows.shape).copy())
        self.slices[name] = slice(self.size, self.size + rows.size)
        self.size += rows.size

    def csc(self, shape: tuple[int, int]) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        """The CSC matrix, the natural-order value buffer and perm with csc.data = buf[perm]."""
        rows, cols = np.concatenate(self.rows), np.concatenate(self.cols)
        ids = sp.coo_matrix((np.arange(1, self.size + 1, dtype=np.float64), (rows, cols)), shape=shape).tocsc()
        if ids.nnz != self.size:
            raise RuntimeError("internal error: duplicate entries in the QP constraint pattern")
        perm = ids.data.astype(np.int64) - 1
        return ids, np.concatenate(self.vals), perm


class _Layout:
    """Shared state: sizes, the fixed pattern, P, q, l, u; see the module docstring."""

    #: (row block, width) of the duals shifted with the plan (rows per plan step)
    dual_blocks: tuple[tuple[str, int], ...] = ()

    def __init__(self, spec: MPCSpec) -> None:
        self.spec = spec
        mdl = spec.model
        self.N, self.n, self.m, self.d, self.nh = spec.horizon, mdl.n, mdl.m, mdl.d, spec.num_h
        self.ns = spec.n_slack
        self.pos = np.asarray(mdl.position_index)
        self.alpha = spec.alpha
        self.terminal = spec.terminal_margin is not None

    def _finish(self, pat: _Pattern) -> None:
        self.A, self.abuf, self.perm = pat.csc((self.nrows, self.nz))
        self.sl = pat.slices
        self.lcbf = self.l[self.rows["cbf"]]  # views written in place every step
        self.slack_offset = self.nz - self.ns

    def ax(self) -> Array:
        """The CSC data array for the current values."""
        return self.abuf[self.perm]

    def merit_duals(self, y: Array) -> Array:
        """The duals an L1 merit must exceed (those of the constraints it penalises)."""
        raise NotImplementedError


class FullLayout(_Layout):
    """States, inputs and slack as variables; dynamics as equality rows (any model)."""

    def __init__(self, spec: MPCSpec) -> None:
        super().__init__(spec)
        s, mdl = spec, spec.model
        N, n, m, d, nh, ns, pos = self.N, self.n, self.m, self.d, self.nh, self.ns, self.pos
        self.dual_blocks = (("dyn", n), ("box", m))
        self.nx, self.nu = (N + 1) * n, N * m
        self.nz = self.nx + self.nu + ns
        iu, isl = self.nx, self.nx + self.nu
        r_dyn, r_cbf = n, n + N * n
        r_box = r_cbf + ns
        r_sl = r_box + N * m
        self.nrows = r_sl + ns
        self.rows = dict(x0=slice(0, n), dyn=slice(r_dyn, r_cbf), cbf=slice(r_cbf, r_box), box=slice(r_box, r_sl),
                         sl=slice(r_sl, self.nrows))
        pat = _Pattern()
        ar = np.arange
        pat.add("x0", ar(n), ar(n), 1.0)
        i_, a_ = np.meshgrid(ar(N), ar(n), indexing="ij")
        pat.add("dyn_next", r_dyn + i_ * n + a_, (i_ + 1) * n + a_, 1.0)
        pat.add("slack", r_cbf + ar(ns), isl + ar(ns), 1.0)
        pat.add("box", r_box + ar(N * m), iu + ar(N * m), 1.0)
        pat.add("slack_pos", r_sl + ar(ns), isl + ar(ns), 1.0)
        i_, a_, b_ = np.meshgrid(ar(N), ar(n), ar(n), indexing="ij")
        pat.add("negA", r_dyn + i_ * n + a_, i_ * n + b_)
        i_, a_, b_ = np.meshgrid(ar(N), ar(n), ar(m), indexing="ij")
        pat.add("negB", r_dyn + i_ * n + a_, iu + i_ * m + b_)
        i_, j_, c_ = np.meshgrid(ar(N), ar(nh), ar(d), indexing="ij")
        pat.add("g_next", r_cbf + i_ * nh + j_, (i_ + 1) * n + pos[c_])
        pat.add("g_prev", r_cbf + i_ * nh + j_, i_ * n + pos[c_])
        if self.terminal:
            j_, c_ = np.meshgrid(ar(nh), ar(d), indexing="ij")
            pat.add("g_term", r_cbf + N * nh + j_, N * n + pos[c_])
        self.l = np.zeros(self.nrows)
        self.u = np.zeros(self.nrows)
        self.u[self.rows["cbf"]] = INF
        self.l[self.rows["box"]] = np.tile(s.u_lower, N)
        self.u[self.rows["box"]] = np.tile(s.u_upper, N)
        self.u[self.rows["sl"]] = INF
        self._finish(pat)
        if mdl.linear:
            self.write_jacobians(*mdl.jacobians(np.zeros((N, n)), np.zeros((N, m))))
        # Cost: 0.5 z'Pz + q'z with P constant (weights), q depending on the goal and u_prev.
        w = np.concatenate([np.tile(s.state_weights(), N), s.state_weights(terminal=True)])
        diag = np.concatenate([2.0 * w, np.full(self.nu, 2.0 * s.r), np.full(ns, 2.0 * s.slack_quadratic)])
        P = sp.diags(diag).tolil()
        if s.r_rate > 0:
            for i in range(N):
                for b in range(m):
                    k = iu + i * m + b
                    P[k, k] += 2.0 * s.r_rate * (2.0 if i < N - 1 else 1.0)
                    if i > 0:
                        P[k - m, k] += -2.0 * s.r_rate
        self.P = sp.triu(P.tocsc(), format="csc")
        self._wq = -2.0 * w
        self._goal_idx = np.tile(np.arange(n), N + 1)
        self.q = np.zeros(self.nz)
        self.q[isl:] = s.slack_penalty

    def write_jacobians(self, A: Array, B: Array) -> None:
        self.abuf[self.sl["negA"]] = -np.asarray(A).reshape(-1)
        self.abuf[self.sl["negB"]] = -np.asarray(B).reshape(-1)

    def set_cost(self, xg: Array, xk: Array, u_prev: Array) -> None:
        self.q[: self.nx] = self._wq * xg[self._goal_idx]
        self.q[self.nx : self.nx + self.m] = -2.0 * self.spec.r_rate * u_prev

    def linearise(self, xbar: Array, ubar: Array, xk: Array, G: Array, hv: Array, pbar: Array) -> None:
        """Write the rows linearised at (xbar, ubar) (N+1, n), (N, m); x_k (n,); h (N+1, nh) and
        dh/dp G (N+1, nh, d) at the positions pbar (N+1, d) of xbar."""
        mdl, N, n, nh, a = self.spec.model, self.N, self.n, self.nh, self.alpha
        buf = self.abuf
        buf[self.sl["g_next"]] = G[1:].reshape(-1)
        buf[self.sl["g_prev"]] = (-a * G[:-1]).reshape(-1)
        gp = np.einsum("ijc,ic->ij", G, pbar)
        lc = self.lcbf
        lc[: N * nh] = (gp[1:] - hv[1:] + a * (hv[:-1] - gp[:-1])).reshape(-1)
        if self.terminal:
            buf[self.sl["g_term"]] = G[N].reshape(-1)
            lc[N * nh :] = self.spec.terminal_margin - hv[N] + gp[N]
        self.l[:n] = self.u[:n] = xk
        if not mdl.linear:
            A, B = mdl.jacobians(xbar[:-1], ubar)
            self.write_jacobians(A, B)
            c = mdl.step(xbar[:-1], ubar) - np.einsum("kab,kb->ka", A, xbar[:-1]) - np.einsum("kab,kb->ka", B, ubar)
            self.l[self.rows["dyn"]] = self.u[self.rows["dyn"]] = c.reshape(-1)

    def primal(self, xbar: Array, ubar: Array) -> Array:
        return np.concatenate([xbar.reshape(-1), ubar.reshape(-1), np.zeros(self.ns)])

    def write_primal(self, z: Array, xbar: Array, ubar: Array) -> None:
        z[: self.nx] = xbar.reshape(-1)
        z[self.nx : self.nx + self.nu] = ubar.reshape(-1)

    def fix_initial(self, z: Array, xk: Array) -> None:
        z[: self.n] = xk

    def unpack(self, z: Array, xk: Array) -> tuple[Array, Array]:
        return z[: self.nx].reshape(self.N + 1, self.n), z[self.nx : self.nx + self.nu].reshape(self.N, self.m)

    def merit_duals(self, y: Array) -> Array:
        return y


class PositionLayout(_Layout):
    """xi_1..xi_N and slack as variables; inputs eliminated (linear models, B square invertible)."""

    @staticmethod
    def applies(spec: MPCSpec) -> bool:
        mdl = spec.model
        if not (mdl.linear and mdl.n == mdl.m):
            return False
        B = np.asarray(mdl.B, dtype=np.float64)
        return bool(np.linalg.matrix_rank(B) == mdl.m and np.linalg.cond(B) < 1e8)

    def __init__(self, spec: MPCSpec) -> None:
        super().__init__(spec)
        s, mdl = spec, spec.model
        N, n, m, d, nh, ns, pos = self.N, self.n, self.m, self.d, self.nh, self.ns, self.pos
        self.dual_blocks = (("box", m),)
        Am, Binv = np.asarray(mdl.A, dtype=np.float64), np.linalg.inv(np.asarray(mdl.B, dtype=np.float64))
        self._BinvT, self._AmT = Binv.T.copy(), Am.T.copy()
        Dr = 1.0 / np.abs(Binv).max(axis=1)
        C, CA = Dr[:, None] * Binv, Dr[:, None] * (Binv @ Am)
        self._C, self._CA = C, CA
        b = float(np.asarray(mdl.B)[0, 0])
        si = np.array_equal(Am, np.eye(n)) and np.array_equal(np.asarray(mdl.B), b * np.eye(n))
        self._scalar_si = 1.0 / b if si else None
        self.nz = N * n + ns
        isl = N * n
        r_cbf = N * m
        r_sl = r_cbf + ns
        self.nrows = r_sl + ns
        self.rows = dict(box=slice(0, r_cbf), cbf=slice(r_cbf, r_sl), sl=slice(r_sl, self.nrows))
        pat = _Pattern()
        ar = np.arange
        bc, ac = np.nonzero(C)
        i_ = ar(N)[:, None]
        pat.add("box_next", i_ * m + bc, i_ * n + ac, np.tile(C[bc, ac], (N, 1)).ravel())
        if N > 1:
            bp, ap = np.nonzero(CA)
            i_ = ar(1, N)[:, None]
            pat.add("box_prev", i_ * m + bp, (i_ - 1) * n + ap, np.tile(-CA[bp, ap], (N - 1, 1)).ravel())
        pat.add("slack", r_cbf + ar(ns), isl + ar(ns), 1.0)
        pat.add("slack_pos", r_sl + ar(ns), isl + ar(ns), 1.0)
        i_, j_, c_ = np.meshgrid(ar(N), ar(nh), ar(d), indexing="ij")
        pat.add("g_next", r_cbf + i_ * nh + j_, i_ * n + pos[c_])
        if N > 1:
            i_, j_, c_ = np.meshgrid(ar(1, N), ar(nh), ar(d), indexing="ij")
            pat.add("g_prev", r_cbf + i_ * nh + j_, (i_ - 1) * n + pos[c_])
        if self.terminal:
            j_, c_ = np.meshgrid(ar(nh), ar(d), indexing="ij")
            pat.add("g_term", r_cbf + N * nh + j_, (N - 1) * n + pos[c_])
        self.l = np.zeros(self.nrows)
        self.u = np.zeros(self.nrows)
        self._box_l, self._box_u = np.tile(Dr * s.u_lower, N), np.tile(Dr * s.u_upper, N)
        self.l[: N * m], self.u[: N * m] = self._box_l, self._box_u
        self.u[r_cbf:] = INF
        self._finish(pat)

        # Cost in X = (xi_1..xi_N): U = M X + E0 c0 with c0 = -B^-1 A x_k; r_rate terms on
        # D U - E0 u_prev (D: first differences, row 0 = U_0).
        Nn, Nm = N * n, N * m
        M = np.zeros((Nm, Nn))
        for i in range(N):
            M[i * m : (i + 1) * m, i * n : (i + 1) * n] = Binv
            if i > 0:
                M[i * m : (i + 1) * m, (i - 1) * n : i * n] = -Binv @ Am
        Dm = np.eye(Nm) - np.eye(Nm, k=-m)
        E0 = np.zeros((Nm, m))
        E0[:m] = np.eye(m)
        w = np.concatenate([np.tile(s.state_weights(), N - 1), s.state_weights(terminal=True)])
        R = s.r * np.eye(Nm) + s.r_rate * Dm.T @ Dm
        PX = 2.0 * (np.diag(w) + M.T @ R @ M)
        PX[np.abs(PX) < 1e-14 * np.abs(PX).max()] = 0.0
        self._PX = PX  # (N n, N n), symmetric: the gradient of the cost at the linearisation point
        Pfull = sp.block_diag([sp.csc_matrix(PX), sp.diags(np.full(ns, 2.0 * s.slack_quadratic))], format="csc")
        self.P = sp.triu(Pfull, format="csc")
        # q_X = -2 W tile(x_g) + 2 M' R E0 c0 - 2 r_rate M' D' E0 u_prev = K [x_g; x_k; u_prev]
        Wg = -2.0 * w[:, None] * np.tile(np.eye(n), (N, 1))
        Kx = 2.0 * M.T @ R @ E0 @ (-Binv @ Am)
        Ku = -2.0 * s.r_rate * M.T @ Dm.T @ E0
        self._K = np.hstack([Wg, Kx, Ku])
        self._cost_in = np.empty(2 * n + m)
        self.q = np.zeros(self.nz)
        self.q[isl:] = s.slack_penalty

    def set_cost(self, xg: Array, xk: Array, u_prev: Array) -> None:
        n = self.n
        v = self._cost_in
        v[:n], v[n : 2 * n], v[2 * n :] = xg, xk, u_prev
        self._qX = self._K @ v  # q of the plan's states in absolute coordinates

    def linearise(self, xbar: Array, ubar: Array, xk: Array, G: Array, hv: Array, pbar: Array) -> None:
        """The QP in the deviation from xbar (N+1, n) (xbar[0] = x_k): DCBF rows from h (N+1, nh)
        and dh/dp G (N+1, nh, d) along it, the box rows' bounds, q = P xbar + q_abs. One
        compiled pass for the rows (``rti_kernels.position_rows``)."""
        sl = self.sl
        position_rows(
            G, hv, self.alpha, self.abuf, sl["g_next"].start, sl["g_prev"].start if "g_prev" in sl else -1,
            sl["g_term"].start if self.terminal else -1, self.spec.terminal_margin if self.terminal else 0.0,
            self.l, self.u, self.rows["cbf"].start, self._C, self._CA, xbar, self._box_l, self._box_u,
        )
        x1 = xbar[1:].reshape(-1)
        self._xbar1 = x1
        self.q[: self.N * self.n] = self._PX @ x1 + self._qX

    def primal(self, xbar: Array, ubar: Array) -> Array:
        return np.zeros(self.nz)

    def write_primal(self, z: Array, xbar: Array, ubar: Array) -> None:
        z[: self.N * self.n] = 0.0  # the warm start is the linearisation point

    def fix_initial(self, z: Array, xk: Array) -> None:
        z[: self.N * self.n] = 0.0

    def unpack(self, z: Array, xk: Array) -> tuple[Array, Array]:
        N, n = self.N, self.n
        xs = np.empty((N + 1, n))
        xs[0] = xk
        xs[1:] = (self._xbar1 + z[: N * n]).reshape(N, n)
        if self._scalar_si is not None:  # A = I, B = b I: nu_i = (xi_{i+1} - xi_i) / b
            return xs, (xs[1:] - xs[:-1]) * self._scalar_si
        return xs, (xs[1:] - xs[:-1] @ self._AmT) @ self._BinvT

    def merit_duals(self, y: Array) -> Array:
        return y[self.rows["box"].stop :]
