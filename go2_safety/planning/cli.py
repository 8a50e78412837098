"""CLI of the planning package: ``paper fig3`` and ``paper fig4`` (``bench mpc`` times the planner on a
recording too, so it is registered by ``go2_safety.experiment.cli``: planning imports no experiment)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from go2_safety.cli_args import count, print_result
from go2_safety.planning.figures import fig3, fig4


def _emit(numbers: dict, as_json: bool, out_dir: str, name: str) -> int:
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / f"{name}.json").write_text(json.dumps(numbers, indent=2), encoding="utf-8")
    print_result(numbers, as_json)
    return 0


def _fig3(args: argparse.Namespace) -> int:
    return _emit(fig3(args.out, count=args.starts), args.json, args.out, "fig3")


def _fig4(args: argparse.Namespace) -> int:
    return _emit(fig4(args.out), args.json, args.out, "fig4")


def register(reg) -> None:
    p = reg.paper("fig3", "Ex. 1 / Fig. 3: MPC+DCBF vs DCBF-OP around the Cassini-oval obstacle", _fig3)
    p.add_argument("--starts", type=count(1, 500), default=22, help="number of initial conditions, 1-500 (>= 20 in the tests)")
    reg.paper("fig4", "Ex. 2 / Fig. 4: inputs and ISSf of alpha = 0 vs alpha = exp(-dt)", _fig4)
