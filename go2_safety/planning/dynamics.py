"""Discrete-time reduced-order models x_{k+1} = F(x_k, u_k) with analytic Jacobians.

Every model evaluates F and its Jacobians vectorised over a batch of (state, input) pairs
(one call for a whole MPC horizon) and also symbolically with CasADi (for the IPOPT
backend). ``position_index`` names the state components that a safety function h reads:
h is evaluated at ``x[..., position_index]``.

Units: positions [m], velocities [m/s], heading [rad], time step ``dt`` [s].
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from go2_safety.errors import InputError

Array = NDArray[np.float64]


class Dynamics:
    """Base class: ``n`` states, ``m`` inputs, step ``dt`` [s], positions ``position_index``."""

    n: int
    m: int
    dt: float
    position_index: tuple[int, ...]
    #: True when F is affine in (x, u) so that one linearisation is exact.
    linear: bool = False

    def __init__(self, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InputError(f"dynamics: dt must be a positive finite time step in seconds, got {dt!r}")
        self.dt = float(dt)

    @property
    def d(self) -> int:
        """Dimension of the position that h reads."""
        return len(self.position_index)

    def step(self, x: Array, u: Array) -> Array:
        """F(x, u) for a batch: x (K, n), u (K, m) -> (K, n); also accepts 1-D (n,), (m,)."""
        raise NotImplementedError

    def jacobians(self, x: Array, u: Array) -> tuple[Array, Array]:
        """dF/dx (K, n, n) and dF/du (K, n, m) at a batch x (K, n), u (K, m)."""
        raise NotImplementedError

    def step_casadi(self, x: Any, u: Any) -> Any:
        """F(x, u) on CasADi column vectors x (n, 1), u (m, 1)."""
        raise NotImplementedError

    def position(self, x: Array) -> Array:
        """The positions h reads: x (..., n) -> (..., d)."""
        return np.asarray(x)[..., list(self.position_index)]

    def check_state(self, x: Any, name: str = "state") -> Array:
        """Validate a state: finite, shape (n,). Raises InputError naming the problem."""
        arr = np.asarray(x, dtype=np.float64)
        if arr.shape != (self.n,):
            raise InputError(f"{name} must have shape ({self.n},) for {type(self).__name__}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name} contains NaN or inf: {arr.tolist()}; the estimator must give a finite state")
        return arr


class LinearDynamics(Dynamics):
    """x_{k+1} = A x_k + B u_k with constant A (n, n), B (n, m)."""

    linear = True
    A: Array
    B: Array

    def step(self, x: Array, u: Array) -> Array:
        return np.asarray(x) @ self.A.T + np.asarray(u) @ self.B.T

    def jacobians(self, x: Array, u: Array) -> tuple[Array, Array]:
        k = np.asarray(x).shape[0]
        return np.broadcast_to(self.A, (k, self.n, self.n)), np.broadcast_to(self.B, (k, self.n, self.m))

    def step_casadi(self, x: Any, u: Any) -> Any:
        return self.A @ x + self.B @ u


class SingleIntegrator(LinearDynamics):
    """p_{k+1} = p_k + dt u_k in ``dim`` dimensions: the Go2 velocity reduced-order model.

    State p [m] (dim,), input velocity u [m/s] (dim,).
    """

    def __init__(self, dt: float, dim: int = 2) -> None:
        super().__init__(dt)
        if dim not in (1, 2, 3):
            raise InputError(f"SingleIntegrator: dim must be 1, 2 or 3, got {dim!r}")
        self.n = self.m = dim
        self.position_index = tuple(range(dim))
        self.A = np.eye(dim)
        self.B = self.dt * np.eye(dim)


class DoubleIntegrator(LinearDynamics):
    """State (p, v) with p, v in ``dim`` dimensions, input acceleration a [m/s^2].

    Exact zero-order-hold discretisation: p+ = p + dt v + dt^2/2 a, v+ = v + dt a.
    ``position_gain`` overrides the dt^2/2 factor of the position row (the paper's Eq. (14)
    prints dt/2 there; pass ``position_gain=dt/2`` to reproduce that model literally).
    """

    def __init__(self, dt: float, dim: int = 1, position_gain: float | None = None) -> None:
        super().__init__(dt)
        if dim not in (1, 2, 3):
            raise InputError(f"DoubleIntegrator: dim must be 1, 2 or 3, got {dim!r}")
        g = 0.5 * self.dt**2 if position_gain is None else float(position_gain)
        self.n, self.m = 2 * dim, dim
        self.position_index = tuple(range(dim))
        eye = np.eye(dim)
        self.A = np.block([[eye, self.dt * eye], [np.zeros((dim, dim)), eye]])
        self.B = np.vstack([g * eye, self.dt * eye])


class Unicycle(Dynamics):
    """State (p_x [m], p_y [m], theta [rad]), input (v [m/s], omega [rad/s]), forward Euler.

    x+ = x + dt v cos(theta), y+ = y + dt v sin(theta), theta+ = theta + dt omega.
    """

    n, m = 3, 2
    position_index = (0, 1)

    def step(self, x: Array, u: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        th, v, w = x[..., 2], u[..., 0], u[..., 1]
        out = x.copy()
        out[..., 0] += self.dt * v * np.cos(th)
        out[..., 1] += self.dt * v * np.sin(th)
        out[..., 2] += self.dt * w
        return out

    def jacobians(self, x: Array, u: Array) -> tuple[Array, Array]:
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        k = x.shape[0]
        c, s, v = np.cos(x[:, 2]), np.sin(x[:, 2]), u[:, 0]
        A = np.broadcast_to(np.eye(3), (k, 3, 3)).copy()
        A[:, 0, 2] = -self.dt * v * s
        A[:, 1, 2] = self.dt * v * c
        B = np.zeros((k, 3, 2))
        B[:, 0, 0] = self.dt * c
        B[:, 1, 0] = self.dt * s
        B[:, 2, 1] = self.dt
        return A, B

    def step_casadi(self, x: Any, u: Any) -> Any:
        import casadi as ca

        return ca.vertcat(
            x[0] + self.dt * u[0] * ca.cos(x[2]),
            x[1] + self.dt * u[0] * ca.sin(x[2]),
            x[2] + self.dt * u[1],
        )
