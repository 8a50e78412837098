"""Closed-form guarantees of the paper, transcribed equation by equation.

Notation follows the paper: ``alpha`` is the DCBF decay of h(x_{k+1}) >= alpha h(x_k)
(4)/(22); ``h0`` = h(x_0); ``N`` the MPC horizon [steps]; ``K`` a number of closed-loop
steps. h carries whatever unit the safety function has (m for the Poisson fields); the
bounds are dimensionless probabilities or step counts unless stated otherwise.

Every function checks its inputs and raises :class:`go2_safety.errors.InputError` naming
the bad argument. Probability bounds are clipped to [0, 1] (a bound above 1 says nothing;
the raw expressions can exceed 1 only for h0 < 0, when x_0 is already unsafe).

Paper typos met while transcribing (the code follows the corrected reading):

- Thm. 8 / Lemma 1 call sigma_h "the variance" but use sigma_h^2 in (38) and Cantelli's
  inequality; here ``sigma_h`` is a *standard deviation*: Var(h(x_k) | G_k) <= sigma_h^2.
- The proof of Thm. 8 ends with (1 + N) and delta; the statement (38) has (1 + K) and
  delta_C, which is what the union over k = 0..K gives. (38) is implemented.
- Condition (8) of Thm. 3 is not what its proof needs. (48) claims
  1/(1 - alpha) >= 1 + ((N - 2) + 1/(1 - alpha)) eps/delta  "="  (delta + (N - 2) eps)/(delta + eps),
  but solving the left inequality for T_f gives T_f >= (delta + (N - 2) eps)/(delta - eps).
  With (8) as printed the bound can fail: h0 = 10, delta = 1, eps = 0.3, N = 25,
  alpha = 0.85 satisfies (8) (6.67 >= 6.08) and Thm. 3 promises 2 feasible solves, but the
  worst-case closed loop of the proof is infeasible at the 2nd (see
  :mod:`go2_safety.theory.worst_case` and tests/test_theory_worst_case.py). That gate,
  the "strict" one, suffices but is stronger than needed (next item). All three
  conditions are checked and reported; :func:`thm3_bound` grants ``steps`` under the
  weakest proven one unless asked for another (``condition="paper"`` redraws Fig. 2 as
  printed, ``condition="strict"`` is the (48) gate).
- The weakest proven gate, used by default (``condition="corrected"``): the bound
  k <= k_delta + k_epsilon of (9)-(10) holds whenever

      k_delta = 0   or   T_f(alpha) delta >= epsilon (T_f(alpha) + N - 1).

  Proof, in the abstraction of the proofs of Prop. 1 and Thm. 3 (safety decrements
  zeta in [epsilon, delta] per step). (i) At safety h the FTOCP+DCBF is feasible iff the
  all-epsilon plan is, and its last constraint is the tightest:
  h >= H := epsilon (T_f + N - 1) ((49)). (ii) A feasible solve applies a first decrement
  zeta with h - zeta >= alpha h (first DCBF row) and zeta <= delta, so the next safety is
  at least M(h) := max(h - delta, alpha h) whatever the cost picks (a third term, the later
  rows, can only raise it). M is non-decreasing, so by induction the safety at solve k is at
  least m_k := M^(k-1)(h0). (iii) Let g_k be the sequence of the proof: g_k = h0 - (k - 1)
  delta for k <= k_delta + 1 and g_k = alpha^(k - 1 - k_delta) (h0 - k_delta delta) after.
  Each step of g is either h - delta with h >= T_f delta (then h - delta >= alpha h, so it
  equals M(h)) or alpha h <= M(h); with M non-decreasing, g_k <= m_k for every k. (iv) So
  solve k is feasible whenever g_k >= H. For k >= k_delta + 1, g_k >= H is exactly
  k <= k_delta + k_epsilon ((52) rearranged). For k <= k_delta, g_k >= g_(k_delta + 1) =
  h0 - k_delta delta >= T_f delta, because k_delta <= h0 / delta - T_f when k_delta >= 1;
  this is >= H under the second alternative, and the range is empty under the first.
  Hence every k <= k_delta + k_epsilon is feasible. The strict gate implies this one
  (T_f (delta - epsilon) >= delta + (N - 2) epsilon gives T_f delta >= epsilon (T_f + N - 1)
  since delta >= epsilon), and (8) as printed implies neither. Where the condition fails,
  the bound can fail: the counterexample above has k_delta = 3 and T_f delta = 6.67 < H = 9.2.
- Step counts are floors of the bounds. They are evaluated exactly (rational arithmetic on
  the inputs, each read as the decimal number it prints as, so 0.2 is 1/5; the one logarithm
  in (10) at 60 digits, ties settled in rationals), so
  a bound just below an integer never grants that integer (a tolerance such as
  floor(bound + 1e-9) over-promises by one step for h0 = 10.4999999999).
- Fig. 2 and the sentence after Thm. 3 say "Thm. 2" for the bound of Thm. 3 (and the
  appendix is titled "Proof of Thm. 2"); the bound is (9)-(10) of Thm. 3.
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from go2_safety.errors import InputError

Array = NDArray[np.float64]

__all__ = [
    "FeasibilityBound", "cantelli_union_bound", "concave_jensen_correction",
    "condition_8", "freedman_bound", "strict_condition_8", "sufficient_condition", "issf_margin", "issf_trajectory_bound",
    "prop1_bound", "thm3_bound", "time_to_failure", "ville_bound",
]


# ----------------------------------------------------------------------------- checks
def finite_real(name: str, value: float, hint: str = "") -> float:
    """``value`` as a finite float; InputError naming ``name`` (and ``hint``, what to do) otherwise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {value!r}{'; ' + hint if hint else ''}")
    return v


def _alpha(alpha: float, *, allow_zero: bool = True) -> float:
    a = finite_real("alpha", alpha)
    lo_ok = a >= 0.0 if allow_zero else a > 0.0
    if not (lo_ok and a < 1.0):
        rng = "[0, 1)" if allow_zero else "(0, 1)"
        raise InputError(f"alpha must lie in {rng}, got {alpha!r}")
    return a


def _positive(name: str, value: float, *, strict: bool = True) -> float:
    v = finite_real(name, value)
    if v < 0.0 or (strict and v == 0.0):
        raise InputError(f"{name} must be {'> 0' if strict else '>= 0'}, got {value!r}")
    return v


def _horizon(name: str, value: int, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _steps(K: ArrayLike) -> NDArray[np.int64]:
    k = np.asarray(K)
    if k.dtype.kind not in "iu" or np.any(k < 0):
        raise InputError(f"K (number of steps) must be a non-negative integer or integer array, got {K!r}")
    return k.astype(np.int64)


def _clip01(p: Array) -> Array | float:
    out = np.clip(p, 0.0, 1.0)
    return float(out) if out.ndim == 0 else out


# ----------------------------------------------------------------- Def. 3 and Sec. III
def time_to_failure(alpha: float) -> float:
    """Def. 3: T_f(alpha) = 1 / (1 - alpha), alpha in [0, 1) [steps]."""
    return 1.0 / (1.0 - _alpha(alpha))


@dataclass(frozen=True)
class FeasibilityBound:
    """A closed-loop feasibility guarantee: the FTOCP(+DCBF) is feasible for all k <= ``bound``.

    k counts FTOCP solves from k = 1 at x_0, the indexing of the proofs ((43) and (50):
    at step k the safety has been decremented k - 1 times). ``steps`` = max(floor(bound), 0)
    is the number of guaranteed feasible solves, evaluated exactly (see the module note), or
    None when the theorem does not apply under the chosen condition. For Thm. 3:
    ``condition_8_holds`` / ``condition_8_lhs`` (T_f(alpha)) / ``condition_8_rhs`` report (8)
    as printed, (delta + (N - 2) eps) / (delta + eps); ``strict_condition_holds`` /
    ``strict_rhs`` the gate (48) needs, T_f >= (delta + (N - 2) eps) / (delta - eps) (inf for
    eps = delta); ``corrected_condition_holds`` the weakest proven gate, k_delta = 0 or
    T_f delta >= eps (T_f + N - 1) (:func:`sufficient_condition`). All None for Prop. 1,
    which has no condition.
    """

    bound: float | None
    steps: int | None
    condition_8_holds: bool | None = None
    corrected_condition_holds: bool | None = None
    strict_condition_holds: bool | None = None
    condition_8_lhs: float | None = None
    condition_8_rhs: float | None = None
    strict_rhs: float | None = None
    k_delta: int | None = None
    k_epsilon: float | None = None


def _feasibility_inputs(h0: float, delta: float, epsilon: float, N: int) -> tuple[float, float, float, int]:
    h0 = _positive("h0 (initial safety h(x_0))", h0)
    delta = _positive("delta (largest safety decrement, (5))", delta)
    epsilon = _positive("epsilon (smallest safety decrement, (6))", epsilon)
    if epsilon > delta:
        raise InputError(f"(5)-(6) need delta >= epsilon > 0, got delta={delta!r}, epsilon={epsilon!r}")
    return h0, delta, epsilon, _horizon("N (horizon)", N, minimum=1)


#: Digits for the one logarithm of (10) in exact step counts.
_LOG_DIGITS = 60
#: Largest |exponent| for which a near-tie alpha^m vs ratio is settled in exact rationals.
_EXACT_POWER_MAX = 4096


def _q(x: float) -> Fraction:
    """The rational a float input stands for: its shortest decimal form (0.2 -> 1/5).

    repr() round-trips, so this is the float itself for computed values and the number
    the user wrote for typed ones (0.2 is 1/5, not 0.200000000000000011...).
    """
    return Fraction(repr(float(x)))


def _floor_fraction(x: Fraction) -> int:
    return max(math.floor(x), 0)


def _decimal(x: Fraction) -> decimal.Decimal:
    return decimal.Decimal(x.numerator) / decimal.Decimal(x.denominator)


def _max_exponent(alpha: Fraction, ratio: Fraction) -> int:
    """The largest integer m with alpha^m >= ratio, for 0 < alpha < 1, ratio > 0: floor(log_alpha ratio).

    log_alpha(ratio) is evaluated at 60 digits; an argument within 1e-40 of an integer n is
    settled by comparing alpha^n with ratio in rationals (for |n| <= 4096), otherwise n - 1
    is returned, which can only under-promise.
    """
    with decimal.localcontext() as ctx:
        ctx.prec = _LOG_DIGITS
        ctx.Emin, ctx.Emax = -999_999_999, 999_999_999
        x = _decimal(ratio).ln() / _decimal(alpha).ln()
        n = int(x.to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
        if abs(x - n) > decimal.Decimal(10) ** -40 * max(1, abs(n)):
            return int(x.to_integral_value(rounding=decimal.ROUND_FLOOR))
    if abs(n) <= _EXACT_POWER_MAX:
        return n if alpha**n >= ratio else n - 1
    return n - 1


def prop1_bound(h0: float, delta: float, epsilon: float, N: int) -> FeasibilityBound:
    """Prop. 1 (state constraint, alpha = 0), (7): feasible for all k <= (h0 - N eps) / delta + 1.

    Assumptions (5) Delta h >= -delta for every input and (6) every decrement
    zeta in [epsilon, delta] is achievable, delta >= epsilon > 0, h0 > 0. ``steps`` is the
    exact floor of (7) in rationals (inputs read as their decimal forms, module note).
    """
    h0, delta, epsilon, N = _feasibility_inputs(h0, delta, epsilon, N)
    bound = (h0 - N * epsilon) / delta + 1.0
    exact = (_q(h0) - N * _q(epsilon)) / _q(delta) + 1
    return FeasibilityBound(bound=bound, steps=_floor_fraction(exact))


def condition_8(alpha: float, delta: float, epsilon: float, N: int) -> tuple[bool, float, float]:
    """Thm. 3's condition (8) as printed: T_f(alpha) >= (delta + (N - 2) epsilon) / (delta + epsilon).

    Returns (holds, lhs, rhs). It does not suffice (module docstring); see
    :func:`sufficient_condition` and :func:`strict_condition_8`.
    """
    lhs = time_to_failure(alpha)
    rhs = (delta + (N - 2) * epsilon) / (delta + epsilon)
    return bool(lhs >= rhs), lhs, rhs


def strict_condition_8(alpha: float, delta: float, epsilon: float, N: int) -> tuple[bool, float, float]:
    """The left inequality of (48) solved for T_f: T_f(alpha) >= (delta + (N - 2) epsilon) / (delta - epsilon).

    It makes the first DCBF constraint (44)/(46) bind before the last one (45)/(47), which
    the proof of Thm. 3 uses as written. Sufficient, but stronger than needed
    (:func:`sufficient_condition`). Returns (holds, lhs, rhs); rhs = inf when epsilon = delta.
    """
    lhs = time_to_failure(alpha)
    rhs = math.inf if epsilon >= delta else (delta + (N - 2) * epsilon) / (delta - epsilon)
    return bool(lhs >= rhs), lhs, rhs


def _exact_tf(alpha: float) -> Fraction:
    return 1 / (1 - _q(alpha))


def _exact_k_delta(h0: float, delta: float, alpha: float) -> int:
    return _floor_fraction(_q(h0) / _q(delta) - _exact_tf(alpha))


def sufficient_condition(h0: float, delta: float, epsilon: float, N: int, alpha: float) -> tuple[bool, int, float, float]:
    """The weakest proven gate of Thm. 3: k_delta = 0 or T_f(alpha) delta >= epsilon (T_f(alpha) + N - 1).

    Proved in the module docstring. Evaluated exactly in rationals. Returns
    (holds, k_delta, T_f delta, epsilon (T_f + N - 1)).
    """
    h0, delta, epsilon, N = _feasibility_inputs(h0, delta, epsilon, N)
    a = _alpha(alpha, allow_zero=False)
    tf = _exact_tf(a)
    k_delta = _exact_k_delta(h0, delta, a)
    lhs, rhs = tf * _q(delta), _q(epsilon) * (tf + N - 1)
    return bool(k_delta == 0 or lhs >= rhs), k_delta, float(lhs), float(rhs)


Condition = Literal["corrected", "strict", "paper"]


def thm3_bound(h0: float, delta: float, epsilon: float, N: int, alpha: float, condition: Condition = "corrected") -> FeasibilityBound:
    """Thm. 3 (MPC+DCBF, alpha in (0, 1)): feasible for all k <= k_delta + k_epsilon.

    (9)  k_delta   = max{ floor(h0 / delta - T_f(alpha)), 0 }
    (10) k_epsilon = log_alpha( eps (T_f(alpha) + N - 1) / (h0 - k_delta delta) ) + 1

    ``bound`` and ``steps`` are set only when the chosen condition holds: ``"corrected"``
    (default, the weakest proven gate, :func:`sufficient_condition`), ``"strict"``
    (:func:`strict_condition_8`, the gate (48) needs as written) or ``"paper"`` ((8) as
    printed, which the module docstring shows to be insufficient). All three are always
    reported; k_delta and k_epsilon are always computed. ``steps`` is the exact floor of
    the bound (module note). For alpha = 0 use :func:`prop1_bound`.
    """
    h0, delta, epsilon, N = _feasibility_inputs(h0, delta, epsilon, N)
    if condition not in ("corrected", "strict", "paper"):
        raise InputError(f"condition must be 'corrected', 'strict' or 'paper', got {condition!r}")
    a = finite_real("alpha", alpha)
    if a == 0.0:
        raise InputError("thm3_bound needs alpha in (0, 1); alpha = 0 is the state constraint: use prop1_bound")
    a = _alpha(a, allow_zero=False)
    holds8, tf, rhs8 = condition_8(a, delta, epsilon, N)
    holds_s, _, rhs_s = strict_condition_8(a, delta, epsilon, N)
    holds_c, k_delta, _, _ = sufficient_condition(h0, delta, epsilon, N, a)
    # h0 - k_delta delta >= min(h0, T_f delta) > 0, so the log argument is positive.
    ratio = epsilon * (tf + N - 1) / (h0 - k_delta * delta)
    k_eps = math.log(ratio) / math.log(a) + 1.0
    valid = {"corrected": holds_c, "strict": holds_s, "paper": holds8}[condition]
    steps = None
    if valid:
        fa = _q(a)
        exact_ratio = _q(epsilon) * (_exact_tf(a) + N - 1) / (_q(h0) - k_delta * _q(delta))
        steps = max(k_delta + 1 + _max_exponent(fa, exact_ratio), 0)
    return FeasibilityBound(
        bound=k_delta + k_eps if valid else None, steps=steps,
        condition_8_holds=holds8, corrected_condition_holds=holds_c, strict_condition_holds=holds_s,
        condition_8_lhs=tf, condition_8_rhs=rhs8, strict_rhs=rhs_s, k_delta=k_delta, k_epsilon=k_eps,
    )


# ---------------------------------------------------------------------- Sec. IV, ISSf
def issf_margin(alpha: float, lipschitz_h: float, delta_bar: float) -> float:
    """Thm. 4: d = L_h * delta_bar * T_f(alpha), so C_d = {x : h(x) >= -d} (13) is invariant.

    ``lipschitz_h`` L_h [h per unit of state], ``delta_bar`` the disturbance bound
    ||d_k|| <= delta_bar [state units]; d has the unit of h.
    """
    L = _positive("lipschitz_h (L_h)", lipschitz_h, strict=False)
    db = _positive("delta_bar (disturbance bound)", delta_bar, strict=False)
    return L * db * time_to_failure(alpha)


def issf_trajectory_bound(h0: float, alpha: float, lipschitz_h: float, delta_bar: float, k: ArrayLike) -> Array | float:
    """Thm. 4: h(x_k) >= alpha^k h(x_0) - sum_{i=0}^{k-1} alpha^i L_h delta_bar, for k >= 0.

    The geometric sum is evaluated as written (no closed form), so alpha = 0 gives
    h(x_k) >= -L_h delta_bar for k >= 1 (0^0 = 1). ``k`` may be an integer array.
    """
    h0 = finite_real("h0", h0)
    a = _alpha(alpha)
    L = _positive("lipschitz_h (L_h)", lipschitz_h, strict=False)
    db = _positive("delta_bar (disturbance bound)", delta_bar, strict=False)
    kk = _steps(k)
    kmax = int(kk.max(initial=0))
    powers = a ** np.arange(kmax + 1, dtype=np.float64)  # alpha^0 .. alpha^kmax
    partial = np.concatenate([[0.0], np.cumsum(powers[:-1])])  # sum_{i<k} alpha^i
    out = powers[kk] * h0 - partial[kk] * L * db
    return float(out) if out.ndim == 0 else out


# ------------------------------------------------------------ Sec. VI, martingale bounds
def ville_bound(alpha: float, h0: float, B: float, K: ArrayLike) -> Array | float:
    """Thm. 5 (Ville), (23): P_u(K, x_0) <= 1 - alpha^K h(x_0) / B.

    Hypotheses: E[h(x_{k+1}) | F_k] >= alpha h(x_k) (22) for all k <= K and h(x) <= B for
    all x, B > 0. alpha = 0 gives the vacuous bound 1 for K >= 1 (Sec. VI-C).
    """
    a = _alpha(alpha)
    B = _positive("B (upper bound of h)", B)
    h0 = finite_real("h0", h0)
    if h0 > B:
        raise InputError(f"h0 = {h0!r} exceeds the bound B = {B!r}; Thm. 5 needs h(x) <= B (saturate h at B)")
    kk = _steps(K).astype(np.float64)
    if h0 <= 0.0:
        return _clip01(np.ones_like(kk))
    # 1 - alpha^K h0 / B = -expm1(K log(alpha) + log(h0 / B)): no cancellation when
    # alpha^K h0 / B is close to 1 (alpha near 1, h0 near B); log1p keeps log(alpha) exact.
    with np.errstate(divide="ignore", invalid="ignore"):
        log_alpha = math.log1p(a - 1.0) if a > 0.0 else -math.inf
        log_frac = np.where(kk > 0.0, kk * log_alpha, 0.0) + (math.log(h0) - math.log(B))
    return _clip01(-np.expm1(log_frac))


def freedman_bound(alpha: float, h0: float, delta_F: float, sigma_F: float, K: ArrayLike) -> Array | float:
    """Thm. 6 (Freedman), (26): P_u(K, x_0) <= (xi^2 / (lambda + xi^2))^(lambda + xi^2) e^lambda.

    lambda = alpha^K h(x_0) / delta_F, xi = sigma_F sqrt(K) / delta_F. Hypotheses: (22) for
    all k <= K, (24) E[h(x_k) | F_{k-1}] - h(x_k) <= delta_F and (25)
    Var(h(x_{k+1}) | F_k) <= sigma_F^2, delta_F, sigma_F > 0. alpha = 0 gives lambda = 0 and
    the vacuous bound 1 (Sec. VI-C). Evaluated in logs; xi = 0 (K = 0) gives 0 for h0 > 0;
    h0 < 0 (x_0 already unsafe, so P_u = 1 by Def. 4) gives 1.
    """
    a = _alpha(alpha)
    h0 = finite_real("h0", h0)
    dF = _positive("delta_F (one-step deviation bound (24))", delta_F)
    sF = _positive("sigma_F (conditional standard deviation bound (25))", sigma_F)
    kk = _steps(K).astype(np.float64)
    with np.errstate(over="ignore"):
        lam = (a**kk) * h0 / dF
        xi2 = (sF / dF) ** 2 * kk
    if h0 < 0.0:  # x_0 is already outside C: P_u = 1 (Def. 4)
        return _clip01(np.ones_like(lam))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r = np.where(xi2 > 0.0, lam / np.where(xi2 > 0.0, xi2, 1.0), 0.0)
        # log of (26) = lambda - (lambda + xi^2) log(1 + lambda / xi^2) = -xi^2 phi(lambda / xi^2)
        # with phi(r) = (1 + r) log1p(r) - r >= 0, summed as its series for small r (the
        # direct difference cancels: relative error ~1e-3 at xi^2 = 1e12 before).
        log_b = -xi2 * _bennett_phi(np.minimum(r, 1.0))
        # r > 1: no cancellation; logs of s and xi^2 separately so that r cannot overflow.
        s = lam + xi2
        log_b = np.where(r > 1.0, lam - s * (np.log(s) - np.log(xi2)), log_b)
    # xi = 0 (K = 0) < lambda: (0)^lambda e^lambda = 0; lambda = 0: 0^0 e^0 = 1 (log 0).
    log_b = np.where(xi2 == 0.0, np.where(lam > 0.0, -np.inf, 0.0), log_b)
    log_b = np.where(np.isinf(lam) & (lam > 0.0), -np.inf, log_b)  # lambda overflowed: bound 0
    if np.any(np.isnan(log_b)):
        raise InputError("freedman_bound: lambda and xi^2 overflow together; rescale h, delta_F and sigma_F")
    return _clip01(np.exp(log_b))


#: Below this r, phi(r) = (1 + r) log1p(r) - r is summed as sum_{n>=2} (-r)^n / (n (n - 1)).
_PHI_SERIES_MAX = 0.01


def _bennett_phi(r: Array) -> Array:
    """phi(r) = (1 + r) log(1 + r) - r for 0 <= r <= 1, to a few ulp (series below 0.01)."""
    r = np.asarray(r, dtype=np.float64)
    small = r < _PHI_SERIES_MAX
    rs = np.where(small, r, 0.0)
    series = np.zeros_like(rs)
    term = rs * rs
    for n in range(2, 12):  # r^12 / r^2 < 1e-20 for r < 0.01
        series += term / (n * (n - 1)) * (1.0 if n % 2 == 0 else -1.0)
        term = term * rs
    rl = np.where(small, 1.0, r)
    direct = (1.0 + rl) * np.log1p(rl) - rl
    return np.where(small, series, direct)


def concave_jensen_correction(lambda_max: float, cov_d: ArrayLike) -> float:
    """Prop. 2, case 2 (concave h with ||Hess h|| <= lambda_max): the margin (lambda_max / 2) tr(cov(d)).

    Enforcing h(F(x_k, u_k) + E[d | F_k]) - (lambda_max / 2) tr(cov(d)) >= alpha h(x_k) implies
    the expectation condition (30) E[h(F(x_k, u_k) + d) | F_k] >= alpha h(x_k). For convex h
    (case 1, (28)-(29)) no correction is needed (margin 0). ``cov_d`` is the (n, n)
    disturbance covariance [state units^2] (or a scalar variance for n = 1).
    """
    lam = _positive("lambda_max (bound on the Hessian norm of h)", lambda_max, strict=False)
    cov = np.atleast_2d(np.asarray(cov_d, dtype=np.float64))
    if cov.shape[0] != cov.shape[1] or not np.all(np.isfinite(cov)):
        raise InputError(f"cov_d must be a finite square covariance matrix, got shape {cov.shape}")
    if not np.allclose(cov, cov.T) or np.any(np.linalg.eigvalsh(0.5 * (cov + cov.T)) < -1e-12):
        raise InputError("cov_d must be symmetric positive semidefinite")
    return 0.5 * lam * float(np.trace(cov))


# --------------------------------------------------------------- Sec. VII-B, Cantelli
def cantelli_union_bound(epsilon: float, K: int, sigma_h: float, delta_C: float) -> float:
    """Thm. 8, (38): P{h(x_k) <= -delta_C for some k <= K} <= eps + (1 + K) sigma_h^2 / (sigma_h^2 + delta_C^2).

    ``epsilon`` bounds the belief exit probability P_u(K, x_hat_0); ``sigma_h`` is a standard
    deviation bound, Var(h(x_k) | G_k) <= sigma_h^2 (see the module note on the paper's
    wording); ``delta_C`` >= 0 the enlargement of C [unit of h]. Clipped to 1.
    """
    eps = finite_real("epsilon (belief exit probability bound)", epsilon)
    if not 0.0 <= eps <= 1.0:
        raise InputError(f"epsilon must be a probability in [0, 1], got {epsilon!r}")
    K = _horizon("K", K, minimum=0)
    s = _positive("sigma_h (std bound of h)", sigma_h)
    dc = _positive("delta_C", delta_C, strict=False)
    # (1 + K) s^2 / (s^2 + dc^2) written so that neither square can overflow
    return min(1.0, eps + (1 + K) / (1.0 + (dc / s) ** 2))
