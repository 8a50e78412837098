"""Closed-loop simulation x_{k+1} = F(x_k, pi(x_k)) + d_k with disturbance hooks.

A disturbance is any callable ``d(k, x) -> (n,)`` added to the state after step k; three
are provided (constant, impulse, bounded random). ``plant`` lets the true system differ
from the planner's model (any callable ``(x, u) -> x_next``), e.g. a lagged Go2.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from go2_safety.errors import InputError
from go2_safety.planning.constraints import as_list, query
from go2_safety.planning.problem import Array, Planner

Disturbance = Callable[[int, Array], Array]


@dataclass(frozen=True)
class Constant:
    """d_k = value at every step (e.g. Ex. 2: [0.1 dt, 0])."""

    value: tuple[float, ...]

    def __call__(self, k: int, x: Array) -> Array:
        return np.asarray(self.value, dtype=np.float64)


@dataclass(frozen=True)
class Impulse:
    """d_k = value at step ``at`` only (e.g. Ex. 2: [10 dt, 0] at k = 500)."""

    value: tuple[float, ...]
    at: int

    def __call__(self, k: int, x: Array) -> Array:
        v = np.asarray(self.value, dtype=np.float64)
        return v if k == self.at else np.zeros_like(v)


class RandomBounded:
    """d_k uniform in the ball ||d|| <= bound (seeded): a bounded disturbance for Thm. 4."""

    def __init__(self, bound: float, dim: int, seed: int = 0) -> None:
        self.bound, self.dim = float(bound), int(dim)
        self._rng = np.random.default_rng(seed)

    def __call__(self, k: int, x: Array) -> Array:
        v = self._rng.normal(size=self.dim)
        r = self.bound * self._rng.random() ** (1.0 / self.dim)
        return r * v / max(np.linalg.norm(v), 1e-12)


@dataclass
class Trajectory:
    """Closed-loop record. xs (K+1, n), us (K, m), h (K+1,) [min over h's], status (K,),
    dcbf_margin (K,) = min_j h_j(x_{k+1}, t_{k+1}) - alpha h_j(x_k, t_k), solve_time_s (K,),
    slack (K,), qp_solves (K,) QPs per step, plans: list of (N+1, n) predicted states (kept
    if requested)."""

    xs: Array
    us: Array
    h: Array
    status: list[str]
    dcbf_margin: Array
    solve_time_s: Array
    slack: Array
    times: Array
    plans: list[Array]
    qp_solves: list[int]


def simulate(
    planner: Planner,
    x0: ArrayLike,
    h,
    goal: ArrayLike,
    steps: int,
    t0: float = 0.0,
    disturbance: Disturbance | Sequence[Disturbance] | None = None,
    plant: Callable[[Array, Array], Array] | None = None,
    keep_plans: bool = False,
) -> Trajectory:
    """Run ``steps`` control periods of ``planner`` from x0 (n,) at time t0 [s]."""
    spec = planner.spec
    mdl = spec.model
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InputError(f"steps must be an integer >= 1, got {steps!r}")
    hs = as_list(h, spec.num_h)
    if disturbance is None:
        dist = []
    else:
        dist = list(disturbance) if isinstance(disturbance, (list, tuple)) else [disturbance]
    step_fn = plant if plant is not None else (lambda x, u: mdl.step(x, u))
    xs = np.empty((steps + 1, mdl.n))
    xs[0] = mdl.check_state(x0, "x0")
    us = np.empty((steps, mdl.m))
    times = t0 + mdl.dt * np.arange(steps + 1)
    status, plans, qps = [], [], []
    solve_t, slack = np.empty(steps), np.empty(steps)
    for k in range(steps):
        res = planner.step(xs[k], times[k], h, goal)
        us[k] = res.u
        status.append(res.status)
        solve_t[k], slack[k] = res.solve_time_s, res.slack
        qps.append(res.qp_solves)
        if keep_plans:
            plans.append(res.plan)
        x_next = np.asarray(step_fn(xs[k], res.u), dtype=np.float64)
        for d in dist:
            x_next = x_next + d(k, xs[k])
        xs[k + 1] = x_next
    pos = mdl.position(xs)
    hv = np.stack([query(f, pos, times, gradient=False)[0] for f in hs])  # (nh, K+1)
    margin = (hv[:, 1:] - spec.alpha * hv[:, :-1]).min(axis=0)
    return Trajectory(xs, us, hv.min(axis=0), status, margin, solve_t, slack, times, plans, qps)
