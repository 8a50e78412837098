"""RTI vs IPOPT on the single-integrator scene with a gridded Poisson h from poisson_h
(the ``bench mpc`` scene: 120 x 120 grid, one obstacle passing the goal at 3 m/s)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from go2_safety.config import ArenaConfig, ControllerConfig
from go2_safety.planning.bench import obstacle_centers, poisson_field
from go2_safety.planning.factory import spec_from_config
from go2_safety.planning.mpc_ipopt import IpoptPlanner
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import stage_costs
from go2_safety.planning.simulate import simulate

STEPS = 45  # the first pass: the obstacle enters at 0.5 s and covers the goal at ~1.2 s


@pytest.fixture(scope="module")
def scene():
    pytest.importorskip("poisson_h")
    arena = ArenaConfig()
    cfg = ControllerConfig(horizon=20, dt=0.05, v_max=1.5, alpha=0.8)
    times = cfg.dt * np.arange(STEPS + cfg.horizon + 2)
    h, label = poisson_field(times, arena)
    assert label == "poisson_h SafetyField"
    return arena, spec_from_config(cfg), h


def test_scene_obstacle_passes_through_the_goal(scene):
    arena, _, h = scene
    goal = np.asarray(arena.goal)
    c = obstacle_centers(np.arange(0.0, 2.0, 0.01), arena)
    on = ~np.isnan(c[:, 0])
    np.testing.assert_allclose(c[on, 1], goal[1] - 0.10)  # path 0.1 m below the goal, radius 0.45 m
    assert c[on, 0].min() < goal[0] < c[on, 0].max()
    np.testing.assert_allclose(np.diff(c[on, 0])[:50], 0.03, atol=1e-12)  # 3 m/s over 0.01 s
    t_cover = 0.5 + (goal[0] - arena.origin[0] + 0.45) / 3.0
    assert h.value(goal[None], t_cover)[0] < 0 < h.value(goal[None], 0.0)[0]


def test_rti_matches_ipopt_on_the_poisson_grid_h(scene):
    """Pure RTI (one QP per step) ends within 2 % of IPOPT's closed-loop cost (it lags the
    bilinear h's kinks by a step while dodging); RTI with the extra QP when the plan moved
    > 5 cm (the configured default) and two SQP iterations per step end within 1 %."""
    arena, spec, h = scene
    goal = np.asarray(arena.goal)
    runs = {}
    two = dataclasses.replace(spec, sqp_iters=2)
    planners = (
        ("rti", RTIPlanner(spec)), ("rti+", RTIPlanner(spec, extra_iter_tol=0.05)), ("sqp2", RTIPlanner(two)),
        ("ipopt", IpoptPlanner(spec)),
    )
    for name, pl in planners:
        tr = simulate(pl, goal.copy(), h, goal, STEPS)
        runs[name] = (tr, stage_costs(spec, tr.xs, tr.us, goal).sum())
        assert all(s != "failed" for s in tr.status), (name, tr.status)
        assert tr.h.min() >= 0.0, name  # the robot dodged: same safety outcome
        assert np.linalg.norm(tr.xs[:, :2] - goal, axis=1).max() > 0.3  # it really moved away
        # DCBF on every step of the nominal model once the cold start is over, up to the
        # linearisation error of the bilinear h over one step (RTI) / IPOPT's tolerance
        solved = [k for k, s in enumerate(tr.status) if s == "solved"]
        assert np.all(tr.dcbf_margin[solved] >= -2e-3), (name, tr.dcbf_margin[solved].min())
    c_i = runs["ipopt"][1]
    rel = {name: abs(c - c_i) / c_i for name, (_, c) in runs.items()}
    print("grid h: closed-loop cost rel. to IPOPT " + ", ".join(f"{k} {v:.2e}" for k, v in rel.items()))
    assert rel["rti"] <= 0.02
    assert rel["rti+"] <= 0.01
    assert rel["sqp2"] <= 0.01
