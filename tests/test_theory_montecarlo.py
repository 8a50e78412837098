"""Monte Carlo check of Thms. 5 (Ville) and 6 (Freedman) on a closed loop that meets their hypotheses.

The closed loop is :func:`go2_safety.theory.montecarlo.dcbf_exit_runs` (10,000 seeded runs):
the closed-form DCBF-OP filter of a proportional nominal on the single integrator with
Ex. 2's h = 1 - x, Gaussian disturbance truncated at +-3 sigma. Its docstring proves that
(22), h <= B, (24) and (25) hold exactly; the tests check those facts on the samples too.
The empirical K-step exit frequency must not exceed either bound; a tolerance of three
binomial standard errors (plus 1/n) covers sampling noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from go2_safety.errors import InputError
from go2_safety.theory.bounds import freedman_bound, ville_bound
from go2_safety.theory.montecarlo import dcbf_exit_runs

RUNS = 10_000
DT, ALPHA, KP, SIGMA = 0.05, 0.9, 1.0, 0.01
H0 = 0.5  # x0 = 0.5
HORIZONS = (10, 20, 30, 40)


def _tol(p: float) -> float:
    return 3.0 * np.sqrt(max(p * (1.0 - p), 1e-12) / RUNS) + 1.0 / RUNS


@pytest.fixture(scope="module")
def runs():
    return dcbf_exit_runs(alpha=ALPHA, runs=RUNS, K=max(HORIZONS), sigma=SIGMA, h0=H0, dt=DT, kp=KP)


def test_hypotheses_hold_on_the_samples(runs):
    assert 3 * SIGMA <= DT * KP < 1.0  # preconditions of the invariance argument
    # DCBF row of the filter: h(x_k + dt u_k) >= alpha h(x_k) on every step of every run
    assert np.all(runs.h_pred >= ALPHA * runs.h[:-1] - 1e-12)
    # (22) in expectation: h_{k+1} - h(x_k + dt u_k) = -d_k has mean 0 (se = sigma / sqrt(n))
    noise = runs.h[1:] - runs.h_pred
    assert abs(noise.mean()) < 4 * SIGMA / np.sqrt(noise.size)
    # (24) and (25): deviations bounded by delta_F = 3 sigma, variance sigma_F^2
    assert np.abs(noise).max() <= runs.delta_F
    assert noise.var() == pytest.approx(runs.sigma_F**2, rel=0.02)
    # Thm. 5's h <= B, B = max(h0, dt kp / (1 - alpha) + 3 sigma) = max(0.5, 0.5 + 0.03) = 0.53
    assert runs.B == pytest.approx(0.53)
    assert runs.h.max() <= runs.B


def test_empirical_exit_probability_below_ville_and_freedman(runs):
    rows = []
    for K in HORIZONS:
        emp = runs.exit_frequency(K)
        v = ville_bound(ALPHA, H0, runs.B, K)
        f = freedman_bound(ALPHA, H0, runs.delta_F, runs.sigma_F, K)
        rows.append((K, emp, v, f))
        assert emp <= v + _tol(v), (K, emp, v)
        assert emp <= f + _tol(f), (K, emp, f)
    print("\nK  empirical  Ville  Freedman")
    for K, emp, v, f in rows:
        print(f"{K:3d}  {emp:.4f}  {v:.4f}  {f:.4f}")
    # the test is not vacuous: exits do happen, and the bounds are informative (< 1)
    assert rows[-1][1] > 0.3
    assert rows[1][2] < 0.95 and rows[1][3] < 0.6
    # Freedman is the tighter of the two at short horizons ([42, Prop. 1], Sec. VI-B)
    assert rows[0][3] < rows[0][2]


def test_safety_feedback_matters_alpha_zero_is_vacuous_and_exits_sooner(runs):
    # alpha = 0 is the expectation state constraint: Sec. VI-C says the martingale bounds
    # are vacuous (= 1); the closed loop exits more often than with alpha = 0.9.
    runs0 = dcbf_exit_runs(alpha=0.0, runs=RUNS, K=max(HORIZONS), sigma=SIGMA, h0=H0, dt=DT, kp=KP)
    for K in HORIZONS:
        assert ville_bound(0.0, H0, runs0.B, K) == 1.0
        assert freedman_bound(0.0, H0, runs0.delta_F, runs0.sigma_F, K) == pytest.approx(1.0, abs=1e-12)
        assert runs0.exit_frequency(K) >= runs.exit_frequency(K)
    assert runs0.exit_frequency(10) > 0.5


def test_rejects_parameters_outside_the_invariance_argument():
    with pytest.raises(InputError, match="3 sigma <= dt kp"):
        dcbf_exit_runs(sigma=0.05, dt=0.05, kp=1.0)


def test_issf_thm4_under_bounded_disturbance():
    # Same closed loop, now with a bounded disturbance |d_k| <= delta_bar (Sec. IV, (11)):
    # h = 1 - x has L_h = 1, so Thm. 4 gives h(x_k) >= alpha^k h0 - sum_{i<k} alpha^i delta_bar
    # and invariance of C_d, d = delta_bar T_f(alpha) = 0.02 * 10 = 0.2.
    from go2_safety.theory.bounds import issf_margin, issf_trajectory_bound

    delta_bar, K = 0.02, 80
    rng = np.random.default_rng(4)
    random_half = np.arange(RUNS) < RUNS // 2  # the other half is adversarial: d = +delta_bar
    x = np.full(RUNS, 1.0 - H0)
    hs = [1.0 - x]
    for _ in range(K):
        h = 1.0 - x
        u = np.minimum(KP * (2.0 - x), (1.0 - ALPHA) * h / DT)
        d = np.where(random_half, rng.uniform(-delta_bar, delta_bar, size=RUNS), delta_bar)
        x = x + DT * u + d
        hs.append(1.0 - x)
    hs = np.asarray(hs)
    bound = issf_trajectory_bound(H0, ALPHA, 1.0, delta_bar, np.arange(K + 1))
    assert np.all(hs >= bound[:, None] - 1e-12)
    assert hs.min() >= -issf_margin(ALPHA, 1.0, delta_bar)
    # the adversarial runs (d = +delta_bar pushes x toward the boundary every step, DCBF
    # active since h < 1) follow the bound exactly: h_{k+1} = alpha h_k - delta_bar
    np.testing.assert_allclose(hs[:, -1], bound, atol=1e-12)
