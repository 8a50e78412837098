"""Seeded Monte Carlo closed loops that meet the hypotheses of Thms. 5-8 (tests and ``bench theory``).

1. :func:`dcbf_exit_runs`: the closed-form DCBF-OP filter on the 1-D single integrator with
   Ex. 2's h = 1 - x (goal x = 2 outside C), vectorised over runs,

       x_{k+1} = x_k + dt u_k + d_k,   u_k = min{ kp (2 - x_k), (1 - alpha) h(x_k) / dt },

   (the solution of min 0.5 (u - u_nom)^2 s.t. h(x + dt u) >= alpha h(x)), d_k ~ N(0, sigma^2)
   truncated at +-3 sigma. Why each hypothesis holds exactly:

   - (22): h is affine and E[d_k] = 0, so E[h(x_{k+1}) | F_k] = h(x_k + dt u_k) >= alpha h(x_k)
     (Prop. 2 case 1 with equality), at every state, inside or outside C.
   - Thm. 5's h <= B: with H* = dt kp / (1 - alpha), c = 3 sigma <= dt kp and dt kp < 1, the
     set {h <= M}, M = max(h0, H* + c), is invariant: for h >= H* (x <= 1) u >= kp, so
     h(x + dt u) <= h - dt kp and h_{k+1} <= h_k - dt kp + c <= h_k; for 0 <= h < H* the
     DCBF is active, h(x + dt u) = alpha h and h_{k+1} <= alpha H* + c < M; for h < 0,
     h(x + dt u) <= 0 (u = (1 - alpha) h / dt for -1 < h < 0; for h <= -1,
     h - dt kp (1 + h) < 0), so h_{k+1} <= c <= M. Hence B = M.
   - Thm. 6's (24): E[h(x_k) | F_{k-1}] - h(x_k) = d_{k-1} <= 3 sigma =: delta_F, and (25):
     Var(h(x_{k+1}) | F_k) = Var(d_k) = sigma_t^2 (the truncated normal's variance) =: sigma_F^2.

2. :func:`sup_mario_runs`: SUP-MARIO (Sec. VII-A) with the project's planner holding the
   origin while an obstacle approaches; the true initial state is drawn from the initial
   belief and all noises are Gaussian with the filter's covariances, so
   x_k | G_k ~ N(x_hat_{k|k}, P_{k|k}) exactly (what Thms. 7-8 condition on).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import truncnorm

from go2_safety.errors import InputError
from go2_safety.theory.kalman import LinearGaussianModel, robot_obstacle_model
from go2_safety.theory.sup_mario import SupMario, SupMarioStep, belief_h

Array = NDArray[np.float64]

__all__ = ["DcbfExitRuns", "SupMarioRuns", "dcbf_exit_runs", "obstacle_scenario", "sup_mario_runs"]


@dataclass(frozen=True)
class DcbfExitRuns:
    """h along every run, ``h`` (K + 1, runs) [m]; ``h_pred`` (K, runs) = h(x_k + dt u_k), the
    predicted E[h(x_{k+1}) | F_k]; and the constants B, delta_F, sigma_F of Thms. 5-6."""

    h: Array
    h_pred: Array
    h0: float
    alpha: float
    B: float
    delta_F: float
    sigma_F: float

    def exit_frequency(self, K: int) -> float:
        """Fraction of runs with h(x_k) < 0 for some k <= K (Def. 4)."""
        return float(np.mean(np.any(self.h[: K + 1] < 0.0, axis=0)))


def dcbf_exit_runs(
    alpha: float = 0.9, runs: int = 10_000, K: int = 40, sigma: float = 0.01, h0: float = 0.5,
    dt: float = 0.05, kp: float = 1.0, seed: int = 7,
) -> DcbfExitRuns:
    """Closed loop 1 of the module docstring; raises InputError where the invariance argument fails."""
    c = 3.0 * sigma
    if not (0.0 <= alpha < 1.0 and 0.0 < c <= dt * kp < 1.0 and 0.0 < h0 and runs >= 1 and K >= 1):
        raise InputError(
            f"need alpha in [0, 1), 0 < 3 sigma <= dt kp < 1, h0 > 0, runs, K >= 1; got alpha={alpha}, "
            f"sigma={sigma}, dt={dt}, kp={kp}, h0={h0}, runs={runs}, K={K}"
        )
    rng = np.random.default_rng(seed)
    d = truncnorm.rvs(-3.0, 3.0, scale=sigma, size=(K, runs), random_state=rng)
    x = np.full(runs, 1.0 - h0)
    hs, preds = [1.0 - x], []
    for k in range(K):
        h = 1.0 - x
        x_pred = x + dt * np.minimum(kp * (2.0 - x), (1.0 - alpha) * h / dt)
        preds.append(1.0 - x_pred)
        x = x_pred + d[k]
        hs.append(1.0 - x)
    return DcbfExitRuns(
        h=np.asarray(hs), h_pred=np.asarray(preds), h0=h0, alpha=alpha,
        B=max(h0, dt * kp / (1.0 - alpha) + c), delta_F=c,
        sigma_F=float(truncnorm.std(-3.0, 3.0, scale=sigma)),
    )


def obstacle_scenario(dt: float = 0.05) -> tuple[LinearGaussianModel, Array, Array]:
    """The SUP-MARIO scenario: (model, belief mean x0 (6,), covariance P0 (6, 6)).

    Robot at the origin (its goal); obstacle from (2.0, 0.3) m at (-1, 0) m/s with random
    accelerations (std 0.5 m/s^2); robot process noise 5 mm per step; measurement noise
    5 mm (robot) and 10 mm (obstacle), as from the overhead camera.
    """
    model = robot_obstacle_model(dt, robot_process_std=0.005, robot_meas_std=0.005,
                                 obstacle_accel_std=0.5, obstacle_meas_std=0.01)
    x0 = np.array([0.0, 0.0, 2.0, 0.3, -1.0, 0.0])
    P0 = np.diag([1e-4, 1e-4, 4e-4, 4e-4, 0.1, 0.1])
    return model, x0, P0


@dataclass
class SupMarioRuns:
    """Per-run records: true and belief h (runs, K + 1) [m], first-row flags (runs, K), statuses."""

    h_true: Array
    h_belief: Array
    first_row_ok: NDArray[np.bool_]
    status_counts: dict[str, int]
    sigma_h: float
    steps: list[SupMarioStep] = field(default_factory=list)


def sup_mario_runs(
    controller: SupMario, x0: Array, P0: Array, runs: int, K: int, goal: Array, seed: int = 5,
    keep_steps: int = 3,
) -> SupMarioRuns:
    """Closed loop 2 of the module docstring; the steps of the first ``keep_steps`` runs are kept."""
    model = controller.filter.model
    dt = controller.dt
    rng = np.random.default_rng(seed)
    h_true = np.empty((runs, K + 1))
    h_bel = np.empty((runs, K + 1))
    ok = np.zeros((runs, K), dtype=bool)
    counts: dict[str, int] = {}
    steps: list[SupMarioStep] = []
    sigma_h = 0.0
    for r in range(runs):
        controller.reset(x0, P0)
        x = rng.multivariate_normal(x0, P0)
        for k in range(K + 1):
            y = model.C @ x + rng.multivariate_normal(np.zeros(model.p), model.R)
            s = controller.step(y, k * dt, goal)
            h_true[r, k], h_bel[r, k] = belief_h(x, controller.radius), s.h_belief
            counts[s.status] = counts.get(s.status, 0) + 1
            sigma_h = max(sigma_h, s.sigma_h)
            if k < K:
                ok[r, k] = s.first_row_ok
                if r < keep_steps:
                    steps.append(s)
            x = model.A @ x + model.B @ s.u + rng.multivariate_normal(np.zeros(model.n), model.Q)
    return SupMarioRuns(h_true, h_bel, ok, counts, sigma_h, steps)
