"""CLI of the quadrotor system (paper Sec. VIII).

- ``go2-safety paper fig6 --out DIR [--json]``: one paired trial of the three controllers (Fig. 6).
- ``go2-safety experiment quadrotor --controller all --trials N --seed S [--json] --out DIR``:
  Monte Carlo with ``summary.json`` and ``fig6.png`` (the first trial) in DIR.
- ``go2-safety bench quadrotor [--json]``: the SUP-MARIO step time (N = 20, 3-D).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time

import numpy as np

from go2_safety.cli_args import count, prepare_out_dir, real, save_figure, seed
from go2_safety.quadrotor import planner as qp
from go2_safety.quadrotor.experiment import fig6_data, plot_fig6, run_monte_carlo, summarize
from go2_safety.quadrotor.planner import KINDS, QuadPlannerSpec
from go2_safety.quadrotor.sim import QuadScene, draw_scene, run_trial

log = logging.getLogger(__name__)


def _fig6(args: argparse.Namespace) -> int:
    out = prepare_out_dir(args.out)
    scene = QuadScene(speed=args.speed, heading=math.radians(args.heading), seed=args.seed)
    data, trials = fig6_data(scene)
    save_figure(out, "fig6", data, lambda png: plot_fig6(trials, png))
    if args.json:
        print(json.dumps(data))
    else:
        for c, d in data["controllers"].items():
            print(f"{c:10s} safe={d['safe']!s:5s} min distance {d['min_distance_m']:+.3f} m, "
                  f"max goal deviation {d['max_goal_deviation_m']:.3f} m")
        print(f"wrote {out / 'fig6.png'}")
    return 0


def _experiment(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    out = prepare_out_dir(args.out)
    controllers = KINDS if args.controller == "all" else (args.controller,)
    bar = tqdm(total=args.trials * len(controllers), desc="trials", unit="trial", file=sys.stderr,
               disable=None, leave=False)
    t0 = time.perf_counter()
    try:
        results = run_monte_carlo(controllers, args.trials, args.seed, progress=lambda: bar.update(1))
    finally:
        bar.close()
    summary = {"trials": args.trials, "seed": args.seed, "controllers": summarize(results),
               "wall_s": round(time.perf_counter() - t0, 2)}
    first = {c: rs[0] for c, rs in results.items()}
    plot_fig6(first, out / "fig6.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(summary))
    else:
        for c, s in summary["controllers"].items():
            print(f"{c:10s} success {s['success_rate']:.0%}  median max goal deviation "
                  f"{s['median_max_goal_deviation_m']:.2f} m  solve p50 {s['solve_ms_p50']:.2f} ms")
        print(f"wrote {out / 'summary.json'} and {out / 'fig6.png'}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    """SUP-MARIO step time over the planner steps of paired trials (surrogate plant)."""
    rng = np.random.default_rng(args.seed)
    ms: list[float] = []
    first: list[float] = []
    cpu: list[float] = []
    orig = qp.QuadPlanner.step

    def timed(self, *a, **k):  # the planner step's thread CPU time, beside the wall time
        plan = orig(self, *a, **k)
        cpu.append(plan.cpu_ms)
        return plan

    qp.QuadPlanner.step = timed
    t0 = time.perf_counter()
    try:
        for _ in range(args.trials):
            tr = run_trial("sup-mario", draw_scene(rng), surrogate=True)
            first.append(float(tr.solve_ms[0]))
            ms.extend(tr.solve_ms[1:].tolist())
            cpu.pop(-len(tr.solve_ms))  # the cold first step of each trial
    finally:
        qp.QuadPlanner.step = orig
    a = np.asarray(ms)
    c = np.asarray(cpu)
    spec = QuadPlannerSpec()
    result = {"steps": int(a.size), "horizon": spec.horizon, "dt_s": spec.dt,
              "sup_mario_step_ms_p50": float(np.median(a)), "sup_mario_step_ms_p99": float(np.percentile(a, 99)),
              "sup_mario_step_ms_max": float(a.max()), "cold_first_step_ms_median": float(np.median(first)),
              "sup_mario_step_cpu_ms_p50": float(np.median(c)), "sup_mario_step_cpu_ms_p99": float(np.percentile(c, 99)),
              "load_1min": round(os.getloadavg()[0], 2),
              "wall_s": round(time.perf_counter() - t0, 2)}
    if not args.json:
        print(f"SUP-MARIO step: p50 {result['sup_mario_step_ms_p50']:.3f} ms, p99 {result['sup_mario_step_ms_p99']:.3f} ms")
    print(json.dumps(result))
    return 0


def register(reg) -> None:
    p = reg.paper("fig6", "Fig. 6: quadrotor dodging a projectile, SUP-MARIO vs MPC vs DCBF-OP (one paired trial)", _fig6)
    p.add_argument("--speed", type=real(0.5, 10.0, unit="m/s"), default=6.0, help="obstacle speed [m/s] (default 6.0; paper max 6.24)")
    p.add_argument("--heading", type=real(-360.0, 360.0, unit="deg"), default=180.0,
                   help="obstacle heading [deg] (default 180: from +x)")
    p.add_argument("--seed", type=seed, default=0, help="noise seed")
    e = reg.group_command("experiment", "quadrotor", "Monte Carlo of the quadrotor experiment (paper Sec. VIII)", _experiment)
    e.add_argument("--controller", choices=("all", *KINDS), default="all")
    e.add_argument("--trials", type=count(1, 10_000), default=40)
    e.add_argument("--seed", type=seed, default=0)
    e.add_argument("--out", default="out/quadrotor", help="folder for summary.json and fig6.png")
    e.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    b = reg.bench("quadrotor", "SUP-MARIO step time (N = 20, dt = 0.05 s, 3-D double integrator)", _bench)
    b.add_argument("--trials", type=count(1, 10_000), default=10, help="paired trials whose steps are timed")
    b.add_argument("--seed", type=seed, default=0)
