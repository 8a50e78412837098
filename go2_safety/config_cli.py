"""``go2-safety config check FILE``: validate a config and print the resolved values."""

from __future__ import annotations

import argparse
import json

import yaml

from go2_safety.cli_args import seed
from go2_safety.config import load_config
from go2_safety.errors import InputError
from go2_safety.experiment.pipeline import planner_input_box
from go2_safety.experiment.simlab import check_scene_prompts
from go2_safety.scene import load_scenario
from perception.pipeline import check_prompts


def _check(args: argparse.Namespace) -> int:
    cfg = load_config(args.file)  # ConfigError -> exit 2 with the field named (cli.main)
    checked = _check_prompts(cfg, args)
    resolved = cfg.model_dump(mode="json")
    if args.json:
        print(json.dumps(resolved))
    else:
        print(f"# {args.file}: OK")
        for line in _limits_lines(cfg) + checked:
            print(f"# {line}")
        print("# resolved configuration:")
        print(yaml.safe_dump(resolved, sort_keys=False, default_flow_style=None), end="")
    return 0


def _check_prompts(cfg, args: argparse.Namespace) -> list[str]:
    """The prompt segmenter built on the image its prompts belong to, as ``run`` builds it on its first
    frame: ``perception.prompt_image`` if set, else with ``--scenario`` the simulated scene's first frame
    (whose prompts must then be that scene's, as the experiment derives them). ConfigError if refused."""
    from pathlib import Path

    p = cfg.perception
    if args.seed is not None and not args.scenario:
        raise InputError("config check: --seed draws a scene of --scenario; give --scenario too")
    if args.scenario:
        sc = load_scenario(args.scenario)
        scene = f"the scene of {args.scenario}"
        if args.seed is not None:
            sc, scene = sc.sample(args.seed), scene + f" drawn with seed {args.seed}"
        check_scene_prompts(cfg, sc, scene)
        return [f"prompts and ramp polygon: those of {scene}; the prompt segmenter accepts them on its first frame"
                if p.segmenter == "prompt" else f"ramp polygon: that of {scene}"]
    if p.segmenter == "prompt" and p.prompt_image:
        check_prompts(cfg, Path(p.prompt_image).read_bytes(), f"perception.prompt_image {p.prompt_image}")
        return [f"prompts: the prompt segmenter accepts them on perception.prompt_image {p.prompt_image}"]
    if p.segmenter == "prompt":
        return ["prompts not checked: no perception.prompt_image (they are applied to run's first frame); "
                "for a sim-lab config give --scenario (and --seed) to check them on its scene"]
    return []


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
    p.add_argument("--scenario", default=None,
                   help="check the prompts against this simulated scene (sim-lab / the experiment): derived "
                        "for it and accepted by the prompt segmenter on its first frame")
    p.add_argument("--seed", type=seed, default=None, help="with --scenario: the scene drawn with this seed")
    p.add_argument("--json", action="store_true", help="print the resolved config as JSON")
