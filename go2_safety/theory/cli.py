"""CLI of the theory toolkit: ``go2-safety paper fig2 --out DIR [--json]``."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from go2_safety.errors import InputError
from go2_safety.theory.fig2 import DEFAULT_EPSILONS, fig2_data, plot_fig2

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
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder; pass a folder path")
    data = fig2_data(epsilons=args.epsilons, condition=args.condition)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fig2.json").write_text(json.dumps(data) + "\n", encoding="utf-8")
    plot_fig2(data, out / "fig2.png")
    log.info("wrote %s and %s", out / "fig2.png", out / "fig2.json")
    if args.json:
        print(json.dumps(data))
    else:
        for c in data["curves"]:
            best = max((s for s in c["mpc_dcbf_steps"] if s is not None), default=None)
            print(f"epsilon={c['epsilon']:g}: state constraint {c['state_constraint_steps']} steps, "
                  f"MPC+DCBF best {best} steps")
        print(f"wrote {out / 'fig2.png'}")
    return 0


def register(reg) -> None:
    p = reg.paper("fig2", "Fig. 2: guaranteed feasible steps vs alpha (Prop. 1, Thm. 3), h0=10, delta=1, N=25", _fig2)
    p.add_argument("--epsilons", type=_epsilons, default=DEFAULT_EPSILONS,
                   help="comma-separated minimum safety decrements epsilon, one panel each "
                        f"(default {','.join(f'{e:g}' for e in DEFAULT_EPSILONS)})")
    p.add_argument("--condition", choices=("paper", "corrected"), default="paper",
                   help="Thm. 3 validity test: (8) as printed (default, the published figure) or the "
                        "corrected T_f >= (delta + (N-2) eps) / (delta - eps) that its proof needs")
