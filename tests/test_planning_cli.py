"""``go2-safety paper fig3/fig4`` write a PNG and the numbers behind it; the DCBF-OP filter
with the PD nominal controller keeps a double integrator safe."""

from __future__ import annotations

import json

import numpy as np

from go2_safety.cli import main
from go2_safety.planning.constraints import HalfSpace
from go2_safety.planning.dcbf_filter import DCBFFilter, PDNominal
from go2_safety.planning.dynamics import DoubleIntegrator
from go2_safety.planning.problem import MPCSpec
from go2_safety.planning.simulate import simulate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_paper_fig3_cli(tmp_path, capsys):
    assert main(["paper", "fig3", "--out", str(tmp_path), "--json", "--starts", "4"]) == 0
    numbers = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert numbers["starts"] == 4
    assert numbers["mpc_dcbf_reached_fraction"] == 1.0
    assert 0.0 <= numbers["dcbf_op_undesired_equilibrium_fraction"] <= 1.0
    assert numbers["mpc_dcbf_min_h"] >= 0.0 and numbers["dcbf_op_min_h"] >= 0.0
    assert (tmp_path / "fig3.png").read_bytes()[:8] == PNG_MAGIC
    assert json.loads((tmp_path / "fig3.json").read_text()) == numbers


def test_paper_fig4_cli(tmp_path, capsys):
    assert main(["paper", "fig4", "--out", str(tmp_path), "--json"]) == 0
    numbers = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for dist in ("constant", "impulse"):
        assert numbers[dist]["peak_ratio"] >= 5.0
        assert numbers[dist]["alpha_exp_inside_C_d"] is True
    assert (tmp_path / "fig4.png").read_bytes()[:8] == PNG_MAGIC


def test_dcbf_op_with_pd_nominal_on_a_double_integrator():
    """h = 1 - x, goal x = 2 beyond the wall: the filtered PD controller approaches the wall
    and never crosses it; with linear F and h the linearised DCBF is exact on every step."""
    mdl = DoubleIntegrator(0.05, dim=1)
    spec = MPCSpec(model=mdl, horizon=1, alpha=0.9, u_lower=-20.0, u_upper=20.0)
    tr = simulate(DCBFFilter(spec, PDNominal(kp=4.0, kd=3.0)), np.zeros(2), HalfSpace([1.0], 1.0), np.array([2.0]), 200)
    assert tr.h.min() >= -1e-6
    assert np.all(tr.dcbf_margin >= -1e-6)
    assert tr.h[-1] < 0.02  # it pressed up to the boundary
