"""``go2-safety bench mpc``: SQP-RTI (OSQP) vs IPOPT on the Go2 velocity ROM.

Scene: the default 3.6 m arena on a 120 x 120 grid at 0.03 m, walls (occupied cells) around
the safe region,
one disk obstacle (radius ``OBSTACLE_RADIUS``, already buffered by the robot footprint)
rolling at 3 m/s along a horizontal line 0.1 m below the goal (so its disk covers the goal
as it passes; exactly through the goal the scene is mirror-symmetric and a local method
cannot pick a side), entering from the left edge and leaving at the right, once every
2.5 s (4 passes in 10 s). The Poisson h is solved by ``poisson_h``
for every 0.05 s slice of the run (plus the horizon) and queried as a ``SafetyField``.
Robot: 2-D single integrator, N = 20, dt = 0.05 s, |v| <= 1.5 m/s per axis, alpha = 0.8,
starting at the goal; 200 closed-loop steps per backend.

Keys: rti_median_ms, rti_p99_ms (every step, the cold first step included), ipopt_median_ms,
speedup (IPOPT median / RTI median), cost_rel_diff (closed-loop cost), min_h (over both
runs), plus context (single-run p99, first-step time, statuses, the 2-iteration SQP run,
field build time).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from go2_safety.config import ArenaConfig, ControllerConfig, PoissonConfig
from go2_safety.planning.factory import make_planner, spec_from_config
from go2_safety.planning.mpc_ipopt import IpoptPlanner
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import stage_costs
from go2_safety.planning.simulate import simulate
from poisson_h import GridGeometry, SafetyField, SafetyFieldBuilder

OBSTACLE_RADIUS = 0.45  # ball (~0.12 m) + Go2 footprint buffer, yaw-conservative [m]
OBSTACLE_SPEED = 3.0  # [m/s]
PATH_OFFSET = -0.10  # obstacle path y - goal y [m]
FIRST_PASS = 0.5  # first entry of the obstacle [s]
PASS_PERIOD = 2.5  # time between passes [s]


def obstacle_centers(times: np.ndarray, arena: ArenaConfig) -> np.ndarray:
    """Centre (K, 2) [m] of the obstacle at ``times`` (K,) [s] (NaN while it is off the grid).

    A pass every ``PASS_PERIOD`` s from ``FIRST_PASS`` s on: the obstacle enters across the
    left edge of the grid and leaves across the right edge at ``OBSTACLE_SPEED``.
    """
    t = np.asarray(times, dtype=np.float64) - FIRST_PASS
    x0 = arena.origin[0] - OBSTACLE_RADIUS
    length = arena.size[0] + 2.0 * OBSTACLE_RADIUS
    s = np.mod(t, PASS_PERIOD) * OBSTACLE_SPEED
    x = np.where((t >= 0) & (s <= length), x0 + s, np.nan)
    return np.c_[x, np.full_like(x, arena.goal[1] + PATH_OFFSET)]


def occupancy_stack(times: np.ndarray, arena: ArenaConfig) -> np.ndarray:
    """Buffered occupancy (K, rows, cols) (True = occupied): the walls around the safe region
    and the obstacle at ``times``."""
    rows, cols = arena.shape
    res = arena.resolution
    xc = arena.origin[0] + (np.arange(cols) + 0.5) * res
    yc = arena.origin[1] + (rows - 1 - np.arange(rows) + 0.5) * res  # row 0 = top (largest y)
    X, Y = np.meshgrid(xc, yc)
    xmin, ymin, xmax, ymax = arena.safe_region
    walls = (X < xmin) | (X > xmax) | (Y < ymin) | (Y > ymax)
    c = np.nan_to_num(obstacle_centers(times, arena), nan=1e6)
    ball = (X[None] - c[:, 0, None, None]) ** 2 + (Y[None] - c[:, 1, None, None]) ** 2 <= OBSTACLE_RADIUS**2
    return ball | walls[None]


def poisson_field(times: np.ndarray, arena: ArenaConfig, forcing: str = "average_flux"):
    """(h, label): the poisson_h SafetyField with one slice per time in ``times`` (uniform
    spacing). Identical occupancy slices (no obstacle on the grid, repeated passes) are
    solved once.

    ``forcing``: average flux by default, as this scene was built for; under the guidance-field default of ``poisson`` the 3 m/s obstacle
    makes IPOPT report a failed solve at 0.55 s on this scene (RTI solves it).
    """
    dt = float(times[1] - times[0])
    occ = occupancy_stack(times, arena)
    keys = [o.tobytes() for o in occ]
    unique = list(dict.fromkeys(keys))
    first = {k: keys.index(k) for k in unique}
    index = np.array([unique.index(k) for k in keys])
    stack = occ[[first[k] for k in unique]]

    geometry = GridGeometry.from_arena(arena)
    solved = SafetyFieldBuilder(geometry, None, PoissonConfig(slice_dt=dt, forcing=forcing)).step_buffered(stack, float(times[0]))
    return SafetyField(solved.slices[index], geometry, float(times[0]), dt), "poisson_h SafetyField"


def _stats_ms(seconds) -> dict[str, float]:
    """p50 / p99 / max of per-step times [s] -> [ms] (one run, every step counted)."""
    a = np.asarray(seconds, dtype=float) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def bench_mpc(steps: int = 200) -> dict:
    """Run the scene once each with the configured RTI planner (one QP per step, a second one
    when the plan moved > ``rti_extra_iter_tol``), with pure RTI, with two SQP iterations per
    step, and with IPOPT. Every figure is single-run statistics over all steps, taken the same
    way for every planner (no minimum over repeats, first step included). ``go2-safety bench mpc
    --recording`` adds the configured planner in the perception -> Poisson (11 slices) -> planner
    chain of a recording (key ``perceived``, :func:`go2_safety.experiment.bench.planner_on_recording`)."""
    arena = ArenaConfig()
    cfg = ControllerConfig(horizon=20, dt=0.05, v_max=1.5, alpha=0.8)
    spec = spec_from_config(cfg)
    times = cfg.dt * np.arange(steps + cfg.horizon + 2)
    t0 = time.perf_counter()
    h, label = poisson_field(times, arena)
    build_s = time.perf_counter() - t0
    goal = np.asarray(arena.goal)
    x0 = goal.copy()

    def run(planner):
        tr = simulate(planner, x0, h, goal, steps)
        return tr, float(stage_costs(spec, tr.xs, tr.us, goal).sum())

    tr_r, c_r = run(make_planner(cfg))
    tr_p, c_p = run(RTIPlanner(spec))  # pure RTI: one QP every step
    tr_2, c_2 = run(RTIPlanner(dataclasses.replace(spec, sqp_iters=2)))
    tr_i, c_i = run(IpoptPlanner(spec))
    rt, it = np.asarray(tr_r.solve_time_s), np.asarray(tr_i.solve_time_s)

    def statuses(tr):
        return {s: tr.status.count(s) for s in sorted(set(tr.status))}

    out = {
        "rti_median_ms": float(np.median(rt) * 1e3),
        "rti_p99_ms": float(np.percentile(rt, 99) * 1e3),
        "ipopt_median_ms": float(np.median(it) * 1e3),
        "ipopt_p99_ms": float(np.percentile(it, 99) * 1e3),
        "speedup": float(np.median(it) / np.median(rt)),
        "cost_rel_diff": abs(c_r - c_i) / c_i,
        "min_h": float(min(tr_r.h.min(), tr_i.h.min())),
        "timing": "per-step wall time incl. h queries; one run per planner, every step, the same way for RTI and IPOPT",
        "rti_first_step_ms": float(rt[0] * 1e3),
        "rti_p99_ms_after_first": float(np.percentile(rt[1:], 99) * 1e3),
        "rti_max_ms": float(rt.max() * 1e3),
        "ipopt_max_ms": float(it.max() * 1e3),
        "rti_cost": c_r,
        "rti_min_h": float(tr_r.h.min()),
        "rti_statuses": statuses(tr_r),
        "rti_extra_qp_tol_m": cfg.rti_extra_iter_tol,
        "rti_extra_qp_fraction": float(np.mean([q > 1 for q in tr_r.qp_solves[1:]])),
        "rti_pure_median_ms": float(np.median(tr_p.solve_time_s) * 1e3),
        "rti_pure_p99_ms": float(np.percentile(tr_p.solve_time_s, 99) * 1e3),
        "rti_pure_cost_rel_diff": abs(c_p - c_i) / c_i,
        "sqp2_median_ms": float(np.median(tr_2.solve_time_s) * 1e3),
        "sqp2_cost_rel_diff": abs(c_2 - c_i) / c_i,
        "sqp2_statuses": statuses(tr_2),
        "ipopt_cost": c_i,
        "ipopt_min_h": float(tr_i.h.min()),
        "ipopt_statuses": statuses(tr_i),
        "steps": steps,
        "horizon": cfg.horizon,
        "field": f"{label} {arena.shape[0]}x{arena.shape[1]}, {len(times)} slices at {cfg.dt} s",
        "field_build_s": build_s,
    }
    return out
