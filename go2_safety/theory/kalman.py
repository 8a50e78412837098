"""Linear Kalman filter for (35)-(36) and the models SUP-MARIO estimates with (Sec. VII).

    x_{k+1} = A x_k + B u_k + d_k,   d_k ~ N(0, Q)          (35)
    y_k     = C x_k + v_k,           v_k ~ N(0, R)          (36)

The filter keeps the belief mean x_hat_{k|k} = E[x_k | G_k] (32) and covariance P_{k|k};
for Gaussian d, v these are the exact conditional mean and covariance, which Thm. 7 and
Thm. 8 use. :func:`kalman_predict` / :func:`kalman_update` are pure and broadcast over a
leading batch dimension of the mean (the covariance and gain do not depend on the data),
so many belief trajectories can be filtered at once.

Models (positions [m], velocities [m/s], accelerations [m/s^2], dt [s]):

- :func:`constant_velocity_model`: obstacle state (position, velocity) per axis with
  piecewise-constant white acceleration a ~ N(0, sigma_a^2) held over each step:
  Q = sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] per axis, position measured.
- :func:`robot_obstacle_model`: the joint state (p_robot, p_obs, v_obs) of the Go2's
  single-integrator reduced-order model p+ = p + dt u with the constant-velocity obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import block_diag

from go2_safety.errors import InputError

Array = NDArray[np.float64]

__all__ = [
    "KalmanFilter", "LinearGaussianModel", "constant_velocity_model", "kalman_predict",
    "kalman_update", "robot_obstacle_model",
]


def _matrix(name: str, value: ArrayLike, shape: tuple[int, int]) -> Array:
    m = np.atleast_2d(np.asarray(value, dtype=np.float64))
    if m.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InputError(f"{name} contains NaN or inf")
    return m


def _covariance(name: str, value: ArrayLike, n: int) -> Array:
    m = _matrix(name, value, (n, n))
    if not np.allclose(m, m.T, atol=1e-12):
        raise InputError(f"{name} must be symmetric")
    if np.linalg.eigvalsh(m).min() < -1e-12 * max(1.0, float(np.abs(m).max())):
        raise InputError(f"{name} must be positive semidefinite")
    return m


@dataclass(frozen=True)
class LinearGaussianModel:
    """Matrices of (35)-(36): A (n, n), B (n, m), C (p, n), Q (n, n), R (p, p) (R positive definite)."""

    A: Array
    B: Array
    C: Array
    Q: Array
    R: Array

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=np.float64))
        n = A.shape[0]
        B = np.asarray(self.B, dtype=np.float64)
        B = B.reshape(n, -1) if B.ndim < 2 else B
        C = np.atleast_2d(np.asarray(self.C, dtype=np.float64))
        object.__setattr__(self, "A", _matrix("A", A, (n, n)))
        object.__setattr__(self, "B", _matrix("B", B, (n, B.shape[1])))
        object.__setattr__(self, "C", _matrix("C", C, (C.shape[0], n)))
        object.__setattr__(self, "Q", _covariance("Q", self.Q, n))
        R = _covariance("R", self.R, C.shape[0])
        if np.linalg.eigvalsh(R).min() <= 0.0:
            raise InputError("R (measurement noise covariance) must be positive definite")
        object.__setattr__(self, "R", R)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def p(self) -> int:
        return self.C.shape[0]


def kalman_predict(model: LinearGaussianModel, x: Array, P: Array, u: ArrayLike | None = None) -> tuple[Array, Array]:
    """x_hat_{k+1|k} = A x_hat_{k|k} + B u_k,  P_{k+1|k} = A P A^T + Q. ``x`` (n,) or (M, n)."""
    xp = x @ model.A.T
    if u is not None:
        xp = xp + np.asarray(u, dtype=np.float64) @ model.B.T
    return xp, model.A @ P @ model.A.T + model.Q


def kalman_update(model: LinearGaussianModel, x: Array, P: Array, y: ArrayLike) -> tuple[Array, Array, Array]:
    """Measurement update; returns (x_hat_{k|k}, P_{k|k}, gain K (n, p)).

    S = C P C^T + R, K = P C^T S^-1, x_hat += K (y - C x_hat), P = (I - K C) P (I - K C)^T + K R K^T
    (Joseph form, stays symmetric positive semidefinite). ``y`` (p,) or (M, p) with ``x``.
    """
    C, R = model.C, model.R
    S = C @ P @ C.T + R
    K = np.linalg.solve(S, C @ P).T  # P C^T S^-1 (S, P symmetric)
    innovation = np.asarray(y, dtype=np.float64) - x @ C.T
    x_post = x + innovation @ K.T
    IKC = np.eye(model.n) - K @ C
    P_post = IKC @ P @ IKC.T + K @ R @ K.T
    return x_post, 0.5 * (P_post + P_post.T), K


class KalmanFilter:
    """Stateful filter: ``update(y)`` at each measurement, ``predict(u)`` after applying u.

    ``step(y, u_prev)`` does both in the usual order (predict with the previous input, then
    update) and returns x_hat_{k|k}. A missing measurement (y = None) skips the update.
    """

    def __init__(self, model: LinearGaussianModel, x0: ArrayLike, P0: ArrayLike) -> None:
        self.model = model
        x = np.asarray(x0, dtype=np.float64)
        if x.shape != (model.n,) or not np.all(np.isfinite(x)):
            raise InputError(f"x0 must be a finite vector of shape ({model.n},), got {x.shape}")
        self.x = x.copy()
        self.P = _covariance("P0", P0, model.n).copy()

    def predict(self, u: ArrayLike | None = None) -> Array:
        if u is not None:
            uu = np.asarray(u, dtype=np.float64)
            if uu.shape != (self.model.m,) or not np.all(np.isfinite(uu)):
                raise InputError(f"u must be a finite vector of shape ({self.model.m},), got {uu.shape}")
        self.x, self.P = kalman_predict(self.model, self.x, self.P, u)
        return self.x

    def update(self, y: ArrayLike | None) -> Array:
        if y is None:
            return self.x
        yy = np.asarray(y, dtype=np.float64)
        if yy.shape != (self.model.p,) or not np.all(np.isfinite(yy)):
            raise InputError(f"measurement y must be a finite vector of shape ({self.model.p},), got {yy.shape}")
        self.x, self.P, _ = kalman_update(self.model, self.x, self.P, yy)
        return self.x

    def step(self, y: ArrayLike | None, u_prev: ArrayLike | None = None) -> Array:
        self.predict(u_prev)
        return self.update(y)


def constant_velocity_model(dt: float, accel_std: float, meas_std: float, dim: int = 2) -> LinearGaussianModel:
    """Constant-velocity obstacle, state (position (dim), velocity (dim)), position measured.

    A = [[I, dt I], [0, I]], no input (B = 0, one column), C = [I, 0],
    Q = accel_std^2 [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]], R = meas_std^2 I.
    """
    if not (dt > 0 and accel_std >= 0 and meas_std > 0 and dim >= 1):
        raise InputError(f"need dt > 0, accel_std >= 0, meas_std > 0, dim >= 1; got {dt}, {accel_std}, {meas_std}, {dim}")
    I = np.eye(dim)
    A = np.block([[I, dt * I], [np.zeros((dim, dim)), I]])
    G = np.vstack([0.5 * dt**2 * I, dt * I])  # acceleration -> (position, velocity)
    return LinearGaussianModel(
        A=A, B=np.zeros((2 * dim, 1)), C=np.hstack([I, np.zeros((dim, dim))]),
        Q=accel_std**2 * (G @ G.T), R=meas_std**2 * I,
    )


def robot_obstacle_model(
    dt: float, robot_process_std: float, robot_meas_std: float, obstacle_accel_std: float,
    obstacle_meas_std: float, dim: int = 2,
) -> LinearGaussianModel:
    """Joint state x = (p_robot, p_obs, v_obs) (3 dim), input u = commanded robot velocity (dim).

    Robot: p+ = p + dt u + d_p, d_p ~ N(0, robot_process_std^2 I) (single integrator, the
    planner's reduced-order model). Obstacle: :func:`constant_velocity_model`. Measured:
    y = (p_robot, p_obs) + v with stds robot_meas_std, obstacle_meas_std.
    """
    if not (robot_process_std >= 0 and robot_meas_std > 0):
        raise InputError(f"need robot_process_std >= 0 and robot_meas_std > 0; got {robot_process_std}, {robot_meas_std}")
    ob = constant_velocity_model(dt, obstacle_accel_std, obstacle_meas_std, dim)
    I = np.eye(dim)
    A = block_diag(I, ob.A)
    B = np.vstack([dt * I, np.zeros((2 * dim, dim))])
    C = block_diag(I, ob.C)
    Q = block_diag(robot_process_std**2 * I, ob.Q)
    R = block_diag(robot_meas_std**2 * I, ob.R)
    return LinearGaussianModel(A=A, B=B, C=C, Q=Q, R=R)
