"""Every command of the CLI exists and answers ``--help`` (a renamed module cannot drop a command group)."""

from __future__ import annotations

import pytest

from go2_safety.cli import build_parser, iter_parsers, main

#: Commands the README and the issues name; a module that stops registering them fails here.
EXPECTED = {
    "config check", "grid-to-h", "bench poisson", "bench mpc", "paper fig3", "paper fig4", "paper fig2",
    "bench theory", "paper fig6", "experiment quadrotor", "bench quadrotor", "record-scenario", "recording info",
    "recording recover", "recording export", "recording replay", "perceive", "calibrate", "bench perception",
    "sim-go2", "robot-cmd", "bench bridge", "experiment dodgeball", "replay", "run", "node perception",
    "node planner", "bench pipeline", "calibrate-robot",
}

ALL = [path for path, _ in iter_parsers(build_parser())]


def test_expected_commands_are_registered():
    names = {" ".join(c) for c in ALL}
    missing = EXPECTED - names
    assert not missing, f"commands gone from the CLI: {sorted(missing)}"


@pytest.mark.parametrize("command", ALL, ids=[" ".join(c) for c in ALL])
def test_every_command_answers_help(command, capsys):
    assert main([*command, "--help"]) == 0  # main returns argparse's exit code (see go2_safety.cli.main)
    out = capsys.readouterr().out
    assert out.startswith("usage: go2-safety " + " ".join(command))
