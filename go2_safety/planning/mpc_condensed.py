"""MPC+DCBF for linear models on a condensed QP (states eliminated), active-set solver.

For x_{k+1} = A x_k + B u_k the plan is X = Phi x_k + Gamma U, so the QP has only the
inputs U (N m) and the DCBF slacks as variables, solved exactly by CasADi's active-set
``qrqp``. This is for problems whose steps are tiny compared with the state (paper Ex. 2:
dt = 1e-3 s): there, with alpha = exp(-dt) the DCBF rows differ from the state constraint
by 1e-3 relative, and OSQP's ADMM (sparse or condensed) stalls at max_iter. The DCBF rows
are linearised along the shifted previous plan as in :mod:`go2_safety.planning.mpc_osqp`
(exact for affine h).
"""

from __future__ import annotations

import time

import numpy as np
import casadi as ca
from numpy.typing import ArrayLike

from go2_safety.errors import InputError
from go2_safety.planning.constraints import as_list, query
from go2_safety.planning.problem import Array, MPCSpec, Planner, PlanResult


class CondensedPlanner(Planner):
    """Condensed FTOCP+DCBF QP per step (one QP: RTI; exact for linear models and affine h)."""

    def __init__(self, spec: MPCSpec) -> None:
        mdl = spec.model
        if not mdl.linear:
            raise InputError(f"CondensedPlanner needs linear dynamics; {type(mdl).__name__} is not (use RTIPlanner)")
        self.spec = spec
        N, n, m, nh = spec.horizon, mdl.n, mdl.m, spec.num_h
        A, B = mdl.A, mdl.B
        Phi = np.empty((N + 1, n, n))
        Gam = np.zeros((N + 1, n, N * m))
        Phi[0] = np.eye(n)
        for i in range(N):
            Phi[i + 1] = A @ Phi[i]
            Gam[i + 1] = A @ Gam[i]
            Gam[i + 1][:, i * m : (i + 1) * m] = B
        pos = list(mdl.position_index)
        self._Phi, self._Gam = Phi, Gam
        self._PhiP, self._GamP = Phi[:, pos, :], Gam[:, pos, :]  # (N+1, d, n), (N+1, d, Nm)
        w = np.concatenate([np.tile(spec.state_weights(), N), spec.state_weights(terminal=True)])
        G2 = Gam.reshape((N + 1) * n, N * m)
        self._W, self._G2, self._Phi2 = w, G2, Phi.reshape((N + 1) * n, n)
        H = G2.T @ (w[:, None] * G2) + spec.r * np.eye(N * m)
        if spec.r_rate > 0:
            D = np.eye(N * m) - np.eye(N * m, k=-m)
            H += spec.r_rate * D.T @ D
        ns = spec.n_slack
        self._nu, self._ns = N * m, ns
        P = np.zeros((N * m + ns, N * m + ns))
        P[: N * m, : N * m] = 2.0 * H
        P[N * m :, N * m :] = 2.0 * spec.slack_quadratic * np.eye(ns)
        self._H = ca.DM(P)
        self._lbx = np.concatenate([np.tile(spec.u_lower, N), np.zeros(ns)])
        self._ubx = np.concatenate([np.tile(spec.u_upper, N), np.full(ns, np.inf)])
        self._q = np.concatenate([np.zeros(N * m), np.full(ns, spec.slack_penalty)])
        self._Aq = np.zeros((ns, N * m + ns))
        self._Aq[:, N * m :] = np.eye(ns)
        self._qp = ca.conic(
            "dcbf_qp", "qrqp", {"h": self._H.sparsity(), "a": ca.DM(np.ones((ns, N * m + ns))).sparsity()},
            {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
        )
        self.reset()

    def reset(self) -> None:
        self._U: Array | None = None
        self._warm: dict | None = None
        self._u_prev = np.zeros(self.spec.model.m)

    def step(self, x: ArrayLike, t: float, h, goal: ArrayLike) -> PlanResult:
        t0 = time.perf_counter()
        s, mdl = self.spec, self.spec.model
        N, n, m, nh = s.horizon, mdl.n, mdl.m, s.num_h
        xk = mdl.check_state(x)
        hs = as_list(h, nh)
        xg = s.goal_state(goal)
        times = s.times(float(t))
        U = np.zeros(N * m) if self._U is None else self._U
        X = (self._Phi2 @ xk + self._G2 @ U).reshape(N + 1, n)
        pbar = mdl.position(X)
        hv = np.empty((N + 1, nh))
        G = np.empty((N + 1, nh, mdl.d))
        for j, f in enumerate(hs):
            hv[:, j], G[:, j, :] = query(f, pbar, times)
        # row (i, j): g_{i+1} . p_{i+1}(U) - alpha g_i . p_i(U) + s
        #             >= -h_{i+1} + g_{i+1} . pbar_{i+1} + alpha (h_i - g_i . pbar_i)
        gp = np.einsum("ijc,ic->ij", G, pbar)
        gu = np.einsum("ijc,icu->iju", G, self._GamP)  # (N+1, nh, Nm)
        gx = np.einsum("ijc,icx->ijx", G, self._PhiP)  # (N+1, nh, n)
        rows_u = gu[1:] - s.alpha * gu[:-1]
        rows_x = gx[1:] - s.alpha * gx[:-1]
        rhs = -hv[1:] + gp[1:] + s.alpha * (hv[:-1] - gp[:-1]) - rows_x @ xk
        Gu, rh = rows_u.reshape(N * nh, N * m), rhs.reshape(-1)
        if s.terminal_margin is not None:
            tu = np.einsum("jc,cu->ju", G[N], self._GamP[N])
            tr = s.terminal_margin - hv[N] + gp[N] - np.einsum("jc,cx->jx", G[N], self._PhiP[N]) @ xk
            Gu, rh = np.vstack([Gu, tu]), np.concatenate([rh, tr])
        self._Aq[:, : self._nu] = Gu
        self._q[: self._nu] = 2.0 * self._G2.T @ (self._W * (self._Phi2 @ xk - np.tile(xg, N + 1)))
        self._q[:m] -= 2.0 * s.r_rate * self._u_prev
        args = dict(h=self._H, g=self._q, a=self._Aq, lba=rh, uba=np.inf, lbx=self._lbx, ubx=self._ubx)
        if self._warm is not None:
            args.update(self._warm)
        sol = self._qp(**args)
        stats = self._qp.stats()
        z = np.asarray(sol["x"]).reshape(-1)
        iters = int(stats.get("iter_count", 0))
        if not stats.get("success", False) or not np.all(np.isfinite(z)):
            self.reset()
            zero = np.zeros(m)
            plan = (self._Phi2 @ xk).reshape(N + 1, n)
            return PlanResult(
                u=zero, status="failed", plan=plan, h_value=float(hv[0].min()), slack=float("nan"),
                solve_time_s=time.perf_counter() - t0, iterations=iters, message=f"qrqp: {stats.get('return_status')}",
            )
        Uo = z[: self._nu]
        us = Uo.reshape(N, m)
        slack = max(0.0, float(z[self._nu :].max()))
        u = np.clip(us[0], s.u_lower, s.u_upper)
        self._u_prev = u
        self._U = np.concatenate([Uo[m:], Uo[-m:]])
        self._warm = dict(x0=sol["x"], lam_x0=sol["lam_x"], lam_a0=sol["lam_a"])  # active set of the last QP
        return PlanResult(
            u=u, status="slack" if slack > s.slack_tol else "solved",
            plan=(self._Phi2 @ xk + self._G2 @ Uo).reshape(N + 1, n),
            h_value=float(hv[0].min()), slack=slack, solve_time_s=time.perf_counter() - t0,
            iterations=iters, inputs=us,
        )
