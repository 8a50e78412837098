"""``go2-safety config check FILE``: validate a config and print the resolved values."""

from __future__ import annotations

import argparse
import json

import yaml

from go2_safety.config import load_config
from go2_safety.experiment.pipeline import planner_input_box


def _check(args: argparse.Namespace) -> int:
    cfg = load_config(args.file)  # ConfigError -> exit 2 with the field named (cli.main)
    resolved = cfg.model_dump(mode="json")
    if args.json:
        print(json.dumps(resolved))
    else:
        print(f"# {args.file}: OK")
        for line in _limits_lines(cfg):
            print(f"# {line}")
        print("# resolved configuration:")
        print(yaml.safe_dump(resolved, sort_keys=False, default_flow_style=None), end="")
    return 0


def _limits_lines(cfg) -> list[str]:
    """What the planner plans with and what the bridge clamps to: both from ``bridge.body_limits()``."""
    lim = cfg.bridge.body_limits()
    lo, hi = planner_input_box(cfg, 0.0)
    lines = [f"bridge clamps body commands to vx {list(lim['vx'])}, vy {list(lim['vy'])} m/s, yaw rate "
             f"{list(lim['vyaw'])} rad/s; the planner's input box (heading 0): vx [{lo[0]:g}, {hi[0]:g}], "
             f"vy [{lo[1]:g}, {hi[1]:g}] m/s (rotated with the robot's heading)"]
    v = cfg.controller.v_max
    for axis in ("vx", "vy"):
        if v > min(-lim[axis][0], lim[axis][1]) + 1e-12:
            lines.append(f"note: controller.v_max = {v} m/s exceeds the bridge's body {axis} range {list(lim[axis])}: "
                         f"the planner plans with the bridge's range on that axis")
    return lines


def register(reg) -> None:
    p = reg.group_command("config", "check", "validate a YAML config; print the resolved values", _check)
    p.add_argument("file", help="YAML config file")
    p.add_argument("--json", action="store_true", help="print the resolved config as JSON")
