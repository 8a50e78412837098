"""The controllers as the authors ran them on the Go2 (DESIGN.md "Controllers in the authors'
Go2 code", paper Sec. II-C, V, footnote 13), and how every controller reads a moving h.

References are independent of the code under test: the closed-form filter against a
numerical solve of its one-constraint QP (SLSQP), the moving field against the analytic
moving disk it was sampled from, the RTI shift against a numerical integration of the
previous plan's piecewise-constant velocities.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from go2_safety.config import ControllerConfig, load_config
from go2_safety.planning import make_planner
from go2_safety.planning.cbf_closed_form import ClosedFormCBF
from go2_safety.planning.constraints import HalfSpace, MovingDisk
from go2_safety.planning.dcbf_filter import DCBFFilter
from go2_safety.planning.dynamics import SingleIntegrator
from go2_safety.planning.factory import spec_from_config
from go2_safety.planning.mpc_osqp import RTIPlanner, WarmStart
from go2_safety.planning.problem import MPCSpec

ROOT = Path(__file__).resolve().parents[1]
GOAL = np.array([1.75, 2.75])


def _qp_reference(v_nom, grad, b):
    """argmin |u - v_nom|^2 s.t. grad . u >= b, solved numerically (SLSQP)."""
    res = minimize(lambda u: np.sum((u - v_nom) ** 2), v_nom, jac=lambda u: 2 * (u - v_nom),
                   constraints=[{"type": "ineq", "fun": lambda u: grad @ u - b, "jac": lambda u: grad}],
                   method="SLSQP", options={"ftol": 1e-12})
    assert res.success
    return res.x


# ---------------------------------------------------------------- closed-form CBF filter
@pytest.mark.parametrize("issf", [True, False])
def test_closed_form_filter_is_the_one_constraint_qp(issf):
    """Moving disk ahead of the robot (analytic h, grad h, dh/dt): the command is the nominal
    0.5 (goal - p) corrected onto grad h . v + dh/dt + 0.8 h - |grad h|^2/100 >= 0."""
    spec = MPCSpec(model=SingleIntegrator(0.1), horizon=1, alpha=0.9, u_lower=-5, u_upper=5)
    pl = ClosedFormCBF(spec, kp=0.5, gamma=0.8, issf=issf, epsilon=100.0)
    disk = MovingDisk([1.9, 1.4], [0.0, 2.0], 0.4)
    p = np.array([1.6, 2.3])
    res = pl.step(p, 0.0, disk, GOAL)
    h = disk.value(p[None])[0]
    g = disk.gradient(p[None])[0]
    dhdt = disk.time_derivative(p[None])[0]
    assert dhdt < -1.0  # the disk closes in at ~2 m/s
    b = -(dhdt + 0.8 * h - (g @ g / 100.0 if issf else 0.0))
    ref = _qp_reference(0.5 * (GOAL - p), g, b)
    np.testing.assert_allclose(res.u, ref, atol=1e-6)
    assert res.status == "solved" and res.slack < 1e-12
    assert g @ res.u == pytest.approx(b, abs=1e-9)  # active: on the constraint's boundary


def test_closed_form_filter_passes_the_nominal_when_safe_and_reports_saturation():
    spec = MPCSpec(model=SingleIntegrator(0.1), horizon=1, alpha=0.9, u_lower=-1.0, u_upper=1.0)
    pl = ClosedFormCBF(spec, kp=0.5, gamma=0.8)
    p = np.array([1.0, 2.0])
    far = HalfSpace([1.0, 0.0], 10.0)  # h = 10 - x: safe, nominal passes
    np.testing.assert_allclose(pl.step(p, 0.0, far, GOAL).u, 0.5 * (GOAL - p))
    # a wall closing in at 5 m/s: the needed 4.9 m/s escape exceeds |u| <= 1 -> clipped, 'slack'
    closing = MovingDisk([1.0, -1.0], [0.0, 5.0], 0.5)
    res = pl.step(p, 0.0, closing, GOAL)
    assert res.status == "slack" and res.slack > 1.0
    assert np.all(np.abs(res.u) <= 1.0 + 1e-12) and res.u[1] == pytest.approx(1.0)


def test_factory_builds_both_dcbf_op_forms():
    base = ControllerConfig(kind="dcbf-op", horizon=10, dt=0.1)
    assert isinstance(make_planner(base), DCBFFilter)
    cf = make_planner(base.replace(dcbf_op_form="closed-form", kp=0.5, cbf_gain=2.0,
                                   issf=False))
    assert isinstance(cf, ClosedFormCBF) and (cf.kp, cf.gamma, cf.issf) == (0.5, 2.0, False)


# ---------------------------------------------------------------- a moving poisson_h.SafetyField
@pytest.fixture(scope="module")
def moving_field():
    """A poisson_h.SafetyField sampled from a disk rolling at 2 m/s toward the robot's goal
    (11 slices at 0.1 s on a 120 x 120 grid at 0.03 m), its frozen copy, and the disk."""
    poisson_h = pytest.importorskip("poisson_h")
    from go2_safety.config import ArenaConfig

    geo = poisson_h.GridGeometry.from_arena(ArenaConfig())
    disk = MovingDisk([1.70, 1.60], [0.0, 2.0], 0.4, t0=5.0)
    x, y = geo.cell_centers()
    pts = np.stack([x.ravel(), y.ravel()], axis=1)
    t0 = 5.0
    slices = np.stack([disk.value(pts, t0 + 0.1 * k).reshape(x.shape) for k in range(11)])
    moving = poisson_h.SafetyField(slices, geo, t0=t0, dt=0.1)
    frozen = poisson_h.SafetyField(np.repeat(slices[:1], 11, axis=0), geo, t0=t0, dt=0.1)
    return moving, frozen, disk, t0


def test_moving_field_reports_dh_dt_at_its_first_slice(moving_field):
    moving, _, disk, t0 = moving_field
    p = GOAL[None]
    ref = disk.time_derivative(p, t0)[0]  # about -2 m/s: head-on at 2 m/s
    assert ref < -1.9
    assert moving.time_derivative(p, t0)[0] == pytest.approx(ref, rel=0.02)


@pytest.mark.parametrize("form", ["closed-form", "discrete"])
def test_dcbf_op_reads_dh_dt_at_t0(moving_field, form):
    """At rest on its goal, DCBF-OP must move at t0 because the ball approaches, and by the amount
    the analytic dh/dt asks for; on the frozen field (same h at t0, no motion) it stays still."""
    moving, frozen, disk, t0 = moving_field
    cfg = ControllerConfig(kind="dcbf-op", horizon=10, dt=0.1, alpha=math.exp(-0.08), kp=0.5,
                           dcbf_op_form=form, cbf_gain=0.8, issf=True, v_max=3.0)
    p = GOAL.copy()
    h, g, dhdt = disk.value(p[None], t0)[0], disk.gradient(p[None], t0)[0], disk.time_derivative(p[None], t0)[0]
    if form == "closed-form":
        b = -(dhdt + 0.8 * h - g @ g / 100.0)       # grad h . u >= b
    else:
        b = ((cfg.alpha - 1.0) * h - cfg.dt * dhdt) / cfg.dt  # h + dt (grad h . u + dh/dt) >= alpha h
    ref = _qp_reference(np.zeros(2), g, b)
    assert np.linalg.norm(ref) > 1.0
    u_moving = make_planner(cfg).step(p, t0, moving, GOAL).u
    np.testing.assert_allclose(u_moving, ref, rtol=0.03, atol=0.03)
    u_frozen = make_planner(cfg).step(p, t0, frozen, GOAL).u
    assert np.linalg.norm(u_frozen) < 1e-6


@pytest.mark.parametrize("kind", ["mpc-dcbf", "mpc"])
def test_mpcs_plan_around_the_motion_from_t0(moving_field, kind):
    """The MPCs read h along the horizon (t0 + i dt): on the moving field they plan a dodge that
    keeps their constraint on the true moving disk; on the frozen field they stay put."""
    moving, frozen, disk, t0 = moving_field
    cfg = ControllerConfig(kind=kind, horizon=10, dt=0.1, alpha=math.exp(-0.08), sqp_iters=5,
                           q_terminal=200.0, v_max=1.5)
    res = make_planner(cfg).step(GOAL, t0, moving, GOAL)
    assert res.status == "solved"
    alpha = 0.0 if kind == "mpc" else cfg.alpha
    times = t0 + cfg.dt * np.arange(cfg.horizon + 1)
    h_true = disk.value(res.plan, times)
    assert np.all(h_true[1:] >= alpha * h_true[:-1] - 0.02), h_true  # the DCBF / state constraint
    assert np.abs(res.plan - GOAL).max() > 0.3  # it plans to get out of the way
    still = make_planner(cfg).step(GOAL, t0, frozen, GOAL)
    assert np.abs(still.plan - GOAL).max() < 0.01 and np.linalg.norm(still.u) < 0.01  # OSQP eps 1e-4
    if kind == "mpc-dcbf":  # alpha > 0 tightens h_1 >= alpha h_0: it must move at once
        assert np.linalg.norm(res.u) > 0.3


# ---------------------------------------------------------------- RTI shift by the elapsed time
def _plan_position(xs, us, dt, s):
    """Position at time s [s] along a single-integrator plan: x0 plus the integral of its
    piecewise-constant inputs (the last one held past the end), interval by interval."""
    start = np.arange(len(us)) * dt
    end = start + dt
    end[-1] = np.inf  # the last input is held
    overlap = np.clip(np.minimum(end, s) - start, 0.0, None)
    return xs[0] + overlap @ us


def test_rti_shifts_the_plan_by_the_elapsed_time():
    """Planner dt 0.1 s run every camera frame (1/60 s): the next linearisation point is the
    previous plan 1/60 s later (not one whole step), and the robot that followed u_0 for 1/60 s
    is exactly on it."""
    dt, N, frame = 0.1, 10, 1.0 / 60.0
    spec = MPCSpec(model=SingleIntegrator(dt), horizon=N, alpha=0.9, u_lower=-1.5, u_upper=1.5, q_terminal=200.0)
    pl = RTIPlanner(spec, eps_abs=1e-8, eps_rel=1e-8, max_iter=20000)
    goal = np.array([1.0, 0.5])
    res = pl.step(np.zeros(2), 3.0, MovingDisk([0.6, -0.6], [0.0, 1.0], 0.3, t0=3.0), goal)
    xs, us = res.plan, res.inputs
    assert np.abs(np.diff(us, axis=0)).max() > 0.05  # a plan whose velocity changes along the horizon
    robot = xs[0] + frame * us[0]
    xbar, ubar = pl._initial_guess(3.0 + frame, robot, spec.goal_state(goal))
    ref = np.array([_plan_position(xs, us, dt, frame + i * dt) for i in range(N + 1)])
    np.testing.assert_allclose(xbar, ref, atol=1e-6)
    np.testing.assert_allclose(xbar[0], robot, atol=1e-12)
    np.testing.assert_allclose(np.diff(xbar, axis=0) / dt, ubar, atol=1e-9)  # inputs = mean velocity per step
    assert np.abs(xbar[1] - xs[2]).max() > 1e-3  # not the whole-step shift


def test_rti_starts_cold_after_a_gap_longer_than_the_horizon():
    spec = MPCSpec(model=SingleIntegrator(0.1), horizon=5, alpha=0.9, u_lower=-1.5, u_upper=1.5)
    pl = RTIPlanner(spec)
    h = HalfSpace([1.0, 0.0], 5.0)
    pl.step(np.zeros(2), 0.0, h, np.array([1.0, 0.0]))
    xbar, ubar = pl._initial_guess(0.6, np.array([0.2, 0.0]), spec.goal_state([1.0, 0.0]))
    np.testing.assert_allclose(xbar, np.tile([0.2, 0.0], (6, 1)))
    assert not ubar.any()


# ---------------------------------------------------------------- the authors' blended warm start
def test_blended_warm_start_is_half_plan_half_line_plus_a_bounded_seeded_offset():
    spec = MPCSpec(model=SingleIntegrator(0.1), horizon=10, alpha=0.92, u_lower=-1.5, u_upper=1.5)
    h = MovingDisk([1.9, 1.5], [0.0, 2.0], 0.4)
    x = np.array([1.7, 2.7])
    xg = spec.goal_state(GOAL)
    line = x + np.linspace(0, 1, 11)[:, None] * (GOAL - x)
    exact = RTIPlanner(spec, warm_start=WarmStart(0.5, 0.0))
    prev = exact.step(x, 0.0, h, GOAL)
    shifted = RTIPlanner(spec)
    own = shifted.step(x, 0.0, h, GOAL)
    plain, _ = shifted._initial_guess(0.0, x, xg)  # tau = 0: the plan itself
    np.testing.assert_allclose(plain, own.plan, atol=1e-12)
    xbar, ubar = exact._initial_guess(0.0, x, xg)
    np.testing.assert_allclose(xbar, 0.5 * prev.plan + 0.5 * line, atol=1e-12)
    np.testing.assert_allclose(ubar, np.diff(xbar, axis=0) / 0.1)

    def run(seed):
        pl = RTIPlanner(spec, warm_start=WarmStart(0.5, 0.05, seed))
        return np.array([pl.step(x, k / 60.0, h, GOAL).plan for k in range(5)])

    np.testing.assert_array_equal(run(3), run(3))  # seeded: reproducible
    assert np.abs(run(3) - run(4)).max() > 0.0


def test_random_offset_is_uniform_up_to_the_bound():
    spec = MPCSpec(model=SingleIntegrator(0.1), horizon=10, alpha=0.92, u_lower=-1.5, u_upper=1.5)
    xg = spec.goal_state(GOAL)
    offs = []
    for seed in range(20):
        pl = RTIPlanner(spec, warm_start=WarmStart(1.0, 0.05, seed))
        xbar, _ = pl._initial_guess(0.0, GOAL, xg)  # cold at the goal: guess = goal + offset
        offs.append(xbar[1:] - GOAL)
    offs = np.concatenate(offs)
    assert np.abs(offs).max() <= 0.05 and np.abs(offs).max() > 0.045
    assert abs(offs.mean()) < 0.005 and offs.std() == pytest.approx(0.05 / math.sqrt(3), rel=0.1)
    assert np.abs(offs[:10] - offs[10:20]).max() > 0.0  # the seeds differ


# ---------------------------------------------------------------- the paper preset
def test_paper_preset_holds_the_authors_values():
    cfg = load_config(ROOT / "configs" / "paper.yaml")
    assert cfg.arena.shape == (120, 120) and cfg.arena.resolution == 0.0294
    assert cfg.arena.goal == (1.75, 2.75)
    fp = cfg.footprint
    assert (fp.length, fp.width, fp.margin, fp.exponent, fp.yaw_conservative) == (0.80, 0.40, 1.2, 4.0, False)
    assert cfg.poisson.forcing == "guidance" and (cfg.poisson.slices, cfg.poisson.slice_dt) == (11, 0.1)
    c = cfg.controller
    assert (c.horizon, c.dt, c.sqp_iters, c.backend) == (10, 0.1, 5, "osqp")
    assert c.alpha == pytest.approx(math.exp(-0.8 * 0.1), abs=1e-4)
    assert c.q_terminal == pytest.approx(20 * c.q_pos)
    assert (c.q_pos, c.r_vel) == (1.0, 1.0)  # PoissonTRO inc/mpc_cbf.h: Px = Pu = I, terminal 20 Px
    assert c.replan == "tick"  # PoissonTRO src/main.cpp: the MPC re-solves on a timer between frames
    assert (c.warm_start, c.warm_start_blend, c.warm_start_noise) == ("blend", 0.5, 0.05)
    assert (c.dcbf_op_form, c.kp, c.cbf_gain, c.issf, c.issf_epsilon) == ("closed-form", 0.5, 0.8, True, 100.0)
    spec = spec_from_config(c.replace(kind="mpc"))
    assert spec.alpha == 0.0 and spec.horizon == 10
    assert isinstance(make_planner(c.replace(kind="dcbf-op")), ClosedFormCBF)
    assert make_planner(c).warm_start == WarmStart(0.5, 0.05, 0)
