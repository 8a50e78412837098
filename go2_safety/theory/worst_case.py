"""The worst-case closed loop of the proofs of Prop. 1 and Thm. 3 (Appx. A and B), simulated.

The abstraction of Sec. III-C: a scalar safety value h that each applied input decrements
by zeta in [epsilon, delta] (assumptions (5)-(6)). The FTOCP(+DCBF) at safety h plans
decrements zeta_0..zeta_{N-1} in [epsilon, delta] subject to

    h_{i+1} >= alpha h_i,  i = 0..N-1,   h_0 = h,  h_{i+1} = h_i - zeta_i,

(alpha = 0 is the state constraint h_{i+1} >= 0 of Prop. 1). Since h_i decreases along any
plan, the all-epsilon plan is the most feasible one and its last constraint is the tightest:
the FTOCP is feasible iff  epsilon <= (1 - alpha)(h - (N - 1) epsilon), i.e.
h >= epsilon (T_f(alpha) + N - 1)  ((49) with the proof's worst case).

The adversarial closed loop applies the largest first decrement that keeps the rest of the
plan feasible:

    zeta_0 = min{ delta, (1 - alpha) h, h - (N - 2) epsilon - epsilon T_f(alpha) }

(the last term only for N >= 2: the remaining N - 1 all-epsilon steps must stay feasible).
This is the "decreases safety as much as possible at each step" sequence of both proofs:
-delta until the first DCBF constraint binds (k_delta steps), then (alpha - 1) h_k. It is
the worst case over all admissible closed loops because the feasibility test is monotone in
h and the lowest reachable next value h - zeta_0 = max{h - delta, alpha h, c} (c constant)
is non-decreasing in h, so a lower h never allows more feasible steps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from go2_safety.errors import InputError
from go2_safety.theory.bounds import time_to_failure

__all__ = ["feasible", "max_first_decrement", "worst_case_feasible_steps"]


def feasible(h: float, epsilon: float, N: int, alpha: float) -> bool:
    """Whether the abstract FTOCP(+DCBF) has a plan at safety h: h >= eps (T_f + N - 1)."""
    tf = time_to_failure(alpha)
    # Tolerance in units of h against rounding of exact boundary cases.
    return bool(h >= epsilon * (tf + N - 1) - 1e-12 * max(1.0, abs(h)))


def max_first_decrement(h: float, delta: float, epsilon: float, N: int, alpha: float) -> float:
    """The largest zeta_0 in [epsilon, delta] of a feasible plan at safety h (call when feasible)."""
    tf = time_to_failure(alpha)
    z = min(delta, (1.0 - alpha) * h)
    if N >= 2:
        z = min(z, h - (N - 2) * epsilon - epsilon * tf)
    return max(z, epsilon)


def worst_case_feasible_steps(
    h0: float,
    delta: float,
    epsilon: float,
    N: int,
    alpha: float,
    rng: np.random.Generator | None = None,
    max_steps: int = 1_000_000,
) -> tuple[int, NDArray[np.float64]]:
    """Simulate the closed loop until the FTOCP(+DCBF) is first infeasible.

    Returns (number of feasible solves, h at each feasible solve, shape (steps,)). With
    ``rng`` the applied decrement is drawn uniformly from the admissible [epsilon, zeta_0]
    instead of the worst case zeta_0 (an arbitrary admissible controller, for tests).
    """
    if not (delta >= epsilon > 0.0 and h0 > 0.0 and N >= 1 and 0.0 <= alpha < 1.0):
        raise InputError(
            f"need h0 > 0, delta >= epsilon > 0, N >= 1, alpha in [0, 1); got h0={h0}, "
            f"delta={delta}, epsilon={epsilon}, N={N}, alpha={alpha}"
        )
    hs: list[float] = []
    h = float(h0)
    while feasible(h, epsilon, N, alpha):
        if len(hs) >= max_steps:
            raise InputError(f"still feasible after max_steps={max_steps}; raise max_steps")
        hs.append(h)
        z = max_first_decrement(h, delta, epsilon, N, alpha)
        if rng is not None:
            z = float(rng.uniform(epsilon, z))
        h -= z
    return len(hs), np.asarray(hs)
