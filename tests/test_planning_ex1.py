"""Paper Ex. 1 / Fig. 3: MPC+DCBF reaches the origin from every start; DCBF-OP stays safe
but part of its trajectories stop at the undesired equilibrium; RTI agrees with IPOPT."""

from __future__ import annotations

import numpy as np
import pytest

from go2_safety.planning.constraints import TwoLobe
from go2_safety.planning.examples import ex1_h, ex1_semicircle_guess, ex1_spec, run_ex1
from go2_safety.planning.mpc_ipopt import IpoptPlanner
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import stage_costs
from go2_safety.planning.simulate import simulate

ALPHA = float(np.exp(-0.05))


@pytest.fixture(scope="module")
def ex1():
    return run_ex1(count=22, steps=300)


def _dcbf_ok(tr, rel_tol):
    """h(x_{k+1}) >= alpha h(x_k) - tol with tol = rel_tol * max(1, h(x_k)) (h is quartic, O(1e3))."""
    tol = rel_tol * np.maximum(1.0, np.abs(tr.h[:-1]))
    return np.all(tr.dcbf_margin >= -tol)


def test_two_lobe_matches_its_formula():
    h = TwoLobe(a=3.0, b=3.15, c2=2.0)
    p = np.array([[0.0, 0.0], [3.0, 2.0], [5.0, -1.0]])
    ref = -(3.15**4) + np.array([(9 + 4) ** 2, 0.0 * 16, (4 + 9) * (4 + 1)])
    np.testing.assert_allclose(h.value(p), ref, rtol=1e-12)
    eps = 1e-6
    num = np.stack([(h.value(p + eps * e) - h.value(p - eps * e)) / (2 * eps) for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(h.gradient(p), num, rtol=1e-6, atol=1e-6)


def test_mpc_dcbf_is_safe_and_reaches_the_origin_from_every_start(ex1):
    assert len(ex1.starts) >= 20
    assert all(ex1_h().value(ex1.starts) > 0)
    for tr in ex1.mpc:
        assert tr.h.min() >= 0.0
        assert all(s != "failed" for s in tr.status)
        # RTI linearises the quartic h along the previous plan: 1e-4 relative tolerance
        assert _dcbf_ok(tr, 1e-4)
    assert ex1.reached("mpc").all(), np.linalg.norm([t.xs[-1] for t in ex1.mpc], axis=1)


def test_dcbf_op_is_safe_but_gets_stuck_at_the_undesired_equilibrium(ex1):
    reached = ex1.reached("dcbf-op")
    for tr in ex1.dcbf_op:
        assert tr.h.min() >= 0.0
        assert _dcbf_ok(tr, 1e-3)
    stuck = [tr.xs[-1] for tr, ok in zip(ex1.dcbf_op, reached) if not ok]
    frac = len(stuck) / len(reached)
    print(f"DCBF-OP undesired-equilibrium fraction: {frac:.3f} ({len(stuck)}/{len(reached)})")
    assert 0.0 < frac < 1.0
    # the undesired equilibrium: on the boundary behind the obstacle, where grad h || x
    # (Cassini oval's far vertex: ((x-3)^2 + 4)^2 = 3.15^4 -> x = 3 + sqrt(3.15^2 - 4))
    vertex = np.array([3.0 + np.sqrt(3.15**2 - 4.0), 0.0])
    for p in stuck:
        assert np.linalg.norm(p - vertex) < 0.05


@pytest.mark.slow
def test_rti_matches_ipopt_on_ex1():
    """Closed-loop cost within 1 % and the same outcome (safe, at the origin), 2 starts."""
    spec = ex1_spec()
    h = ex1_h()
    rng = np.random.default_rng(1)
    for x0 in (np.array([7.0, 1.0]), np.array([6.0, -2.5])):
        runs = {}
        guess = ex1_semicircle_guess(x0, spec, rng)
        for name, pl in (("rti", RTIPlanner(spec)), ("ipopt", IpoptPlanner(spec))):
            pl.set_guess(*guess)
            tr = simulate(pl, x0, h, np.zeros(2), 120)
            runs[name] = (tr, stage_costs(spec, tr.xs, tr.us, np.zeros(2)).sum())
        (tr_r, c_r), (tr_i, c_i) = runs["rti"], runs["ipopt"]
        print(f"Ex.1 x0={x0.tolist()}: cost RTI {c_r:.4f} IPOPT {c_i:.4f} rel {abs(c_r - c_i) / c_i:.2e}")
        assert abs(c_r - c_i) <= 0.01 * c_i
        assert tr_r.h.min() >= 0 and tr_i.h.min() >= 0
        assert np.linalg.norm(tr_r.xs[-1]) < 0.05 and np.linalg.norm(tr_i.xs[-1]) < 0.05
