"""DCBF-OP safety filter (paper Sec. II-C) on OSQP, with P and PD nominal controllers.

    u = argmin_u 0.5 ||u - pi_nom(x)||^2 + slack_penalty * sum(s) + slack_quadratic * ||s||^2
        s.t. h_j(x_k) + dh_j/dp . (p(F(x_k, u)) - p_k) + dt dh_j/dt + s_j >= alpha h_j(x_k),
             u_lower <= u <= u_upper, s >= 0,
i.e. the DCBF condition linearised at the current state (exact for the single integrator
up to the curvature of h). F is linearised at u = pi_nom(x) (exact for linear models).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike

from go2_safety.errors import InputError
from go2_safety.planning.constraints import as_list, query, query_rate
from go2_safety.planning.dynamics import Dynamics, SingleIntegrator
from go2_safety.planning.problem import Array, MPCSpec, Planner, PlanResult, check_time

INF = 1e30


@dataclass(frozen=True)
class ProportionalNominal:
    """pi_nom(x) = -kp (p - goal) [m/s], for velocity-input models (single integrator)."""

    kp: float = 1.0

    def __call__(self, x: Array, goal: Array, model: Dynamics) -> Array:
        if model.m != model.d:
            raise InputError(f"the P nominal controller needs velocity inputs; {type(model).__name__} has m={model.m}")
        return -self.kp * (model.position(x) - goal)


@dataclass(frozen=True)
class PDNominal:
    """pi_nom(x) = -kp (p - goal) - kd v [m/s^2], for the double integrator (state (p, v))."""

    kp: float = 1.0
    kd: float = 2.0

    def __call__(self, x: Array, goal: Array, model: Dynamics) -> Array:
        d = model.d
        if model.n != 2 * d or model.m != d:
            raise InputError(f"the PD nominal controller needs state (p, v) and input a; got {type(model).__name__}")
        return -self.kp * (x[:d] - goal) - self.kd * x[d:]


class DCBFFilter(Planner):
    """One-step DCBF-OP filter. ``spec`` supplies the model, alpha, input box, slack settings."""

    def __init__(self, spec: MPCSpec, nominal=None, **osqp_settings: object) -> None:
        self.spec = spec
        mdl = spec.model
        self.nominal = nominal if nominal is not None else (
            PDNominal() if mdl.n == 2 * mdl.m and not isinstance(mdl, SingleIntegrator) else ProportionalNominal()
        )
        m, nh = mdl.m, spec.num_h
        self._nz = m + nh
        # rows: nh DCBF rows (dense in u, identity in s), m input box rows, nh slack rows
        A = sp.vstack([
            sp.hstack([sp.csc_matrix(np.ones((nh, m))), sp.eye(nh)]),
            sp.hstack([sp.eye(m), sp.csc_matrix((m, nh))]),
            sp.hstack([sp.csc_matrix((nh, m)), sp.eye(nh)]),
        ]).tocsc()
        A.sort_indices()
        # the DCBF entries (rows < nh, columns < m) in CSC data order: column-major
        self._gidx = np.array([k for c in range(m) for k in range(A.indptr[c], A.indptr[c + 1]) if A.indices[k] < nh])
        self._A = A
        k = np.arange(m + nh)
        self._P = sp.csc_matrix((np.ones(m + nh), (k, k)), shape=(m + nh, m + nh))  # diagonal; data set per step
        self._q = np.concatenate([np.zeros(m), np.full(nh, spec.slack_penalty)])
        self._l = np.concatenate([np.zeros(nh), spec.u_lower, np.zeros(nh)])
        self._u = np.concatenate([np.full(nh, INF), spec.u_upper, np.full(nh, INF)])
        self.settings: dict[str, object] = dict(
            eps_abs=1e-6, eps_rel=1e-6, polishing=True, verbose=False, max_iter=4000, warm_starting=True
        )
        self.settings.update(osqp_settings)
        self._solver: osqp.OSQP | None = None

    def reset(self) -> None:
        """The filter keeps no state but the QP workspace; nothing to forget."""

    def step(self, x: ArrayLike, t: float, h, goal: ArrayLike) -> PlanResult:
        """Filter pi_nom(x) at state x (n,), time t [s], toward goal (d,) [m]."""
        t0 = time.perf_counter()
        s, mdl = self.spec, self.spec.model
        xk = mdl.check_state(x)
        hs = as_list(h, s.num_h)
        g_pos = s.goal_state(goal)[list(mdl.position_index)]
        t = check_time(t)
        m, nh = mdl.m, s.num_h
        u_nom = np.asarray(self.nominal(xk, g_pos, mdl), dtype=np.float64)
        pk = mdl.position(xk)[None]
        pred = mdl.step(xk[None], u_nom[None])[0]
        _, Bj = mdl.jacobians(xk[None], u_nom[None])
        Bp = Bj[0][list(mdl.position_index)]
        hv = np.empty(nh)
        G = np.empty((nh, m))
        for j, f in enumerate(hs):
            val, grad = query(f, pk, t)
            hdot = query_rate(f, pk, t)
            hv[j] = val[0]
            G[j] = grad[0] @ Bp
            offset = mdl.position(pred) - Bp @ u_nom - pk[0]
            self._l[j] = (s.alpha - 1.0) * val[0] - mdl.dt * hdot[0] - grad[0] @ offset
        # Each DCBF row is divided by its norm |a_j| (slack s_j = |a_j| s'_j, penalties scaled to
        # match): the same problem, but ADMM converges when a_j is tiny (e.g. dt^2/2 for a
        # double integrator, where the unscaled row needs thousands of iterations).
        norm = np.linalg.norm(G, axis=1)
        norm = np.where(norm > 1e-12, norm, 1.0)
        self._l[:nh] /= norm
        self._q[:m] = -u_nom
        self._q[m:] = s.slack_penalty * norm
        Px = np.concatenate([np.ones(m), 2.0 * s.slack_quadratic * norm**2])
        Ax = self._A.data.copy()
        Ax[self._gidx] = (G / norm[:, None]).T.reshape(-1)  # column-major: per u column, the nh rows
        if self._solver is None:
            self._A.data, self._P.data = Ax, Px
            self._solver = osqp.OSQP()
            self._solver.setup(self._P, self._q, self._A, self._l, self._u, **self.settings)
        else:
            self._solver.update(q=self._q, l=self._l, u=self._u, Ax=Ax, Px=Px)
        res = self._solver.solve(raise_error=False)
        ok = res.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        z = np.array(res.x)
        if not ok or not np.all(np.isfinite(z)):
            zero = np.zeros(m)
            return PlanResult(
                u=zero, status="failed", plan=np.vstack([xk, mdl.step(xk, zero)]), h_value=float(hv.min()),
                slack=float("nan"), solve_time_s=time.perf_counter() - t0, iterations=int(res.info.iter),
                message=f"OSQP: {res.info.status}",
            )
        u = np.clip(z[:m], s.u_lower, s.u_upper)
        slack = max(0.0, float((z[m:] * norm).max()))
        return PlanResult(
            u=u, status="slack" if slack > s.slack_tol else "solved", plan=np.vstack([xk, mdl.step(xk, u)]),
            h_value=float(hv.min()), slack=slack, solve_time_s=time.perf_counter() - t0,
            iterations=int(res.info.iter), inputs=u[None],
        )
