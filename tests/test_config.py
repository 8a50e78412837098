"""Config schema: shipped configs validate; broken ones name the bad field (exit code 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from go2_safety.cli import main
from go2_safety.config import Config, config_from_dict, load_config
from go2_safety.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "configs").glob("*.yaml"))


def test_there_are_shipped_configs():
    assert {p.name for p in SHIPPED} >= {"sim.yaml", "lab.yaml"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_config_checks(path, capsys):
    assert main(["config", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "controller:" in out


def test_defaults_are_the_papers():
    cfg = Config()
    assert cfg.arena.goal == (1.75, 2.75)
    assert (cfg.footprint.length, cfg.footprint.width) == (0.74, 0.37)
    assert cfg.arena.shape == (120, 120)
    assert 0.0 <= cfg.controller.alpha < 1.0


def test_config_is_frozen():
    cfg = Config()
    with pytest.raises(Exception):
        cfg.controller.alpha = 0.5  # type: ignore[misc]


@pytest.mark.parametrize(
    "data, field",
    [
        ({"controller": {"alpha": 1.2}}, "controller.alpha"),
        ({"controller": {"horizon": 0}}, "controller.horizon"),
        ({"arena": {"resolution": -0.03}}, "arena.resolution"),
        ({"arena": {"resoluton": 0.03}}, "arena.resoluton"),
        ({"bridge": {"estop": {"pressed_bit": 9}}}, "bridge.estop.pressed_bit"),
        ({"camera": {"floor_points": [{"pixel": [0, 0], "floor": [0, 0]}]}}, "camera"),
        ({"colour": 1}, "colour"),
    ],
)
def test_bad_field_is_named(data, field):
    with pytest.raises(ConfigError) as info:
        config_from_dict(data, "test.yaml")
    assert field in str(info.value)
    assert isinstance(info.value, ValueError)


def test_unknown_key_message_says_unknown():
    with pytest.raises(ConfigError, match="unknown key"):
        config_from_dict({"controller": {"alhpa": 0.5}})


def test_top_level_must_be_mapping(tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(p)


def test_cli_broken_config_exit_2_names_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  alpha: 1.5\n")
    proc = subprocess.run(
        [sys.executable, "-m", "go2_safety", "config", "check", str(bad)],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )
    assert proc.returncode == 2
    assert "controller.alpha" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_version():
    proc = subprocess.run([sys.executable, "-m", "go2_safety", "--version"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "go2-safety" in proc.stdout
