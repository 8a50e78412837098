"""Online risk monitor: hand-computed bounds, hypothesis watching, degenerate alpha = 0."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from go2_safety.errors import InputError
from go2_safety.theory.risk import RiskMonitor


def test_bounds_for_the_next_K_steps_by_hand():
    mon = RiskMonitor(alpha=0.9, h_max=1.0, delta_F=0.1, sigma_F=0.05, horizon=4)
    r = mon.step(1.0)
    # Ville (23) with h0 = 1, B = 1: 1 - 0.9^j = 0.1, 0.19, 0.271, 0.3439 for j = 1..4
    np.testing.assert_allclose(r.ville, [0.1, 0.19, 0.271, 0.3439], rtol=1e-12)
    # Freedman (26) at j = 4: lambda = 0.6561 / 0.1 = 6.561, xi = 0.05 * 2 / 0.1 = 1
    f4 = (1.0 / 7.561) ** 7.561 * math.exp(6.561)
    assert r.freedman_K == pytest.approx(f4, rel=1e-10)
    assert r.ville_K == pytest.approx(0.3439) and r.best_K == pytest.approx(f4)
    assert (r.k, r.horizon, r.vacuous, r.h_saturated) == (0, 4, False, False)
    assert r.deviation is None and r.dcbf_residual_mean is None


def test_watches_deviation_and_dcbf_residual():
    mon = RiskMonitor(alpha=0.9, h_max=1.0, delta_F=0.1, sigma_F=0.05, horizon=3)
    mon.step(1.0, h_pred_next=0.95)
    r = mon.step(0.8, h_pred_next=0.75)
    # deviation (24): predicted 0.95 - realised 0.8 = 0.15 > delta_F = 0.1
    assert r.deviation == pytest.approx(0.15) and r.deviation_exceeded
    # residual of (22): h_1 - alpha h_0 = 0.8 - 0.9 = -0.1
    assert r.dcbf_residual_mean == pytest.approx(-0.1)
    r = mon.step(0.74)
    # deviations 0.15, 0.01: max 0.15, sample std = |0.15 - 0.01| / sqrt(2)
    assert not r.deviation_exceeded
    assert r.deviation_max == pytest.approx(0.15)
    assert r.deviation_std == pytest.approx(0.14 / math.sqrt(2))
    # residuals -0.1 and 0.74 - 0.72 = 0.02: mean -0.04
    assert r.dcbf_residual_mean == pytest.approx(-0.04)
    assert r.k == 2
    json.dumps(r.as_dict())  # loggable as is


def test_saturation_unsafe_state_and_alpha_zero():
    mon = RiskMonitor(alpha=0.9, h_max=1.0, delta_F=0.1, sigma_F=0.05, horizon=5)
    r = mon.step(3.0)
    assert r.h_saturated and r.ville_K == pytest.approx(1 - 0.9**5)  # Ville with h clipped to B = 1
    assert mon.step(-0.2).best_K == 1.0  # already outside C
    r0 = RiskMonitor(alpha=0.0, h_max=1.0, delta_F=0.1, sigma_F=0.05, horizon=5).step(0.9)
    assert r0.vacuous and r0.ville == (1.0,) * 5  # Sec. VI-C: alpha = 0 gives no guarantee


def test_bad_input():
    with pytest.raises(InputError, match="horizon"):
        RiskMonitor(0.9, 1.0, 0.1, 0.05, 0)
    with pytest.raises(InputError, match="alpha"):
        RiskMonitor(1.0, 1.0, 0.1, 0.05, 5)
    with pytest.raises(InputError, match="delta_F"):
        RiskMonitor(0.9, 1.0, 0.0, 0.05, 5)
    with pytest.raises(InputError, match="finite"):
        RiskMonitor(0.9, 1.0, 0.1, 0.05, 5).step(float("nan"))


def test_estimate_fits_the_planner_diagnostics_message():
    # The recording's go2_safety.PlannerDiagnostics JSON message carries the estimate as is.
    from go2_safety.recording.messages import check_json

    r = RiskMonitor(0.8, 1.0, 0.05, 0.02, 10).step(0.4, h_pred_next=0.35)
    msg = {"h": 0.4, "alpha": 0.8, "solve_time_s": 0.002, "status": "solved", "risk": r.as_dict()}
    check_json("/planner/diagnostics", "go2_safety.PlannerDiagnostics", msg)
    assert json.loads(json.dumps(msg))["risk"]["ville_K"] == pytest.approx(1 - 0.8**10 * 0.4)
