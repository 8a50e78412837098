"""Paper Ex. 2 / Fig. 4: alpha = 0 needs far larger inputs than alpha = exp(-dt) under the
constant and the impulse disturbance; the alpha > 0 run stays inside C_d of Thm. 4."""

from __future__ import annotations

import numpy as np
import pytest

from go2_safety.planning.constraints import HalfSpace
from go2_safety.planning.dynamics import DoubleIntegrator
from go2_safety.planning.examples import EX2_DISTURBANCES, EX2_DT, ex2_issf_bound, ex2_spec, run_ex2
from go2_safety.planning.mpc_condensed import CondensedPlanner
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.simulate import simulate

A_POS = float(np.exp(-EX2_DT))


@pytest.fixture(scope="module")
def ex2():
    return run_ex2()


@pytest.mark.parametrize("dist", ["constant", "impulse"])
def test_state_constraint_needs_inputs_5x_larger(ex2, dist):
    runs = ex2[dist]
    onset = 0 if dist == "constant" else 500
    peak0 = np.abs(runs["alpha=0"].us[onset:]).max()
    peak1 = np.abs(runs["alpha=exp(-dt)"].us[onset:]).max()
    print(f"Ex.2 {dist}: peak |a| alpha=0 {peak0:.4g}, alpha=exp(-dt) {peak1:.4g}, ratio {peak0 / peak1:.1f}")
    assert peak0 >= 5.0 * peak1
    for tr in runs.values():
        assert all(s == "solved" for s in tr.status)
        assert tr.h.min() < 0.0  # both leave C (Fig. 4: "both trajectories cross the boundary")


@pytest.mark.parametrize("dist", ["constant", "impulse"])
def test_alpha_positive_stays_in_the_issf_set(ex2, dist):
    """Thm. 4 with L_h = 1 (h = 1 - x): h_k >= -d, d = delta_bar / (1 - alpha); and on every
    step h(x_{k+1}) >= alpha h(x_k) - ||d_k|| (the planner enforces the DCBF on its model)."""
    tr = ex2[dist]["alpha=exp(-dt)"]
    _, delta_bar = EX2_DISTURBANCES[dist]
    d = ex2_issf_bound(A_POS, delta_bar)
    assert tr.h.min() >= -d
    assert np.all(tr.dcbf_margin >= -delta_bar - 1e-9)


def test_condensed_matches_sparse_rti_on_a_well_scaled_double_integrator():
    """The condensed exact QP and the sparse OSQP RTI solve the same FTOCP+DCBF (dt = 0.05)."""
    import dataclasses

    spec = dataclasses.replace(ex2_spec(0.8), model=DoubleIntegrator(0.05, dim=1), r=0.1, u_lower=-5.0, u_upper=5.0)
    h = HalfSpace([1.0], 1.0)
    a = simulate(CondensedPlanner(spec), np.array([0.0, 0.0]), h, np.array([2.0]), 60)
    rti = RTIPlanner(spec, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000)
    b = simulate(rti, np.array([0.0, 0.0]), h, np.array([2.0]), 60)
    np.testing.assert_allclose(a.xs, b.xs, atol=2e-3)
    for tr in (a, b):
        assert tr.h.min() >= -1e-4
        assert np.all(tr.dcbf_margin >= -1e-4)
