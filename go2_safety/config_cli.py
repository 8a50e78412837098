"""``go2-safety config check FILE``: validate a config and print the resolved values."""

from __future__ import annotations

import argparse
import json

import yaml

from go2_safety.config import load_config


def _check(args: argparse.Namespace) -> int:
    cfg = load_config(args.file)  # ConfigError -> exit 2 with the field named (cli.main)
    resolved = cfg.model_dump(mode="json")
    if args.json:
        print(json.dumps(resolved))
    else:
        print(f"# {args.file}: OK; resolved configuration:")
        print(yaml.safe_dump(resolved, sort_keys=False, default_flow_style=None), end="")
    return 0


def register(reg) -> None:
    p = reg.group_command("config", "check", "validate a YAML config; print the resolved values", _check)
    p.add_argument("file", help="YAML config file")
    p.add_argument("--json", action="store_true", help="print the resolved config as JSON")
