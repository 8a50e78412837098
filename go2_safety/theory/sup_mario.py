"""SUP-MARIO (Sec. VII-A): MPC+DCBF run on the Kalman belief mean.

The joint state is x = (p_robot, p_obs, v_obs) with the linear model of
:func:`go2_safety.theory.kalman.robot_obstacle_model` (35)-(36): the robot is the
planner's single-integrator reduced-order model, the obstacle a constant-velocity model.
Each step

1. updates the Kalman filter with the measurement y_k -> x_hat_{k|k} (32),
2. builds h from the belief, h(p, t) = ||p - (o_hat + v_hat (t - t_k))|| - r (the planner's
   ``MovingDisk``), i.e. h(xi_i) = ||p_i - o_i|| - r along the plan with the obstacle
   propagated by the same linear model, and xi_0 = x_hat_{k|k} (SUP-MARIO's initial condition),
3. solves the FTOCP+DCBF with the planner passed in (no second MPC here) and applies
   u_k = nu_0^*(x_hat_{k|k}),
4. predicts x_hat_{k+1|k} with u_k.

Why Thm. 7 applies: the model is linear, the noises zero-mean, and h(x) = ||p - o|| - r is
convex in the joint state. The planner linearises the DCBF at the previous plan; for convex
h the linearisation is a lower bound of h and row i = 0 has xi_0 fixed, so a solution with
zero slack satisfies the true h(xi_1) >= alpha h(xi_0) that the proof (53) starts from.
Only that first row matters: slack on later rows does not void the guarantee, while a
step whose applied command violates the first row (slack there, or a failed solve and
the zero-velocity fallback) does not carry it; ``SupMarioStep.first_row_ok`` says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.errors import InputError
from go2_safety.planning.constraints import MovingDisk
from go2_safety.theory.kalman import KalmanFilter, LinearGaussianModel
from go2_safety.theory.risk import RiskEstimate, RiskMonitor

Array = NDArray[np.float64]

__all__ = ["SupMario", "SupMarioStep", "belief_h", "belief_h_std_bound"]

DIM = 2  # floor plane
#: Tolerance of the first-row check [m] (the QP solver's accuracy, OSQP eps 1e-4).
FIRST_ROW_TOL = 1e-4


def belief_h(x: ArrayLike, radius: float) -> Array | float:
    """h(x) = ||p_robot - p_obs|| - r for joint states x (..., 6) [m]."""
    xx = np.asarray(x, dtype=np.float64)
    out = np.linalg.norm(xx[..., :DIM] - xx[..., DIM : 2 * DIM], axis=-1) - radius
    return float(out) if out.ndim == 0 else out


def belief_h_std_bound(P: ArrayLike) -> float:
    """sigma_h with Var(h(x_k) | G_k) <= sigma_h^2 for h = ||p - o|| - r and x_k | G_k ~ N(x_hat, P).

    Gaussian Poincare inequality: Var f(X) <= E[grad f^T P grad f] for Lipschitz f. Here
    grad f = D^T u with D = [I, -I, 0] and u a unit vector, so the bound is
    lambda_max(D P D^T) = lambda_max(Cov(p - o | G_k)) [m^2]. For Thm. 8 (38).
    """
    PP = np.asarray(P, dtype=np.float64)
    D = np.hstack([np.eye(DIM), -np.eye(DIM), np.zeros((DIM, PP.shape[0] - 2 * DIM))])
    return float(np.sqrt(max(np.linalg.eigvalsh(D @ PP @ D.T).max(), 0.0)))


@dataclass(frozen=True)
class SupMarioStep:
    """One SUP-MARIO step.

    u (2,) [m/s] applied command; x_hat (6,) = x_hat_{k|k}; P (6, 6) its covariance;
    h_belief = h(x_hat_{k|k}) [m]; h_pred_next = h(xi_1) [m] with xi_1 = A x_hat + B u for
    the applied u; first_row_ok: h(xi_1) >= alpha h(xi_0) (the constraint (53) that Thm. 7
    rests on; only this row matters, slack on later rows does not); sigma_h the
    standard-deviation bound of :func:`belief_h_std_bound` [m]; plan the planner's
    ``PlanResult``; measured whether y_k was used; risk the monitor's estimate (or None).
    """

    k: int
    t: float
    u: Array
    x_hat: Array
    P: Array
    h_belief: float
    h_pred_next: float
    sigma_h: float
    status: str
    measured: bool
    plan: Any
    risk: RiskEstimate | None
    first_row_ok: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready diagnostics (no plan arrays)."""
        return {
            "k": self.k, "t": self.t, "u": self.u.tolist(), "x_hat": self.x_hat.tolist(),
            "h_belief": self.h_belief, "h_pred_next": self.h_pred_next, "sigma_h": self.sigma_h,
            "status": self.status, "slack": float(self.plan.slack), "measured": self.measured,
            "first_row_ok": self.first_row_ok,
            "risk": None if self.risk is None else self.risk.as_dict(),
        }


class SupMario:
    """pi^SUP-MARIO around a planner with ``step(x, t, h, goal) -> PlanResult`` (Sec. VII-A).

    ``planner``: e.g. ``go2_safety.planning.make_planner(cfg)`` with a 2-D single-integrator
    model of step dt; its ``spec.model`` must match the robot block of ``model`` (Thm. 7
    needs the plan to use the filter's linear model). ``model``: from
    :func:`go2_safety.theory.kalman.robot_obstacle_model`. ``x0``, ``P0``: initial belief (6,),
    (6, 6). ``radius`` [m]: obstacle radius plus robot footprint. ``risk``: optional monitor
    fed h(x_hat_{k|k}) and the plan's h(xi_1) every step.
    """

    def __init__(
        self, planner: Any, model: LinearGaussianModel, x0: ArrayLike, P0: ArrayLike, radius: float,
        risk: RiskMonitor | None = None,
    ) -> None:
        if model.n != 3 * DIM or model.m != DIM:
            raise InputError(f"model must be robot_obstacle_model (n = 6, m = 2), got n = {model.n}, m = {model.m}")
        if not (np.isfinite(radius) and radius > 0):
            raise InputError(f"radius must be > 0 m, got {radius!r}")
        pm = planner.spec.model
        A_r, B_r = model.A[:DIM, :DIM], model.B[:DIM]
        if not (getattr(pm, "linear", False) and pm.n == DIM and np.allclose(pm.A, A_r) and np.allclose(pm.B, B_r)):
            raise InputError(
                "the planner's model must be the robot block of the filter's model (2-D single integrator, "
                f"same dt = {B_r[0, 0]} s): build both from the same dt"
            )
        self.planner, self.radius, self.risk = planner, float(radius), risk
        self.filter = KalmanFilter(model, x0, P0)
        self.alpha = float(planner.spec.alpha)
        self.dt = float(pm.dt)
        self._k = 0

    def reset(self, x0: ArrayLike, P0: ArrayLike) -> None:
        self.filter = KalmanFilter(self.filter.model, x0, P0)
        self.planner.reset()
        if self.risk is not None:
            self.risk.reset()
        self._k = 0

    def safety_function(self, t: float) -> Any:
        """h(p, t') = ||p - (o_hat + v_hat (t' - t))|| - r from the current belief."""
        x = self.filter.x
        return MovingDisk(center=x[DIM : 2 * DIM], velocity=x[2 * DIM :], radius=self.radius, t0=t)

    def step(self, y: ArrayLike | None, t: float, goal: ArrayLike) -> SupMarioStep:
        """Measurement y_k = (p_robot, p_obs) + noise (4,) [m] or None (missing), time t [s], goal (2,) [m]."""
        x_hat = self.filter.update(y).copy()
        P = self.filter.P.copy()
        h = self.safety_function(t)
        plan = self.planner.step(x_hat[:DIM], t, h, goal)
        u = np.asarray(plan.u, dtype=np.float64)
        h_belief = float(belief_h(x_hat, self.radius))
        # h(xi_1) for the command actually applied: xi_1 = A x_hat + B u (the model of (54)).
        xi1 = self.filter.model.A @ x_hat + self.filter.model.B @ u
        h_pred = float(belief_h(xi1, self.radius))
        risk = self.risk.step(h_belief, h_pred) if self.risk is not None else None
        self.filter.predict(u)
        out = SupMarioStep(
            k=self._k, t=float(t), u=u, x_hat=x_hat, P=P, h_belief=h_belief, h_pred_next=h_pred,
            sigma_h=belief_h_std_bound(P), status=plan.status, measured=y is not None, plan=plan, risk=risk,
            first_row_ok=h_pred >= self.alpha * h_belief - FIRST_ROW_TOL,
        )
        self._k += 1
        return out
