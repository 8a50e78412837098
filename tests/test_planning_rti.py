"""SQP-RTI on OSQP: the QP is the FTOCP (checked against an independent least-squares
solve), the DCBF holds on every closed-loop step, the baselines and models behave."""

from __future__ import annotations

import numpy as np
import pytest

from go2_safety.planning.constraints import HalfSpace, MovingDisk
from go2_safety.planning.dcbf_filter import DCBFFilter
from go2_safety.planning.dynamics import DoubleIntegrator, SingleIntegrator, Unicycle
from go2_safety.planning.mpc_ipopt import IpoptPlanner
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import MPCSpec, stage_costs
from go2_safety.planning.simulate import Constant, Impulse, RandomBounded, simulate

SI = SingleIntegrator(0.05)


def test_unconstrained_step_is_the_least_squares_lq_solution():
    """Far from any obstacle and inside the box, the QP is unconstrained LQ. Reference:
    stack the cost as ||M U - b||^2 by hand (p_i = x + dt sum_{j<i} u_j) and solve with lstsq."""
    N, dt, q, qN, r, rr = 8, 0.05, 3.0, 20.0, 0.5, 2.0
    spec = MPCSpec(model=SI, horizon=N, alpha=0.8, u_lower=-50, u_upper=50, q_pos=q, r=r, q_terminal=qN, r_rate=rr)
    x, goal, u_prev = np.array([0.3, -0.2]), np.array([0.5, 0.1]), np.array([0.2, -0.1])
    pl = RTIPlanner(spec, eps_abs=1e-9, eps_rel=1e-9, max_iter=20000)
    pl._u_prev = u_prev.copy()  # the previously applied input enters the rate term
    res = pl.step(x, 0.0, HalfSpace([1.0, 0.0], 100.0), goal)
    rows, rhs = [], []
    L = np.tril(np.ones((N + 1, N)), -1) * dt  # p_i - x = L[i] @ U (per axis)
    for i in range(1, N + 1):
        w = np.sqrt(qN if i == N else q)
        rows.append(w * L[i])
        rhs.append(w * (goal - x))
    for i in range(N):
        e = np.zeros(N)
        e[i] = np.sqrt(r)
        rows.append(e)
        rhs.append(np.zeros(2))
        d = np.zeros(N)
        d[i] = np.sqrt(rr)
        if i > 0:
            d[i - 1] = -np.sqrt(rr)
        rows.append(d)
        rhs.append(np.sqrt(rr) * u_prev if i == 0 else np.zeros(2))
    U = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    np.testing.assert_allclose(res.inputs, U, atol=1e-5)
    np.testing.assert_allclose(res.plan[1:], x + L[1:] @ U, atol=1e-5)
    assert res.status == "solved" and res.slack <= 1e-6


def _disk_scene():
    """A disk of radius 0.4 m crossing the goal's neighbourhood at 3 m/s (0.15 m off-centre)."""
    return MovingDisk([4.5, 2.15], [-3.0, 0.0], 0.4), np.array([1.75, 2.0])


def test_moving_disk_dcbf_holds_every_step_and_matches_ipopt():
    spec = MPCSpec(model=SI, horizon=20, alpha=0.8, u_lower=-1.5, u_upper=1.5, slack_penalty=1e3)
    h, goal = _disk_scene()
    costs = {}
    for name, pl in (("rti", RTIPlanner(spec)), ("ipopt", IpoptPlanner(spec))):
        tr = simulate(pl, goal, h, goal, 60)
        assert tr.h.min() >= 0.0
        costs[name] = stage_costs(spec, tr.xs, tr.us, goal).sum()
        # the cold first steps need slack (RTI starts from rest); afterwards the DCBF holds
        # up to the linearisation error of ||p - c(t)|| over one step (< 1e-3 m)
        k0 = next(k for k, s in enumerate(tr.status) if s == "solved")
        assert np.all(tr.dcbf_margin[k0:] >= -1e-3), (name, tr.dcbf_margin[k0:].min())
    print(f"moving disk: cost RTI {costs['rti']:.4f} IPOPT {costs['ipopt']:.4f}")
    assert abs(costs["rti"] - costs["ipopt"]) <= 0.01 * costs["ipopt"]


def test_state_constrained_mpc_and_terminal_set():
    """alpha = 0 lets h drop to ~0 in one approach; alpha = 0.8 keeps h_{k+1} >= 0.8 h_k; the
    terminal set h(xi_N) >= 0.3 holds in the plan."""
    h = HalfSpace([1.0, 0.0], 1.0)  # wall at x = 1, goal beyond it
    goal = np.array([2.0, 0.0])
    x0 = np.zeros(2)
    out = {}
    for alpha in (0.0, 0.8):
        spec = MPCSpec(model=SI, horizon=10, alpha=alpha, u_lower=-1.5, u_upper=1.5)
        tr = simulate(RTIPlanner(spec, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000), x0, h, goal, 40)
        assert tr.h.min() >= -1e-4
        assert np.all(tr.dcbf_margin >= -1e-4)
        out[alpha] = tr
    k = 14  # after 0.7 s at 1.5 m/s the alpha = 0 run is at the wall (1.05 m), alpha = 0.8 is not
    assert out[0.0].h[k] < 0.01
    assert out[0.8].h[k] >= 0.8**k * 1.0 - 1e-4  # geometric decay bound h_k >= alpha^k h_0
    spec = MPCSpec(model=SI, horizon=10, alpha=0.0, u_lower=-1.5, u_upper=1.5, terminal_margin=0.3)
    res = RTIPlanner(spec, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000).step(np.array([0.5, 0.0]), 0.0, h, goal)
    assert res.status == "solved"
    assert h.value(res.plan[-1:, :])[0] >= 0.3 - 1e-4


def test_unicycle_goes_around_an_obstacle_with_the_nonlinear_rti():
    mdl = Unicycle(0.05)
    spec = MPCSpec(
        model=mdl, horizon=20, alpha=0.8, u_lower=[-1.0, -2.0], u_upper=[1.0, 2.0], q_pos=5.0, r=0.1,
        q_terminal=50.0, slack_penalty=1e3,
    )
    h = MovingDisk([1.0, 0.05], [0.0, 0.0], 0.3)
    tr = simulate(RTIPlanner(spec), np.array([0.0, 0.0, 0.0]), h, np.array([2.0, 0.0]), 160)
    assert tr.h.min() >= 0.0
    assert np.linalg.norm(tr.xs[-1, :2] - [2.0, 0.0]) < 0.05
    assert all(s != "failed" for s in tr.status)


def test_double_integrator_in_3d_stops_before_a_plane():
    mdl = DoubleIntegrator(0.05, dim=3)
    spec = MPCSpec(model=mdl, horizon=20, alpha=0.8, u_lower=-3.0, u_upper=3.0, q_other=0.5, r=0.1)
    h = HalfSpace([0.0, 0.0, 1.0], 1.0)  # z <= 1
    pl = RTIPlanner(spec, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000)  # checked to 1e-4: solve tighter
    tr = simulate(pl, np.zeros(6), h, np.array([0.5, -0.5, 2.0]), 120)
    assert tr.h.min() >= -1e-4 and np.all(tr.dcbf_margin >= -1e-4)
    np.testing.assert_allclose(tr.xs[-1, :2], [0.5, -0.5], atol=0.02)
    assert tr.xs[-1, 2] > 0.9


def test_disturbance_hooks():
    c = Constant((0.1, 0.0))
    i = Impulse((1.0, 2.0), at=3)
    rnd = RandomBounded(0.2, dim=2, seed=4)
    x = np.zeros(2)
    np.testing.assert_allclose(c(7, x), [0.1, 0.0])
    assert np.all(i(2, x) == 0) and np.all(i(3, x) == [1.0, 2.0])
    draws = np.array([rnd(k, x) for k in range(500)])
    assert np.linalg.norm(draws, axis=1).max() <= 0.2 + 1e-12
    assert np.abs(draws.mean(axis=0)).max() < 0.02  # zero-mean ball (std of the mean ~ 0.005)
    # the hook is added after the step: at the goal the P-filter commands 0, so x_1 = d_0;
    # then u_1 = -kp x_1 = -0.1 and x_2 = x_1 + dt u_1 + d_1 = 0.1 - 0.005 + 0.1
    spec = MPCSpec(model=SI, horizon=1, alpha=0.5, u_lower=-1.0, u_upper=1.0)
    tr = simulate(DCBFFilter(spec), np.zeros(2), HalfSpace([1.0, 0.0], 100.0), np.zeros(2), 2, disturbance=c)
    np.testing.assert_allclose(tr.xs[1], [0.1, 0.0], atol=1e-9)
    np.testing.assert_allclose(tr.xs[2], [0.195, 0.0], atol=1e-7)
