"""The two QP layouts of the SQP-RTI planner pose the same QP, and the DCBF rows hold.

References: the full layout (states, inputs and dynamics rows, as the paper writes the
FTOCP) solved to 1e-10; an independent evaluation of h along the executed trajectory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from go2_safety.config import ArenaConfig, ControllerConfig
from go2_safety.errors import InputError
from go2_safety.planning.constraints import HalfSpace, MovingDisk, query
from go2_safety.planning.dynamics import DoubleIntegrator, SingleIntegrator, Unicycle
from go2_safety.planning.factory import spec_from_config
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import MPCSpec
from go2_safety.planning.qp_layout import FullLayout, PositionLayout
from go2_safety.planning.simulate import simulate

SI = SingleIntegrator(0.05)
TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, cold_iters=1)


@pytest.mark.parametrize(
    "extra",
    [dict(), dict(r_rate=2.0), dict(alpha=0.0, terminal_margin=0.2), dict(num_h=2), dict(q_other=0.5, r=0.3)],
    ids=["plain", "rate", "terminal", "two-h", "weights"],
)
def test_position_layout_solves_the_same_qp_as_the_full_layout(extra):
    """One step from a state where the DCBF row binds (and needs slack): same plan and slack."""
    kw = dict(alpha=0.8, slack_penalty=1e3)
    kw.update(extra)
    spec = MPCSpec(model=SI, horizon=20, u_lower=[-1.5, -1.0], u_upper=[1.5, 1.2], **kw)
    disk = MovingDisk([2.3, 2.15], [-3.0, 0.0], 0.4)
    h = [disk, HalfSpace([0.0, 1.0], 2.6)] if spec.num_h == 2 else disk
    res = {}
    for layout in ("full", "position"):
        pl = RTIPlanner(spec, layout=layout, **TIGHT)
        pl._u_prev = np.array([0.3, -0.2])  # the rate term's previous input
        res[layout] = pl.step(np.array([1.7, 1.9]), 0.0, h, np.array([1.75, 2.0]))
    assert isinstance(RTIPlanner(spec).layout, PositionLayout)  # 'auto' picks it for the single integrator
    np.testing.assert_allclose(res["position"].plan, res["full"].plan, atol=1e-7)
    np.testing.assert_allclose(res["position"].inputs, res["full"].inputs, atol=1e-6)
    assert res["position"].status == res["full"].status
    assert abs(res["position"].slack - res["full"].slack) <= 1e-7


def test_layout_choice_and_its_error():
    di = MPCSpec(model=DoubleIntegrator(0.05, dim=2), horizon=5, alpha=0.8, u_lower=-1, u_upper=1)
    uni = MPCSpec(model=Unicycle(0.05), horizon=5, alpha=0.8, u_lower=-1, u_upper=1)
    assert isinstance(RTIPlanner(di).layout, FullLayout) and isinstance(RTIPlanner(uni).layout, FullLayout)
    with pytest.raises(InputError, match="layout 'position' needs a linear model"):
        RTIPlanner(di, layout="position")
    with pytest.raises(InputError, match="layout must be"):
        RTIPlanner(di, layout="dense")


@pytest.fixture(scope="module")
def grid_scene():
    pytest.importorskip("poisson_h")
    from go2_safety.planning.bench import poisson_field

    arena = ArenaConfig()
    cfg = ControllerConfig(horizon=20, dt=0.05, v_max=1.5, alpha=0.8)
    steps = 45  # the obstacle's first pass over the goal
    h, _ = poisson_field(cfg.dt * np.arange(steps + cfg.horizon + 2), arena)
    return spec_from_config(cfg), h, np.asarray(arena.goal), steps


@pytest.mark.parametrize("layout", ["position", "full"])
def test_dcbf_holds_on_every_solved_step_on_the_poisson_field(grid_scene, layout):
    """Closed loop on the gridded Poisson h (the ``bench mpc`` scene) with the experiment's RTI
    (one QP, a second where the plan moved > 5 cm): on every step whose QP needed no slack,
    h(x_{k+1}, t_{k+1}) >= alpha h(x_k, t_k) - 1e-4 m (OSQP's eps_abs) on the executed
    trajectory, h evaluated here by the field's own ``value``. With the paper's 5 SQP
    iterations each returned plan meets the nonlinear DCBF to 1e-3 m along the horizon."""
    spec, h, goal, steps = grid_scene
    tr = simulate(RTIPlanner(spec, layout=layout, extra_iter_tol=0.05), goal.copy(), h, goal, steps)
    hv = h.value(tr.xs, tr.times)
    solved = np.array([s == "solved" for s in tr.status])
    assert solved.sum() >= steps - 3 and "failed" not in tr.status
    margin = hv[1:] - spec.alpha * hv[:-1]
    assert margin[solved].min() >= -1e-4, margin[solved].min()
    assert np.linalg.norm(tr.xs - goal, axis=1).max() > 0.3 and hv.min() >= 0.0  # it dodged, safely

    sqp5 = RTIPlanner(dataclasses.replace(spec, sqp_iters=5), layout=layout)
    tr5 = simulate(sqp5, goal.copy(), h, goal, steps, keep_plans=True)
    worst = np.inf
    for k, (plan, status) in enumerate(zip(tr5.plans, tr5.status)):
        if status == "solved":
            hp, _ = query(h, plan, tr5.times[k] + spec.model.dt * np.arange(spec.horizon + 1), gradient=False)
            worst = min(worst, float((hp[1:] - spec.alpha * hp[:-1]).min()))
    assert worst >= -1e-3, worst
