"""Monte Carlo check of Thms. 5 (Ville) and 6 (Freedman) on a closed loop that meets their hypotheses.

The closed loop (10,000 seeded runs, vectorised over runs):

    x_{k+1} = x_k + dt u_k + d_k,   h(x) = 1 - x (Ex. 2's safety, goal x = 2 outside C),
    u_k = min{ kp (2 - x_k), (1 - alpha) h(x_k) / dt }

i.e. the closed-form DCBF-OP filter of a proportional nominal controller on the
single-integrator reduced-order model the Go2 planner uses (the 1-D QP
min 0.5 (u - u_nom)^2 s.t. h(x + dt u) >= alpha h(x) has this clip as its solution).
d_k is a zero-mean Gaussian N(0, sigma^2) truncated symmetrically at +-3 sigma.

Why each hypothesis holds (exactly, not approximately):

- (22): h is affine and d_k has zero mean, so E[h(x_{k+1}) | F_k] = h(x_k + dt u_k) - E[d_k]
  = h(x_k + dt u_k) >= alpha h(x_k) by the filter's constraint (Prop. 2 case 1 with equality).
  This holds for every state, inside or outside C. The test also checks the constraint on
  every sampled step.
- Thm. 5's h <= B: with H* = dt kp / (1 - alpha), c = 3 sigma <= dt kp and dt kp < 1, the
  set {h <= M}, M = max(h0, H* + c), is invariant: for h >= H* (x <= 1) u >= kp, so
  h(x + dt u) <= h - dt kp and h_{k+1} <= h_k - dt kp + c <= h_k; for 0 <= h < H* the DCBF
  is active, h(x + dt u) = alpha h and h_{k+1} <= alpha H* + c < M; for h < 0,
  h(x + dt u) <= 0 (u = (1 - alpha) h / dt for -1 < h < 0; for h <= -1,
  h - dt kp (1 + h) < 0), so h_{k+1} <= c <= M. Hence B = M.
- Thm. 6's (24): E[h(x_k) | F_{k-1}] - h(x_k) = d_{k-1} <= 3 sigma =: delta_F, and (25):
  Var(h(x_{k+1}) | F_k) = Var(d_k) = sigma_t^2 (the truncated normal's variance) =: sigma_F^2.

The empirical K-step exit frequency must not exceed either bound; a tolerance of three
binomial standard errors (plus 1/n) covers sampling noise.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import truncnorm

from go2_safety.theory.bounds import freedman_bound, ville_bound

RUNS = 10_000
DT, ALPHA, KP, SIGMA = 0.05, 0.9, 1.0, 0.01
H0 = 0.5  # x0 = 0.5
HORIZONS = (10, 20, 30, 40)


def _simulate(alpha: float, seed: int = 7) -> tuple[np.ndarray, float]:
    """h along every run, shape (K_max + 1, RUNS), and the hard bound B on h."""
    rng = np.random.default_rng(seed)
    c = 3.0 * SIGMA
    K = max(HORIZONS)
    d = truncnorm.rvs(-3.0, 3.0, scale=SIGMA, size=(K, RUNS), random_state=rng)
    x = np.full(RUNS, 1.0 - H0)
    hs = [1.0 - x]
    for k in range(K):
        h = 1.0 - x
        u = np.minimum(KP * (2.0 - x), (1.0 - alpha) * h / DT)
        x_pred = x + DT * u
        assert np.all(1.0 - x_pred >= alpha * h - 1e-12), "DCBF constraint violated"
        x = x_pred + d[k]
        hs.append(1.0 - x)
    B = max(H0, DT * KP / (1.0 - alpha) + c)
    return np.asarray(hs), B


def _exit_frequency(hs: np.ndarray, K: int) -> float:
    return float(np.mean(np.any(hs[: K + 1] < 0.0, axis=0)))


def _tol(p: float) -> float:
    return 3.0 * np.sqrt(max(p * (1.0 - p), 1e-12) / RUNS) + 1.0 / RUNS


def test_preconditions_of_the_invariance_argument():
    assert 3 * SIGMA <= DT * KP < 1.0


def test_empirical_exit_probability_below_ville_and_freedman():
    hs, B = _simulate(ALPHA)
    assert hs.max() <= B + 1e-12  # the invariance argument in the module docstring
    sigma_F = float(truncnorm.std(-3.0, 3.0, scale=SIGMA))
    delta_F = 3.0 * SIGMA
    rows = []
    for K in HORIZONS:
        emp = _exit_frequency(hs, K)
        v = ville_bound(ALPHA, H0, B, K)
        f = freedman_bound(ALPHA, H0, delta_F, sigma_F, K)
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


def test_safety_feedback_matters_alpha_zero_is_vacuous_and_exits_sooner():
    # alpha = 0 is the expectation state constraint: Sec. VI-C says the martingale bounds
    # are vacuous (= 1); the closed loop exits more often than with alpha = 0.9.
    hs0, _ = _simulate(0.0)
    hs9, _ = _simulate(ALPHA)
    for K in HORIZONS:
        assert ville_bound(0.0, H0, 1.0, K) == 1.0
        assert freedman_bound(0.0, H0, 0.03, 0.01, K) == pytest.approx(1.0, abs=1e-12)
        assert _exit_frequency(hs0, K) >= _exit_frequency(hs9, K)
    assert _exit_frequency(hs0, 10) > 0.5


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
