"""MPC+DCBF by SQP with real-time iteration (RTI) on OSQP.

Each step linearises the dynamics and the DCBF rows of :mod:`go2_safety.planning.problem`
along the previous plan shifted by the time elapsed since it was computed and solves one QP
(``sqp_iters > 1``: more SQP iterations with an L1 merit-function line search). The QP's
sparsity never changes: the constraint matrix is laid out once, and every step writes its
numbers straight into the CSC data array through a precomputed permutation and calls
``OSQP.update`` + ``solve`` once, warm started from the shifted primal and dual solution.
OSQP is set up lazily on the first step so that its scaling fits the actual h.

The shift is by the real elapsed time, not by one planner step: a planner with dt = 0.1 s
that runs every camera frame (1/60 s) moves its previous plan on by 1/6 of a step,
interpolating linearly between plan points (exact for the single integrator: the planned
path is piecewise linear and the interpolated inputs are the mean inputs over each shifted
step). Past the plan's end the last input is held. The authors' Go2 code additionally
blends the shifted plan with the straight line from the robot to the goal and adds a
seeded uniform random offset (``WarmStart``), which breaks the head-on symmetry of a ball
rolling straight at the robot.

The QP's variables and rows are laid out by :mod:`go2_safety.planning.qp_layout`
(velocity-input models: inputs eliminated, the plan's deviation from the linearisation point
as variables); h and dh/dp of a Poisson ``SafetyField`` come from one compiled pass
(:mod:`go2_safety.planning.field_query`), and the shift of plan, slack and duals from
:mod:`go2_safety.planning.rti_kernels`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike

from go2_safety.errors import InputError
from go2_safety.planning.constraints import as_list, query
from go2_safety.planning.problem import Array, MPCSpec, Planner, PlanResult, check_time
from go2_safety.planning.qp_layout import FullLayout, PositionLayout
from go2_safety.planning.dynamics import LinearDynamics
from go2_safety.planning.rti_kernels import extend_linear, interp_rows, merit_linear, shift_blocks, warm_up

_OK = {osqp.SolverStatus.OSQP_SOLVED}
_MAYBE = {osqp.SolverStatus.OSQP_SOLVED_INACCURATE, osqp.SolverStatus.OSQP_MAX_ITER_REACHED}


class FastOSQP:
    """One OSQP workspace whose per-step calls go straight to the compiled solver.

    ``osqp.OSQP.update``/``solve`` add about 40 us of Python bookkeeping per step (bound
    clipping via ``importlib``, a derivative cache, a namespace per solve); here q/l/u/Ax
    go to ``update_data_vec``/``update_data_mat`` directly. Bounds must already lie in
    [-1e30, 1e30] (OSQP's infinity). Falls back to the public API if the compiled handle
    is missing (other osqp versions).
    """

    def __init__(self, P: sp.csc_matrix, q: Array, A: sp.csc_matrix, l: Array, u: Array, **settings: object) -> None:
        self.prob = osqp.OSQP()
        self.prob.setup(P, q, A, l, u, **settings)
        self._ext = getattr(self.prob, "_solver", None)
        if not all(hasattr(self._ext, k) for k in ("update_data_vec", "update_data_mat", "solve", "info", "solution")):
            self._ext = None

    def update(self, q: Array, l: Array, u: Array, Ax: Array) -> None:
        if self._ext is None:
            self.prob.update(q=q, l=l, u=u, Ax=Ax)
            return
        self._ext.update_data_vec(q=q, l=l, u=u)
        self._ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)

    def warm_start(self, x: Array, y: Array) -> None:
        self.prob.warm_start(x=x, y=y)

    def solve(self):
        """(status_val, status text, iterations, primal residual, x copy, y copy)."""
        if self._ext is None:
            res = self.prob.solve(raise_error=False)
            info, x, y = res.info, res.x, res.y
        else:
            self._ext.solve()
            info, x, y = self._ext.info, self._ext.solution.x, self._ext.solution.y
        return info.status_val, info.status, int(info.iter), float(info.prim_res), np.array(x), np.array(y)


@dataclass(frozen=True)
class WarmStart:
    """How the next linearisation point is made from the previous plan.

    ``blend`` = 1 and ``noise`` = 0: the previous plan shifted by the elapsed time (RTI).
    Otherwise (authors' Go2 code: blend 0.5, noise 0.05 m) the planned positions are
    ``blend * shifted plan + (1 - blend) * straight line from the robot to the goal`` plus a
    uniform offset in [-noise, noise] [m] per coordinate, drawn from a generator seeded with
    ``seed`` at every reset (reproducible). Blending needs a single integrator (inputs =
    velocities, recomputed from the blended positions).
    """

    blend: float = 1.0
    noise: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.blend <= 1.0) or not (math.isfinite(self.noise) and self.noise >= 0.0):
            raise InputError(f"warm start: blend must lie in [0, 1] and noise >= 0 m, got {self.blend}, {self.noise}")

    @property
    def plain(self) -> bool:
        return self.blend == 1.0 and self.noise == 0.0


class RTIPlanner(Planner):
    """SQP-RTI MPC+DCBF on OSQP. ``alpha = 0`` in the spec gives state-constrained MPC.

    ``osqp_settings`` override the defaults (eps 1e-4, polishing off, warm start on, rho 0.02,
    ``max_iter`` 1000). A step whose QP ends at max_iter or "solved inaccurate" is accepted
    only when its primal residual is below ``accept_residual``; otherwise it is 'failed'
    and the command is zero. The first step after ``reset``/``set_guess`` (no shifted plan
    yet) runs up to ``cold_iters`` SQP iterations to converge the initial plan; later steps
    run ``spec.sqp_iters`` (1 = RTI). With ``extra_iter_tol`` [m] set, an RTI step whose QP
    moves a planned position by more than that is followed by one more full-step QP at the
    new plan (a second SQP iteration only where the linearisation was far off).
    ``warm_start`` (:class:`WarmStart`) sets how the previous plan becomes the next
    linearisation point; the plan is always shifted by the time elapsed since the last step
    (a step later than the horizon, or earlier than the last, starts cold).
    ``layout`` (:mod:`go2_safety.planning.qp_layout`): 'position' (inputs eliminated; linear
    models with a square invertible B, the Go2's single integrator), 'full' (any model), or
    'auto' (position where it applies).
    """

    def __init__(
        self,
        spec: MPCSpec,
        accept_residual: float = 1e-3,
        cold_iters: int = 10,
        extra_iter_tol: float | None = None,
        warm_start: WarmStart | None = None,
        layout: str = "auto",
        **osqp_settings: object,
    ) -> None:
        self.spec = spec
        self.warm_start = warm_start if warm_start is not None else WarmStart()
        mdl = spec.model
        if not self.warm_start.plain and not (mdl.linear and mdl.n == mdl.d == mdl.m):
            raise InputError(
                f"the blended warm start needs a single integrator (velocity inputs); {type(mdl).__name__} has "
                f"n={mdl.n}, m={mdl.m}: use warm_start 'shift'"
            )
        self.extra_iter_tol = extra_iter_tol
        self.accept_residual = float(accept_residual)
        self.cold_iters = max(int(cold_iters), spec.sqp_iters)
        self.settings: dict[str, object] = dict(
            eps_abs=1e-4, eps_rel=1e-4, max_iter=1000, polishing=False, warm_starting=True, verbose=False,
            check_termination=5, adaptive_rho_interval=25, scaling=10, rho=0.02,
        )
        self.settings.update(osqp_settings)
        self.layout_kind = layout
        self._build()
        N = spec.horizon
        self._pos = np.asarray(mdl.position_index)
        self._pos_all = bool(np.array_equal(self._pos, np.arange(mdl.n)))  # h reads the whole state
        self._steps = np.arange(N + 1)
        self._ramp = np.linspace(0.0, 1.0, N + 1)[:, None]
        self._w_rows = np.vstack([np.tile(spec.state_weights(), (N, 1)), spec.state_weights(terminal=True)])  # (N+1, n)
        self._dt_steps = spec.times(0.0)
        self._AB = (np.ascontiguousarray(mdl.A, dtype=np.float64), np.ascontiguousarray(mdl.B, dtype=np.float64)) \
            if isinstance(mdl, LinearDynamics) else None
        self._goal_key: tuple | None = None  # (goal as given, x_g) of the last step
        lay, nh = self.layout, spec.num_h
        blocks = [(lay.rows[key].start, w) for key, w in lay.dual_blocks]
        blocks += [(lay.rows["cbf"].start, nh), (lay.rows["sl"].start, nh)]  # their first N nh rows
        self._z_blocks = (np.array([lay.slack_offset]), np.array([nh]))
        self._y_blocks = (np.array([b[0] for b in blocks]), np.array([b[1] for b in blocks]))
        self._solver: FastOSQP | None = None
        warm_up()  # the compiled helpers are ready before the first step (once per process)
        self.reset()

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        lay = self.layout_kind
        if lay not in ("auto", "full", "position"):
            raise InputError(f"layout must be 'auto', 'full' or 'position', got {lay!r}")
        if lay == "auto":
            lay = "position" if PositionLayout.applies(self.spec) else "full"
        if lay == "position" and not PositionLayout.applies(self.spec):
            raise InputError(
                f"layout 'position' needs a linear model with a square invertible B; {type(self.spec.model).__name__} "
                "is not: use layout 'full' or 'auto'"
            )
        self.layout = PositionLayout(self.spec) if lay == "position" else FullLayout(self.spec)
        self.nz, self.nrows = self.layout.nz, self.layout.nrows

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the previous plan, duals and applied input (the next step starts cold)."""
        self._guess: tuple[Array, Array] | None = None
        self._last: tuple[float, Array, Array] | None = None  # (t [s], plan states, inputs) of the last step
        self._warm = False
        self._z: Array | None = None
        self._y: Array | None = None
        self._u_prev = np.zeros(self.spec.model.m)
        self._rng = np.random.default_rng(self.warm_start.seed)

    def set_guess(self, states: ArrayLike, inputs: ArrayLike) -> None:
        """Seed the next linearisation: states (N+1, n) (row 0 is replaced by x_k), inputs (N, m)."""
        N, n, m = self.spec.horizon, self.spec.model.n, self.spec.model.m
        xs = np.asarray(states, dtype=np.float64)
        us = np.asarray(inputs, dtype=np.float64)
        if xs.shape != (N + 1, n) or us.shape != (N, m):
            raise InputError(f"guess must be states ({N + 1}, {n}) and inputs ({N}, {m}); got {xs.shape}, {us.shape}")
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            raise InputError("guess contains NaN or inf")
        self._guess = (xs.copy(), us.copy())
        self._last = None
        self._warm = False
        self._z = None
        self._y = None

    # ------------------------------------------------------------------ step
    def step(self, x: ArrayLike, t: float, h, goal: ArrayLike) -> PlanResult:
        """One control step at state x (n,), time t [s], safety function(s) h, goal (d,) [m]."""
        t0 = time.perf_counter()
        s, mdl, lay = self.spec, self.spec.model, self.layout
        xk = mdl.check_state(x)
        hs = as_list(h, s.num_h)
        xg = self._goal_state(goal)
        t = check_time(t)
        times = t + self._dt_steps  # t + i dt, (N+1,) [s]
        xbar, ubar = self._initial_guess(float(t), xk, xg)
        lay.set_cost(xg, xk, self._u_prev)
        iters = 0
        h_now = 0.0
        n_sqp = s.sqp_iters if self._warm else self.cold_iters
        search = n_sqp > 1  # several SQP iterations: globalised by the merit line search
        extra = self._warm and n_sqp == 1 and self.extra_iter_tol is not None
        qps = 0
        while True:
            hv = self._linearise(xbar, ubar, xk, hs, times)
            if qps == 0:
                h_now = float(hv[0].min())
            z, n_it, text = self._solve()
            iters += n_it
            qps += 1
            if z is None:
                return self._fail(xk, h_now, t0, iters, text)
            xs, us = lay.unpack(z, xk)
            if search:
                found = self._line_search(xbar, ubar, xs, us, hs, times, xg, hv)
                if found is None:  # no merit decrease: keep the first QP's plan (as RTI), or the last iterate
                    if qps > 1:
                        xs, us = xbar, ubar
                    break
                xs, us, step_norm = found
                if step_norm < 1e-7 or qps >= n_sqp:
                    break
            elif not (extra and qps == 1 and self._moved(xs, xbar) > self.extra_iter_tol):
                break
            # relinearise at the new plan (RTI's extra full-step QP when the plan moved a lot)
            xbar, ubar = xs, us
        slack = max(0.0, float(z[lay.slack_offset :].max())) if lay.ns else 0.0
        status = "slack" if slack > s.slack_tol else "solved"
        u = np.clip(us[0], s.u_lower, s.u_upper)
        self._u_prev = u
        self._warm = True
        self._last = (float(t), xs.copy(), us.copy())
        return PlanResult(
            u=u, status=status, plan=xs, h_value=h_now, slack=slack,
            solve_time_s=time.perf_counter() - t0, iterations=iters, inputs=us, qp_solves=qps,
        )

    def _goal_state(self, goal: ArrayLike) -> Array:
        """``spec.goal_state`` (validated), reused while the goal stays the same."""
        g = np.asarray(goal, dtype=np.float64)
        key = self._goal_key
        if key is not None and g.shape == key[0].shape and (g == key[0]).all():
            return key[1]
        xg = self.spec.goal_state(g)
        self._goal_key = (g.copy(), xg)
        return xg

    def _moved(self, xs: Array, xbar: Array) -> float:
        """Largest change of a planned position between linearisation point and QP plan [m]."""
        pos = self._pos
        return float(np.abs(xs[:, pos] - xbar[:, pos]).max())

    def _query_all(self, hs: list, p: Array, times: Array, gradient: bool = True) -> tuple[Array, Array | None]:
        """h (N+1, nh) and, with ``gradient``, dh/dp (N+1, nh, d) at positions p (N+1, d)."""
        if len(hs) == 1:
            v, g = query(hs[0], p, times, gradient)
            return v[:, None], (g[:, None, :] if gradient else None)
        out = [query(f, p, times, gradient) for f in hs]
        hv = np.stack([o[0] for o in out], axis=1)
        return hv, (np.stack([o[1] for o in out], axis=1) if gradient else None)

    def _linearise(self, xbar: Array, ubar: Array, xk: Array, hs: list, times: Array) -> Array:
        """Write the QP linearised at (xbar, ubar); returns h (N+1, nh) along xbar."""
        pbar = xbar if self._pos_all else xbar[:, self._pos]
        hv, G = self._query_all(hs, pbar, times)
        lay = self.layout
        lay.linearise(xbar, ubar, xk, G, hv, pbar)
        if self._z is None:
            self._z = lay.primal(xbar, ubar)
        else:
            lay.fix_initial(self._z, xk)
        return hv

    def _solve(self) -> tuple[Array | None, int, str]:
        """Solve the QP in place; (z or None when failed, iterations, status text)."""
        lay = self.layout
        Ax = lay.ax()
        if self._solver is None:
            lay.A.data = Ax.copy()
            self._solver = FastOSQP(lay.P, lay.q, lay.A, lay.l, lay.u, **self.settings)
        else:
            self._solver.update(lay.q, lay.l, lay.u, Ax)
        self._solver.warm_start(self._z, self._y if self._y is not None else np.zeros(self.nrows))
        st, text, iters, prim_res, z, y = self._solver.solve()
        if (st in _OK or (st in _MAYBE and prim_res <= self.accept_residual)) and np.isfinite(z).all():
            self._z, self._y = z, y
            return z.copy(), iters, text
        return None, iters, text

    def _fail(self, xk: Array, h_now: float, t0: float, iters: int, text: str) -> PlanResult:
        mdl, N = self.spec.model, self.spec.horizon
        plan = np.empty((N + 1, mdl.n))
        plan[0] = xk
        zero = np.zeros(mdl.m)
        for i in range(N):
            plan[i + 1] = mdl.step(plan[i], zero)
        self.reset()
        return PlanResult(
            u=zero, status="failed", plan=plan, h_value=h_now, slack=float("nan"),
            solve_time_s=time.perf_counter() - t0, iterations=iters, message=f"OSQP: {text}",
        )

    def _merit(self, xs: Array, us: Array, hs: list, times: Array, xg: Array, mu: float,
               hv: Array | None = None) -> float:
        """L1 merit: cost + mu (||dynamics defect||_1 + DCBF violation); mu above the QP duals.
        ``hv`` (N+1, nh): h along xs when already known. The cost is ``stage_costs`` summed
        plus the terminal term, written out here (one call per line-search trial)."""
        s, mdl = self.spec, self.spec.model
        if hv is None:
            hv, _ = self._query_all(hs, xs if self._pos_all else xs[:, self._pos], times, gradient=False)
        if self._AB is not None:  # one compiled pass (same sums)
            return merit_linear(xs, us, xg, self._w_rows, s.r, s.r_rate, self._u_prev, self._AB[0], self._AB[1], hv,
                                s.alpha, s.terminal_margin, mu)
        e = xs - xg
        cost = float((e * e * self._w_rows).sum()) + s.r * float((us * us).sum())
        if s.r_rate > 0:
            d0 = us[0] - self._u_prev
            du = us[1:] - us[:-1]
            cost += s.r_rate * (float(d0 @ d0) + float((du * du).sum()))
        defect = float(np.abs(xs[1:] - mdl.step(xs[:-1], us)).sum())
        viol = float(np.maximum(0.0, s.alpha * hv[:-1] - hv[1:]).sum())
        if s.terminal_margin is not None:
            viol += float(np.maximum(0.0, s.terminal_margin - hv[-1]).sum())
        return cost + mu * (defect + viol)

    def _line_search(self, xbar, ubar, xs, us, hs, times, xg, hv_bar=None):
        """Backtracking (1, 1/2, 1/4, 1/8) on the L1 merit from (xbar, ubar) toward the QP
        solution (xs, us): (accepted states, inputs, step length), or None if no trial
        decreased the merit. ``hv_bar``: h along xbar (from the linearisation)."""
        dx, du = xs - xbar, us - ubar
        mu = max(self.spec.slack_penalty, 2.0 * float(np.abs(self.layout.merit_duals(self._y)).max()))
        phi0 = self._merit(xbar, ubar, hs, times, xg, mu, hv_bar)
        tol = 1e-9 * max(1.0, abs(phi0))  # round-off and the QP tolerance: not a decrease to demand
        step = 1.0
        for _ in range(4):
            cx, cu = xbar + step * dx, ubar + step * du
            if self._merit(cx, cu, hs, times, xg, mu) <= phi0 + tol:
                return cx, cu, step * float(np.sqrt(np.sum(dx**2) + np.sum(du**2)))
            step *= 0.5
        return None

    def _initial_guess(self, t: float, xk: Array, xg: Array) -> tuple[Array, Array]:
        """Linearisation point (N+1, n), (N, m) of this step at time t [s]: the set guess, the
        previous plan shifted by the elapsed time (primal and dual warm start shifted alike),
        or rest at x_k; then blended with the line to the goal (``WarmStart``). Row 0 = x_k."""
        s, mdl = self.spec, self.spec.model
        N = s.horizon
        xbar = ubar = None
        if self._guess is not None:
            xbar, ubar = (a.copy() for a in self._guess)
            self._guess = None
        elif self._last is not None:
            t_last, xs, us = self._last
            tau = (t - t_last) / mdl.dt
            if 0.0 <= tau <= N:
                xbar, ubar = self._shift(xs, us, tau)
            else:  # a gap longer than the horizon, or time went back: start cold
                self._warm = False
                self._z = self._y = None
        if xbar is None:
            xbar, ubar = np.repeat(xk[None], N + 1, axis=0), np.zeros((N, mdl.m))
        xbar[0] = xk
        ws = self.warm_start
        if not ws.plain:
            pos = self._pos
            p0 = xk[pos]
            line = p0 + self._ramp * (xg[pos] - p0)
            blended = ws.blend * xbar[:, pos] + (1.0 - ws.blend) * line
            if ws.noise > 0.0:
                blended = blended + self._rng.uniform(-ws.noise, ws.noise, size=blended.shape)
            blended[0] = p0
            xbar[:, pos] = blended
            ubar = np.diff(blended, axis=0) / mdl.dt
        if self._z is not None:
            self.layout.write_primal(self._z, xbar, ubar)
        return xbar, ubar

    def _shift(self, xs: Array, us: Array, tau: float) -> tuple[Array, Array]:
        """The plan read tau steps later (tau >= 0, fractional): states (N+1, n), inputs (N, m).

        States past the plan's end follow F with the last input held; inputs and the slack
        and dual warm start are interpolated the same way (held past the end)."""
        mdl, N = self.spec.model, self.spec.horizon
        whole = int(math.floor(tau))
        frac = tau - whole
        extra = int(math.ceil(tau)) + 1
        if self._AB is not None:  # past the plan's end: the last input held
            ext = extend_linear(xs, us[-1], self._AB[0], self._AB[1], extra)
        else:
            rows = [xs]
            for _ in range(extra):
                rows.append(mdl.step(rows[-1][-1:], us[-1:]))
            ext = np.vstack(rows)
        xn = interp_rows(ext, whole, frac, N + 1)
        un = interp_rows(us, whole, frac, N)
        if self._z is not None and self._y is not None:
            shift_blocks(self._z, self._z_blocks[0], self._z_blocks[1], N, whole, frac)
            shift_blocks(self._y, self._y_blocks[0], self._y_blocks[1], N, whole, frac)
        return xn, un
