"""Ground-truth success test, against distances worked out by hand (the footprint's geometry: test_scene_footprint.py)."""

from __future__ import annotations

import pytest

from go2_safety.experiment.outcome import check_truth, region_margin
from go2_safety.experiment.trial_log import TrialLog, aggregate

L, W = 0.74, 0.37


def test_region_margin():
    region = (0.0, 0.0, 3.5, 3.5)
    assert region_margin((1.75, 2.75, 0.0), L, W, region) == pytest.approx(3.5 - 2.75 - 0.185)
    assert region_margin((0.3, 1.0, 0.0), L, W, region) == pytest.approx(0.3 - 0.37)  # nose past the left wall


def test_truth_check_and_log_summary():
    region = (0.0, 0.0, 3.5, 3.5)
    log = TrialLog("mpc-dcbf", 0)
    for k, ball_y in enumerate([1.0, 2.0, 2.5]):
        truth = check_truth(0.1 * k, (1.75, 2.75, 0.0), (1.75, ball_y), 0.11, L, W, region)
        log.append(t=0.1 * k, robot=(1.75, 2.75, 0.0), ball=(1.75, ball_y), h=0.5 - k * 0.3,
                   command=(0.0, 0.1 * k), status="solved", solve_ms=0.2, latency_ms=5.0, truth=truth)
    # Ball at y = 2.5: centre 0.25 m below the robot, body half-width 0.185, radius 0.11 -> overlap.
    assert log.failure == "collision" and log.failure_t == pytest.approx(0.2)
    s = log.summary()
    assert s["success"] is False and s["min_h"] == pytest.approx(-0.1)
    assert s["min_clearance_m"] == pytest.approx(0.25 - 0.185 - 0.11)
    assert s["t_first_avoid_s"] == pytest.approx(0.2)  # 0.2 m/s > 0.15 m/s threshold first at k = 2
    agg = aggregate([s, s | {"success": True, "failure": None}])
    assert agg["success_rate"] == 0.5 and agg["failures"] == {"collision": 1}


def test_min_h_ignores_steps_without_a_command():
    """Before the first command the log holds h = NaN (no field yet): min_h is over the rest."""
    region = (0.0, 0.0, 3.5, 3.5)
    log = TrialLog("mpc-dcbf", 0)
    for k, h in enumerate([float("nan"), 0.4, 0.25]):
        truth = check_truth(0.1 * k, (1.75, 2.75, 0.0), None, 0.11, L, W, region)
        log.append(t=0.1 * k, robot=(1.75, 2.75, 0.0), ball=None, h=h, command=(0.0, 0.0), status="solved",
                   solve_ms=0.2, latency_ms=5.0, truth=truth)
    assert log.summary()["min_h"] == pytest.approx(0.25)


def test_every_failure_kind_is_reported_with_its_time():
    """A planner failure (zero command) at 0.1 s, then the ball: both kinds, each at its first time;
    a solver failure before release (t < 0) does not count."""
    region = (0.0, 0.0, 3.5, 3.5)
    log = TrialLog("mpc", 0)
    for t, ball_y, status in [(-0.1, 1.0, "failed"), (0.0, 1.0, "solved"), (0.1, 1.5, "failed"),
                              (0.2, 2.5, "failed"), (0.3, 2.6, "solved")]:
        truth = check_truth(t, (1.75, 2.75, 0.0), (1.75, ball_y), 0.11, L, W, region)
        log.append(t=t, robot=(1.75, 2.75, 0.0), ball=(1.75, ball_y), h=0.1, command=(0.0, 0.0), status=status,
                   solve_ms=0.2, latency_ms=5.0, truth=truth)
    s = log.summary()
    assert s["failure_kinds"] == {"collision": pytest.approx(0.2), "solver failure": pytest.approx(0.1)}
    agg = aggregate([s, s | {"success": True, "failure": None, "failure_t": None, "failure_kinds": {}}])
    assert agg["trials_with_solver_failure"] == 1 and agg["median_failure_t"] == pytest.approx(0.2)
