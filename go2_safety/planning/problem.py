"""The FTOCP+DCBF problem shared by the OSQP (SQP-RTI) and IPOPT backends, and results.

Decision variables, in this order (the ``Layout``):
    xi_0 .. xi_N   (N+1, n)  predicted states
    nu_0 .. nu_{N-1} (N, m)  inputs
    s              (N * num_h [+ 1])  slack on the DCBF rows (and the terminal-set row)

Problem (paper Sec. III, FTOCP+DCBF; alpha = 0 gives the state-constrained FTOCP):
    min  sum_i (xi_i - x_g)' Q (xi_i - x_g) + nu_i' R nu_i + r_rate ||nu_i - nu_{i-1}||^2
         + (xi_N - x_g)' Q_N (xi_N - x_g) + slack_penalty * sum(s) + slack_quadratic * ||s||^2
    s.t. xi_0 = x_k,  xi_{i+1} = F(xi_i, nu_i),  u_lower <= nu_i <= u_upper,  s >= 0,
         h_j(p(xi_{i+1}), t_k + (i+1) dt) - alpha h_j(p(xi_i), t_k + i dt) + s_ij >= 0,
         [terminal set]  h_j(p(xi_N), t_k + N dt) - terminal_margin + s_term >= 0.
The L1 slack is an exact penalty: for slack_penalty above the largest DCBF multiplier the
slack is zero whenever the DCBF rows are feasible. The small quadratic term does not change
that (its gradient is 0 at s = 0) but keeps OSQP's ADMM converging when slack is active.
nu_{-1} is the previously applied input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.errors import InputError
from go2_safety.planning.dynamics import Dynamics

Array = NDArray[np.float64]

STATUSES = ("solved", "slack", "failed")


@dataclass(frozen=True)
class MPCSpec:
    """Everything that defines the FTOCP+DCBF except the current state, time, h and goal.

    Weights: ``q_pos`` [1/m^2] on position error, ``q_other`` on the other states (velocity
    [s^2/m^2], heading), ``r`` on inputs, ``q_terminal`` on the terminal position error,
    ``r_rate`` on input changes (soft input-rate constraint; 0 = off). ``u_lower``,
    ``u_upper`` (m,) input box (velocity [m/s] for the Go2 ROM). ``terminal_margin``: if
    not None, the terminal set h(xi_N) >= terminal_margin is added (state-constrained MPC).
    """

    model: Dynamics
    horizon: int
    alpha: float
    u_lower: Array
    u_upper: Array
    q_pos: float = 10.0
    q_other: float = 0.0
    r: float = 1.0
    q_terminal: float = 50.0
    r_rate: float = 0.0
    slack_penalty: float = 1e4
    slack_quadratic: float = 1e4
    slack_tol: float = 1e-4
    terminal_margin: float | None = None
    num_h: int = 1
    sqp_iters: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise InputError(f"horizon must be an integer >= 1 step, got {self.horizon!r}")
        if not (isinstance(self.alpha, (int, float)) and 0.0 <= self.alpha < 1.0):
            raise InputError(f"alpha must lie in [0, 1) (DCBF decay per step), got {self.alpha!r}")
        lo = np.broadcast_to(np.asarray(self.u_lower, dtype=np.float64), (self.model.m,)).copy()
        hi = np.broadcast_to(np.asarray(self.u_upper, dtype=np.float64), (self.model.m,)).copy()
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise InputError("input bounds contain NaN")
        if np.any(lo > hi):
            raise InputError(f"input lower bound {lo.tolist()} exceeds upper bound {hi.tolist()}: swap or fix them")
        if np.any(lo > 0) or np.any(hi < 0):
            raise InputError(f"input box [{lo.tolist()}, {hi.tolist()}] must contain 0 (the stop command)")
        object.__setattr__(self, "u_lower", lo)
        object.__setattr__(self, "u_upper", hi)
        for name in ("q_pos", "q_other", "r", "q_terminal", "r_rate", "slack_tol", "slack_quadratic"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be a finite weight >= 0, got {v!r}")
        if not (self.r > 0 or self.r_rate > 0):
            raise InputError("r must be > 0 (or r_rate > 0) so that the QP is strictly convex in the inputs")
        if not (math.isfinite(self.slack_penalty) and self.slack_penalty > 0):
            raise InputError(f"slack_penalty must be > 0, got {self.slack_penalty!r}")
        if self.num_h < 1:
            raise InputError(f"num_h must be >= 1, got {self.num_h!r}")
        if self.sqp_iters < 1:
            raise InputError(f"sqp_iters must be >= 1, got {self.sqp_iters!r}")

    @property
    def n_slack(self) -> int:
        return self.horizon * self.num_h + (self.num_h if self.terminal_margin is not None else 0)

    def state_weights(self, terminal: bool = False) -> Array:
        """Diagonal of Q (or Q_N), shape (n,)."""
        w = np.full(self.model.n, self.q_other)
        w[list(self.model.position_index)] = self.q_terminal if terminal else self.q_pos
        return w

    def goal_state(self, goal: ArrayLike) -> Array:
        """x_g (n,): the goal position (d,) [m] with the other states zero."""
        g = np.asarray(goal, dtype=np.float64)
        d = self.model.d
        if g.shape != (d,) or not np.all(np.isfinite(g)):
            raise InputError(
                f"goal must be a finite position of shape ({d},) in metres, got {np.asarray(goal).tolist()}"
            )
        xg = np.zeros(self.model.n)
        xg[list(self.model.position_index)] = g
        return xg

    def times(self, t: float) -> Array:
        """Times at which plan steps 0..N read h: t + i dt, shape (N+1,) [s]."""
        return check_time(t) + self.model.dt * np.arange(self.horizon + 1)


def check_time(t: float) -> float:
    """A planner step's time t [s] as a float; InputError unless it is finite."""
    t = float(t)
    if not math.isfinite(t):
        raise InputError(f"time t must be finite seconds, got {t!r}")
    return t


def stage_costs(spec: MPCSpec, xs: Array, us: Array, goal: ArrayLike, u_prev: ArrayLike | None = None) -> Array:
    """Per-step cost of a trajectory xs (K+1, n) [or (K, n)], us (K, m): shape (K,)."""
    xg = spec.goal_state(goal)
    k = us.shape[0]
    e = xs[:k] - xg
    cost = e**2 @ spec.state_weights() + spec.r * np.sum(us**2, axis=1)
    if spec.r_rate > 0:
        prev = np.vstack([np.zeros((1, spec.model.m)) if u_prev is None else np.reshape(u_prev, (1, -1)), us[:-1]])
        cost = cost + spec.r_rate * np.sum((us - prev) ** 2, axis=1)
    return cost


@dataclass
class PlanResult:
    """One planner step.

    u: (m,) command to apply (zeros when status is 'failed').
    status: 'solved' | 'slack' (DCBF rows needed slack: least-violating input) | 'failed'.
    plan: (N+1, n) predicted states (DCBF-OP: (2, n), the one-step prediction).
    h_value: h(x, t) (the smallest over the h's when there are several).
    slack: largest DCBF violation in the solution (0 when none, nan when 'failed').
    solve_time_s: wall time of the step [s]; iterations: solver iterations (QP or NLP).
    inputs: (N, m) planned inputs; message: solver status text; qp_solves: QPs this step.
    """

    u: Array
    status: str
    plan: Array
    h_value: float
    slack: float
    solve_time_s: float
    iterations: int
    inputs: Array | None = field(default=None, repr=False)
    message: str = ""
    qp_solves: int = 1


class Planner:
    """Interface of every control law here: ``step`` once per control period, ``reset``."""

    spec: MPCSpec

    def step(self, x: ArrayLike, t: float, h, goal: ArrayLike) -> PlanResult:  # pragma: no cover
        raise NotImplementedError

    def reset(self) -> None:  # pragma: no cover
        raise NotImplementedError
