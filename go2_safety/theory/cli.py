"""CLI of the theory toolkit.

- ``go2-safety paper fig2 --out DIR [--json]``: Fig. 2 (Prop. 1 vs Thm. 3).
- ``go2-safety bench theory [--json]``: the Monte Carlo checks of Thms. 5-8 (bounds vs
  empirical frequencies, :mod:`go2_safety.theory.montecarlo`) and the risk monitor's cost.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np

from go2_safety.cli_args import count, prepare_out_dir, save_figure
from go2_safety.config import ControllerConfig
from go2_safety.planning import make_planner
from go2_safety.theory.bounds import cantelli_union_bound, freedman_bound, ville_bound
from go2_safety.theory.fig2 import DEFAULT_EPSILONS, fig2_data, plot_fig2
from go2_safety.theory.montecarlo import dcbf_exit_runs, obstacle_scenario, sup_mario_runs
from go2_safety.theory.risk import RiskMonitor
from go2_safety.theory.sup_mario import SupMario

log = logging.getLogger(__name__)


def _epsilons(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--epsilons must be comma-separated numbers, got {text!r}") from None
    if not values or any(not 0.0 < v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"--epsilons must lie in (0, delta = 1], got {text!r}")
    return values


def _fig2(args: argparse.Namespace) -> int:
    out = prepare_out_dir(args.out)
    data = fig2_data(epsilons=args.epsilons, condition=args.condition)
    save_figure(out, "fig2", data, lambda png: plot_fig2(data, png))
    if args.json:
        print(json.dumps(data))
    else:
        for c in data["curves"]:
            best = max((s for s in c["mpc_dcbf_steps"] if s is not None), default=None)
            print(f"epsilon={c['epsilon']:g}: state constraint {c['state_constraint_steps']} steps, "
                  f"MPC+DCBF best {best} steps")
        print(f"wrote {out / 'fig2.png'}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from scipy.stats import beta

    t0 = time.perf_counter()
    mc = dcbf_exit_runs(alpha=0.9, runs=10_000, K=40)
    mc_rows = [
        {"K": K, "empirical": mc.exit_frequency(K), "ville": ville_bound(mc.alpha, mc.h0, mc.B, K),
         "freedman": freedman_bound(mc.alpha, mc.h0, mc.delta_F, mc.sigma_F, K)}
        for K in (10, 20, 30, 40)
    ]
    mc_s = time.perf_counter() - t0

    mon = RiskMonitor(alpha=0.9, h_max=1.0, delta_F=0.03, sigma_F=0.01, horizon=20)
    hs = np.linspace(0.9, 0.1, 2000)
    t0 = time.perf_counter()
    for h in hs:
        mon.step(float(h), float(h) - 0.001)
    risk_us = (time.perf_counter() - t0) / hs.size * 1e6

    K = 40
    model, x0, P0 = obstacle_scenario(0.05)
    cfg = ControllerConfig(kind="mpc-dcbf", horizon=20, dt=0.05, alpha=0.9, v_max=1.5, osqp_max_iter=4000)
    t0 = time.perf_counter()
    sm = sup_mario_runs(SupMario(make_planner(cfg), model, x0, P0, radius=0.5), x0, P0,
                        runs=args.runs, K=K, goal=np.zeros(2), keep_steps=0)
    sm_s = time.perf_counter() - t0
    exits = int(np.sum(np.any(sm.h_belief < 0.0, axis=1)))
    eps = float(beta.ppf(0.999, exits + 1, args.runs - exits)) if exits < args.runs else 1.0
    thm8 = [
        {"delta_C": dc, "bound": cantelli_union_bound(eps, K, sm.sigma_h, dc),
         "true_failure_rate": float(np.mean(np.any(sm.h_true <= -dc, axis=1)))}
        for dc in (0.1, 0.2)
    ]
    d7 = (sm.h_belief[:, 1:] - cfg.alpha * sm.h_belief[:, :-1]) * sm.first_row_ok
    result = {
        "ville_freedman": {"runs": 10_000, "alpha": mc.alpha, "B": mc.B, "delta_F": mc.delta_F,
                           "sigma_F": mc.sigma_F, "rows": mc_rows, "time_s": mc_s},
        "risk_monitor_step_us": risk_us,
        "sup_mario": {
            "runs": args.runs, "K": K, "status_counts": sm.status_counts,
            "first_row_ok_fraction": float(sm.first_row_ok.mean()),
            "thm7_mean_margin_m": float(d7.mean()), "belief_exit_fraction": exits / args.runs,
            "epsilon_99_9": eps, "sigma_h_m": sm.sigma_h, "thm8": thm8,
            "planner_step_ms": sm_s / (args.runs * (K + 1)) * 1e3,
        },
    }
    if not args.json:
        for r in mc_rows:
            print(f"K={r['K']:3d}: empirical {r['empirical']:.4f}  Ville {r['ville']:.4f}  Freedman {r['freedman']:.4f}")
        print(f"risk monitor step: {risk_us:.1f} us")
        print(f"SUP-MARIO: {json.dumps(result['sup_mario'])}")
    print(json.dumps(result))
    return 0


def register(reg) -> None:
    p = reg.paper("fig2", "Fig. 2: guaranteed feasible steps vs alpha (Prop. 1, Thm. 3), h0=10, delta=1, N=25", _fig2)
    p.add_argument("--epsilons", type=_epsilons, default=DEFAULT_EPSILONS,
                   help="comma-separated minimum safety decrements epsilon, one panel each "
                        f"(default {','.join(f'{e:g}' for e in DEFAULT_EPSILONS)})")
    p.add_argument("--condition", choices=("paper", "corrected", "strict"), default="paper",
                   help="Thm. 3 validity test: (8) as printed (default, the published figure); 'corrected', "
                        "the weakest proven gate k_delta = 0 or T_f delta >= eps (T_f + N - 1); 'strict', "
                        "T_f >= (delta + (N-2) eps) / (delta - eps) as (48) needs it")
    b = reg.bench("theory", "Monte Carlo of Thms. 5-8 (bounds vs empirical) and the risk monitor's cost", _bench)
    b.add_argument("--runs", type=count(1, 10_000), default=30, help="SUP-MARIO episodes (each 41 planner steps)")
