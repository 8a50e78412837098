"""Online risk monitor: K-step exit-probability bounds (Thms. 5-6) from the current safety.

At each control step k the monitor takes h_k = h(x_k) and returns, for j = 1..K, upper
bounds on P{h(x_{k+i}) < 0 for some i <= j | F_k}: Ville's (23) with h_0 := h_k and
Freedman's (26) with lambda = alpha^j h_k / delta_F, xi = sigma_F sqrt(j) / delta_F. Both
restart at every step (the supermartingale argument holds from any start time), so the
numbers are "risk of leaving C within the next j steps, given where we are now".

The bounds hold under the hypotheses of Thms. 5-6, which the monitor cannot prove but can
watch: pass the planner's one-step prediction ``h_pred_next`` = h(xi_1) (the model's
estimate of E[h(x_{k+1}) | F_k]) and at the next step the monitor records the deviation
(24) e_{k+1} = h_pred - h_{k+1}; ``deviation_exceeded`` flags e > delta_F (Freedman's
hypothesis (24) is then violated on this sample), and the running residual mean of
h_{k+1} - alpha h_k estimates E[.] >= 0 of (22). h above ``h_max`` is saturated to B =
``h_max`` (Thm. 5 needs h <= B; Sec. VI-B suggests saturation) and flagged.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from go2_safety.errors import InputError
from go2_safety.theory.bounds import finite_real, freedman_bound, ville_bound

__all__ = ["RiskEstimate", "RiskMonitor"]


@dataclass(frozen=True)
class RiskEstimate:
    """One step of the monitor. Probabilities are dimensionless; h, deviations in h's unit.

    ``ville[j-1]`` / ``freedman[j-1]`` bound the exit probability within the next j steps,
    j = 1..horizon; ``ville_K`` / ``freedman_K`` are the j = horizon entries and
    ``best_K`` their minimum. ``vacuous`` is True when both are 1 (e.g. alpha = 0).
    """

    k: int
    h: float
    horizon: int
    ville: tuple[float, ...]
    freedman: tuple[float, ...]
    ville_K: float
    freedman_K: float
    best_K: float
    vacuous: bool
    h_saturated: bool
    deviation: float | None
    deviation_max: float | None
    deviation_std: float | None
    deviation_exceeded: bool
    dcbf_residual_mean: float | None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping for the planner's diagnostics."""
        return asdict(self)


class RiskMonitor:
    """``step(h, h_pred_next)`` once per control step; see the module docstring.

    alpha in [0, 1): the DCBF decay the planner enforces; h_max > 0 [unit of h]: the bound B
    of Thm. 5; delta_F > 0, sigma_F > 0 [unit of h]: the assumed one-step deviation bound
    (24) and conditional standard deviation bound (25); horizon K >= 1 [steps].
    """

    def __init__(self, alpha: float, h_max: float, delta_F: float, sigma_F: float, horizon: int) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise InputError(f"horizon must be an integer >= 1 [steps], got {horizon!r}")
        # Validate every parameter once through the bound functions themselves.
        ville_bound(alpha, 0.0, h_max, 1)
        freedman_bound(alpha, 0.0, delta_F, sigma_F, 1)
        self.alpha, self.h_max = float(alpha), float(h_max)
        self.delta_F, self.sigma_F = float(delta_F), float(sigma_F)
        self.horizon = int(horizon)
        self._steps = np.arange(1, self.horizon + 1)
        self.reset()

    def reset(self) -> None:
        """Forget the history (deviation and residual statistics)."""
        self._k = 0
        self._pred: float | None = None
        self._h_prev: float | None = None
        self._n_dev = 0
        self._dev_mean = 0.0
        self._dev_m2 = 0.0
        self._dev_max = -math.inf
        self._n_res = 0
        self._res_sum = 0.0

    def step(self, h: float, h_pred_next: float | None = None) -> RiskEstimate:
        """Bounds for the next ``horizon`` steps from h = h(x_k); ``h_pred_next`` = planner's h(xi_1)."""
        h = finite_real("h", h, "treat a missing safety value as unsafe and stop")
        if h_pred_next is not None and not math.isfinite(float(h_pred_next)):
            raise InputError(f"h_pred_next must be finite or None, got {h_pred_next!r}")

        deviation = None
        if self._pred is not None:
            deviation = self._pred - h
            self._n_dev += 1
            delta = deviation - self._dev_mean
            self._dev_mean += delta / self._n_dev
            self._dev_m2 += delta * (deviation - self._dev_mean)
            self._dev_max = max(self._dev_max, deviation)
        if self._h_prev is not None:
            self._n_res += 1
            self._res_sum += h - self.alpha * self._h_prev

        h_b = min(h, self.h_max)
        ville = np.atleast_1d(ville_bound(self.alpha, h_b, self.h_max, self._steps))
        freedman = np.atleast_1d(freedman_bound(self.alpha, h, self.delta_F, self.sigma_F, self._steps))
        vK, fK = float(ville[-1]), float(freedman[-1])
        out = RiskEstimate(
            k=self._k,
            h=h,
            horizon=self.horizon,
            ville=tuple(float(v) for v in ville),
            freedman=tuple(float(v) for v in freedman),
            ville_K=vK,
            freedman_K=fK,
            best_K=min(vK, fK),
            vacuous=bool(vK >= 1.0 and fK >= 1.0),
            h_saturated=h > self.h_max,
            deviation=deviation,
            deviation_max=self._dev_max if self._n_dev else None,
            deviation_std=math.sqrt(self._dev_m2 / (self._n_dev - 1)) if self._n_dev > 1 else None,
            deviation_exceeded=deviation is not None and deviation > self.delta_F,
            dcbf_residual_mean=self._res_sum / self._n_res if self._n_res else None,
        )
        self._k += 1
        self._pred = None if h_pred_next is None else float(h_pred_next)
        self._h_prev = h
        return out
