"""The same FTOCP+DCBF (:mod:`go2_safety.planning.problem`) solved to convergence by IPOPT.

The reference for correctness and speed of the RTI backend. Dynamics are symbolic CasADi
(``Dynamics.step_casadi``); h is any SafetyFunction, wrapped as a CasADi ``Callback`` that
evaluates all N+1 horizon points in one vectorised call and supplies the exact gradient
(block-diagonal Jacobian). Second derivatives of h are not available from the protocol, so
IPOPT runs with a limited-memory (L-BFGS) Hessian.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from go2_safety.errors import InputError
from go2_safety.planning.constraints import as_list, query
from go2_safety.planning.problem import Array, MPCSpec, Planner, PlanResult


class _HCallback(ca.Callback):
    """h at M points: input (d, M) positions, output (M, 1); times and h set per step."""

    def __init__(self, name: str, d: int, M: int) -> None:
        ca.Callback.__init__(self)
        self.d, self.M = d, M
        self.h = None
        self.times = np.zeros(M)
        self._jac: _HJacobian | None = None
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.d, self.M)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.M, 1)

    def eval(self, arg):
        val, _ = query(self.h, np.asarray(arg[0]).T.reshape(self.M, self.d), self.times, gradient=False)
        return [ca.DM(val)]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _HJacobian(name, self, opts)
        return self._jac


class _HJacobian(ca.Callback):
    """d h / d positions: (M, d*M), row i nonzero in columns d*i .. d*i+d-1."""

    def __init__(self, name: str, parent: _HCallback, opts) -> None:
        ca.Callback.__init__(self)
        self.p = parent
        d, M = parent.d, parent.M
        rows = np.repeat(np.arange(M), d)
        cols = np.arange(d * M)
        self._sp = ca.Sparsity.triplet(M, d * M, rows.tolist(), cols.tolist())
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.p.d, self.p.M) if i == 0 else ca.Sparsity.dense(self.p.M, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self._sp

    def eval(self, arg):
        p = self.p
        _, grad = query(p.h, np.asarray(arg[0]).T.reshape(p.M, p.d), p.times)
        return [ca.DM(self._sp, grad.reshape(-1))]


class IpoptPlanner(Planner):
    """Full NLP solve of FTOCP+DCBF per step, warm started from the shifted previous solution."""

    def __init__(
        self,
        spec: MPCSpec,
        tol: float = 1e-8,
        max_iter: int = 300,
        accept_infeasibility: float = 1e-3,
        ipopt_options: dict | None = None,
    ) -> None:
        self.spec = spec
        self.accept_infeasibility = float(accept_infeasibility)
        s, mdl = spec, spec.model
        N, n, m, nh = s.horizon, mdl.n, mdl.m, s.num_h
        self._cbs = [_HCallback(f"h{j}", mdl.d, N + 1) for j in range(nh)]
        X = ca.MX.sym("X", n, N + 1)
        U = ca.MX.sym("U", m, N)
        S = ca.MX.sym("S", s.n_slack)
        par = ca.MX.sym("p", 2 * n + m)  # x_k, goal state, u_prev
        xk, xg, uprev = par[:n], par[n : 2 * n], par[2 * n :]
        Qd, QN = ca.DM(s.state_weights()), ca.DM(s.state_weights(terminal=True))
        J = 0
        prev = uprev
        for i in range(N):
            e = X[:, i] - xg
            J += ca.dot(Qd * e, e) + s.r * ca.dot(U[:, i], U[:, i])
            if s.r_rate > 0:
                J += s.r_rate * ca.sumsqr(U[:, i] - prev)
            prev = U[:, i]
        eN = X[:, N] - xg
        J += ca.dot(QN * eN, eN) + s.slack_penalty * ca.sum1(S) + s.slack_quadratic * ca.sumsqr(S)
        g = [X[:, 0] - xk]
        for i in range(N):
            g.append(X[:, i + 1] - mdl.step_casadi(X[:, i], U[:, i]))
        Ppos = X[list(mdl.position_index), :]
        cbf = []
        hs_sym = [cb(Ppos) for cb in self._cbs]
        for i in range(N):
            for j in range(nh):
                cbf.append(hs_sym[j][i + 1] - s.alpha * hs_sym[j][i] + S[i * nh + j])
        if s.terminal_margin is not None:
            for j in range(nh):
                cbf.append(hs_sym[j][N] - s.terminal_margin + S[N * nh + j])
        self._n_eq = n * (N + 1)
        z = ca.vertcat(ca.vec(X), ca.vec(U), S)
        nlp = {"x": z, "f": J, "g": ca.vertcat(*g, *cbf), "p": par}
        base = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.tol": tol, "ipopt.max_iter": max_iter,
            "ipopt.hessian_approximation": "limited-memory", "ipopt.sb": "yes",
        }
        extra = {f"ipopt.{k}": v for k, v in (ipopt_options or {}).items()}
        # cold (a guess, no multipliers): IPOPT's usual barrier start; warm (shifted primal and
        # dual solution of the last step): a small barrier parameter and bound push, so the
        # solve stays at the previous active set instead of re-centring
        cold = {**base, "ipopt.mu_init": 0.1, **extra}
        warm = {
            **base, "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3,
            "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6, **extra,
        }
        self._cold = ca.nlpsol("ftocp_dcbf_cold", "ipopt", nlp, cold)
        self._warm = ca.nlpsol("ftocp_dcbf_warm", "ipopt", nlp, warm)
        self._nx, self._nu = n * (N + 1), m * N
        self._lbx = np.concatenate([np.full(self._nx, -np.inf), np.tile(s.u_lower, N), np.zeros(s.n_slack)])
        self._ubx = np.concatenate([np.full(self._nx, np.inf), np.tile(s.u_upper, N), np.full(s.n_slack, np.inf)])
        ncbf = len(cbf)
        self._lbg = np.zeros(self._n_eq + ncbf)
        self._ubg = np.concatenate([np.zeros(self._n_eq), np.full(ncbf, np.inf)])
        self.reset()

    def reset(self) -> None:
        self._z0: Array | None = None
        self._lam_g: Array | None = None
        self._lam_x: Array | None = None
        self._u_prev = np.zeros(self.spec.model.m)

    def set_guess(self, states: ArrayLike, inputs: ArrayLike) -> None:
        """Initial guess for the next solve: states (N+1, n), inputs (N, m)."""
        s, mdl = self.spec, self.spec.model
        xs, us = np.asarray(states, dtype=np.float64), np.asarray(inputs, dtype=np.float64)
        if xs.shape != (s.horizon + 1, mdl.n) or us.shape != (s.horizon, mdl.m):
            raise InputError(f"guess must be states ({s.horizon + 1}, {mdl.n}) and inputs ({s.horizon}, {mdl.m})")
        self._z0 = np.concatenate([xs.reshape(-1), us.reshape(-1), np.zeros(s.n_slack)])
        self._lam_g = self._lam_x = None

    def step(self, x: ArrayLike, t: float, h, goal: ArrayLike) -> PlanResult:
        t0 = time.perf_counter()
        s, mdl = self.spec, self.spec.model
        N, n, m = s.horizon, mdl.n, mdl.m
        xk = mdl.check_state(x)
        hs = as_list(h, s.num_h)
        xg = s.goal_state(goal)
        times = s.times(float(t))
        for cb, f in zip(self._cbs, hs):
            cb.h, cb.times = f, times
        h_now = float(min(query(f, mdl.position(xk)[None], float(t), gradient=False)[0][0] for f in hs))
        if self._z0 is None:
            self._z0 = np.concatenate([np.tile(xk, N + 1), np.zeros(N * m + s.n_slack)])
        self._z0[:n] = xk
        args = dict(x0=self._z0, p=np.concatenate([xk, xg, self._u_prev]), lbx=self._lbx, ubx=self._ubx,
                    lbg=self._lbg, ubg=self._ubg)
        solver = self._cold
        if self._lam_g is not None:
            args.update(lam_g0=self._lam_g, lam_x0=self._lam_x)
            solver = self._warm
        sol = solver(**args)
        stats = solver.stats()
        z = np.asarray(sol["x"]).reshape(-1)
        iters = int(stats.get("iter_count", 0))
        g = np.asarray(sol["g"]).reshape(-1)
        infeas = float(np.max(np.maximum(self._lbg - g, 0.0) + np.maximum(g - self._ubg, 0.0)))
        # on a piecewise-bilinear grid h (kinks at cell edges) L-BFGS may stall near the
        # optimum: a feasible last iterate after max_iter is accepted, like RTI's fallback
        usable = stats.get("success", False) or (
            stats.get("return_status") == "Maximum_Iterations_Exceeded" and infeas <= self.accept_infeasibility
        )
        if not usable or not np.all(np.isfinite(z)):
            zero = np.zeros(m)
            self.reset()
            return PlanResult(
                u=zero, status="failed", plan=np.repeat(xk[None], N + 1, axis=0), h_value=h_now, slack=float("nan"),
                solve_time_s=time.perf_counter() - t0, iterations=iters, message=f"IPOPT: {stats.get('return_status')}",
            )
        xs = z[: self._nx].reshape(N + 1, n)  # casadi vec() is column-major: X[:, i] contiguous
        us = z[self._nx : self._nx + self._nu].reshape(N, m)
        slack = max(0.0, float(z[self._nx + self._nu :].max())) if s.n_slack else 0.0
        u = np.clip(us[0], s.u_lower, s.u_upper)
        self._u_prev = u
        xn = np.vstack([xs[1:], mdl.step(xs[-1:], us[-1:])])
        un = np.vstack([us[1:], us[-1:]])
        self._z0 = np.concatenate([xn.reshape(-1), un.reshape(-1), z[self._nx + self._nu :]])
        self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
        self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
        return PlanResult(
            u=u, status="slack" if slack > s.slack_tol else "solved", plan=xs, h_value=h_now, slack=slack,
            solve_time_s=time.perf_counter() - t0, iterations=iters, inputs=us,
        )
