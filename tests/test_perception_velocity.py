"""Velocity: Farnebäck flow on consecutive mask grids and the constant-velocity Kalman filter.

References are analytic: a disk translated at a known velocity, rasterised by supersampling.
"""

from __future__ import annotations

import numpy as np
import pytest

from _perception_synth import soft_disk_grid
from poisson_h import GridGeometry
from perception.velocity import ConstantVelocityKF, FlowVelocity, flow_displacement

GRID = GridGeometry((0.0, 0.0), 0.03, (120, 120))
DT = 1.0 / 60.0
R_BALL = 0.11


def _u8(m):
    return np.round(m * 255).astype(np.uint8)


@pytest.mark.parametrize("speed", [1.0, 3.0, 6.0])
@pytest.mark.parametrize("heading", [0.0, 2.0, -2.6])
def test_flow_velocity_within_10_percent_after_5_frames(speed, heading):
    v = speed * np.array([np.cos(heading), np.sin(heading)])
    p0 = np.array([1.7, 1.9])
    est = FlowVelocity(GRID.resolution, tau_s=0.05)
    for k in range(6):  # frame 0 .. 5: five flow measurements
        out = est.update(k * DT, _u8(soft_disk_grid(p0 + v * k * DT, R_BALL, GRID)))
    err = np.linalg.norm(out - v) / speed
    assert err <= 0.10, (out, v, err)


def test_flow_on_one_pair_matches_the_shift_in_cells():
    a = soft_disk_grid((1.0, 1.0), R_BALL, GRID)
    b = soft_disk_grid((1.06, 0.97), R_BALL, GRID)  # +2 cols, +1 row (y down)
    d = flow_displacement(_u8(a), _u8(b))
    np.testing.assert_allclose(d, [2.0, 1.0], atol=0.1)


def test_flow_of_an_empty_mask_is_none():
    z = np.zeros(GRID.shape, np.uint8)
    assert flow_displacement(z, z) is None
    assert flow_displacement(z, _u8(soft_disk_grid((1.0, 1.0), R_BALL, GRID))) is None


def _speed_steps(est, speeds):
    p = np.array([1.0, 1.8])
    xs = [p.copy()]
    for s in speeds:  # x speed per frame [m/s]
        p = p + [s * DT, 0.0]
        xs.append(p.copy())
    return [est.update(k * DT, _u8(soft_disk_grid(x, R_BALL, GRID))) for k, x in enumerate(xs)]


def test_lowpass_follows_the_first_order_law():
    """A small step in speed (below the restart threshold) decays with a = dt / (tau + dt)."""
    est = FlowVelocity(GRID.resolution, tau_s=0.05)
    vs = _speed_steps(est, [1.8] * 3 + [2.1] * 4)
    a = DT / (0.05 + DT)
    v3 = vs[3][0]
    expected = v3 + (1 - (1 - a) ** 4) * (2.1 - v3)
    assert abs(vs[7][0] - expected) < 0.03
    assert vs[7][0] < 2.1 - 0.05  # still lagging: the filter did not restart


def test_a_bounce_restarts_the_lowpass():
    """Speed reversal (a wall bounce): the estimate follows at once instead of lagging."""
    est = FlowVelocity(GRID.resolution, tau_s=0.05)
    vs = _speed_steps(est, [2.5] * 3 + [-2.0] * 3)
    assert abs(vs[-1][0] + 2.0) < 0.1


def test_kalman_restarts_on_a_bounce():
    kf = ConstantVelocityKF(accel_std=3.0, pos_std=0.003)
    p = np.array([1.0, 1.0])
    for k in range(10):
        kf.update(k * DT, p + [3.0 * k * DT, 0.0])
    turn = p + [3.0 * 9 * DT, 0.0]
    for k in range(1, 4):
        kf.update((9 + k) * DT, turn + [-2.0 * k * DT, 1.0 * k * DT])
    np.testing.assert_allclose(kf.velocity, [-2.0, 1.0], atol=0.15)


@pytest.mark.parametrize("speed", [1.0, 6.0])
def test_kalman_velocity_within_10_percent_after_5_frames(speed):
    rng = np.random.default_rng(3)
    v = speed * np.array([0.6, -0.8])
    kf = ConstantVelocityKF(accel_std=3.0, pos_std=0.003)
    for k in range(5):  # centroid noise 1 mm (1 sigma)
        kf.update(k * DT, np.array([2.0, 2.5]) + v * k * DT + rng.normal(0, 0.001, 2))
    assert np.linalg.norm(kf.velocity - v) / speed <= 0.10, kf.velocity
    np.testing.assert_allclose(kf.predict(5 * DT), np.array([2.0, 2.5]) + v * 5 * DT, atol=0.02)


def test_kalman_settles_on_a_constant_velocity_track():
    kf = ConstantVelocityKF(accel_std=1.0, pos_std=0.005)
    rng = np.random.default_rng(0)
    v = np.array([-2.0, 0.5])
    for k in range(60):
        kf.update(k * DT, v * k * DT + rng.normal(0, 0.005, 2))
    np.testing.assert_allclose(kf.velocity, v, atol=0.1)
    np.testing.assert_allclose(kf.position, v * 59 * DT, atol=0.01)


def test_weak_measurement_neither_restarts_nor_drags_the_kalman_filter():
    kf = ConstantVelocityKF(accel_std=3.0, pos_std=0.003)
    v = np.array([3.0, 0.0])
    for k in range(10):
        kf.update(k * DT, v * k * DT)
    kf.update(10 * DT, v * 10 * DT + [0.0, 0.05], pos_std=0.03)  # 5 cm off: a half-hidden blob
    assert np.linalg.norm(kf.velocity - v) < 0.5  # a restart would give 3 m/s sideways
    assert abs(kf.position[1]) < 0.02


def test_flow_skips_a_pair_beyond_its_range():
    """After 4 missed frames at 6 m/s (0.4 m = 13 cells) the pair is not measured."""
    est = FlowVelocity(GRID.resolution, tau_s=0.05)
    p = np.array([1.0, 1.8])
    for k in range(3):
        v = est.update(k * DT, _u8(soft_disk_grid(p + [6.0 * k * DT, 0.0], R_BALL, GRID)))
    after = est.update(7 * DT, _u8(soft_disk_grid(p + [6.0 * 7 * DT, 0.0], R_BALL, GRID)))
    np.testing.assert_allclose(after, v)
    nxt = est.update(8 * DT, _u8(soft_disk_grid(p + [6.0 * 8 * DT, 0.0], R_BALL, GRID)))
    assert abs(nxt[0] - 6.0) < 0.6
