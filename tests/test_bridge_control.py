"""Streamer, watchdog and simulated dynamics without a network: analytic references."""

from __future__ import annotations

import math

import pytest

from bridge.codec import RobotState
from bridge.dynamics import Go2Dynamics
from bridge.requests import RequestFactory
from bridge.streamer import CommandStreamer, world_to_body
from bridge.watchdog import LinkHealth, Watchdog
from go2_safety.config.bridge import BridgeConfig, SimGo2Config

F = RequestFactory()


def test_world_to_body_rotation():
    # robot facing +y (yaw = pi/2): a world +y velocity is body forward, world +x is body right (-y)
    assert world_to_body(0.0, 1.0, math.pi / 2) == pytest.approx((1.0, 0.0), abs=1e-12)
    assert world_to_body(1.0, 0.0, math.pi / 2) == pytest.approx((0.0, -1.0), abs=1e-12)
    vx, vy = world_to_body(0.3, 0.4, 0.7)
    assert math.hypot(vx, vy) == pytest.approx(0.5)


def test_clamps_to_the_tighter_of_go2_and_config_limits():
    cfg = BridgeConfig(vx_limit=(-3.0, 5.0), vy_limit=(-0.5, 0.5), vyaw_limit=(-1.0, 1.0), accel_limit=1e6,
                       yaw_accel_limit=1e6)
    s = CommandStreamer(cfg)
    assert s.limits == {"vx": (-2.5, 3.8), "vy": (-0.5, 0.5), "vyaw": (-1.0, 1.0)}
    s.submit(10.0, -10.0, 0.0, vyaw=5.0)
    assert s.body_command(0.01, 0.0) == pytest.approx((3.8, -0.5, 1.0))
    s.submit(-10.0, 10.0, 0.0, vyaw=-5.0)
    assert s.body_command(0.02, 0.0) == pytest.approx((-2.5, 0.5, -1.0))


def test_acceleration_limit_ramps_the_command():
    cfg = BridgeConfig(accel_limit=2.0, rate_hz=100.0)
    s = CommandStreamer(cfg)
    s.submit(1.0, 0.0, 0.0)
    out = [s.body_command(0.01 * (k + 1), 0.0)[0] for k in range(60)]
    steps = [b - a for a, b in zip([0.0] + out, out)]
    assert max(steps) == pytest.approx(2.0 * 0.01)          # a_max * dt per tick
    assert out[49] == pytest.approx(1.0) and out[-1] == pytest.approx(1.0)  # reached after 1.0 / 2.0 s
    assert out[10] == pytest.approx(0.22)


def test_non_finite_command_is_rejected_and_faults_until_a_good_one():
    s = CommandStreamer(BridgeConfig())
    assert s.submit(0.1, 0.0, 0.0)
    assert not s.submit(math.nan, 0.0, 0.0)
    assert "non-finite" in s.fault and s.latest.vx == 0.1
    assert not s.submit(0.0, math.inf, 0.0)
    assert s.submit(0.2, 0.0, 1.0)
    assert s.fault is None


def _health(**kw):
    base = dict(now=10.0, command_age=0.05, command_fault=None,
                state=RobotState(9.99, 0, 0, 0, 0, 0, 0), state_rx_time=9.99,
                peer_connected=True, peer_ever_connected=True)
    base.update(kw)
    return LinkHealth(**base)


@pytest.mark.parametrize("kw, kind", [
    ({}, None),
    ({"command_age": 0.21}, "stale_command"),
    ({"command_age": math.inf}, "no_command"),
    ({"state_rx_time": 9.7}, "stale_state"),
    ({"state": None, "state_rx_time": None}, "no_state"),
    ({"state": RobotState(0, math.nan, 0, 0, 0, 0, 0)}, "nonfinite_state"),
    ({"command_fault": "non-finite planner command"}, "nonfinite_command"),
    ({"peer_connected": False}, "lost_peer"),
    ({"peer_connected": False, "peer_ever_connected": False}, "no_peer"),
    ({"estop_reason": "e-stop pressed", "operator_reason": "x", "command_age": 9.0}, "estop"),
    ({"operator_reason": "shutdown"}, "operator"),
])
def test_watchdog_rules(kw, kind):
    r = Watchdog(BridgeConfig(stale_s=0.2, state_stale_s=0.2)).check(_health(**kw))
    assert (None if r is None else r.kind) == kind


# --- simulated dynamics -----------------------------------------------------------------------------

def test_first_order_lag_with_latency_matches_the_analytic_response():
    cfg = SimGo2Config(lag_s=0.15, latency_s=0.02, accel_limit=100.0)
    d = Go2Dynamics(cfg, t0=0.0, pose=(0.0, 0.0, 0.0))
    d.receive(F.move(0.8, 0.0, 0.0), 0.0)
    for k in range(1, 61):
        d.advance(1 / 60)
        t = k / 60
        ref = 0.8 * (1 - math.exp(-max(0.0, t - 0.02) / 0.15))
        assert d.truth().vx == pytest.approx(ref, abs=1e-9)
    # position: integral of the response, x(t) = 0.8 (s - tau (1 - e^{-s/tau})), s = t - latency
    s = 1.0 - 0.02
    assert d.truth().x == pytest.approx(0.8 * (s - 0.15 * (1 - math.exp(-s / 0.15))), abs=1e-5)


def test_acceleration_bound_binds():
    cfg = SimGo2Config(lag_s=0.15, latency_s=0.0, accel_limit=1.0)
    d = Go2Dynamics(cfg, t0=0.0, pose=(0.0, 0.0, 0.0))
    d.receive(F.move(2.0, 0.0, 0.0), 0.0)
    d.advance(0.5)
    assert d.truth().vx == pytest.approx(0.5, abs=1e-9)   # a_max * t while the lag would ask for more


def test_move_hold_expires_after_one_second_and_stopmove_zeroes():
    cfg = SimGo2Config(latency_s=0.0, hold_s=1.0)
    d = Go2Dynamics(cfg, t0=0.0)
    d.receive(F.move(0.5, 0.0, 0.0), 0.0)
    d.advance(0.999)
    assert d.truth().cmd_vx == 0.5
    d.advance(0.002)
    assert d.truth().cmd_vx == 0.0
    d.receive(F.move(0.5, 0.0, 0.0), d.t)
    d.advance(0.1)
    d.receive(F.stop_move(), d.t)
    d.advance(0.001)
    assert d.truth().cmd_vx == 0.0


def test_damp_stops_at_once_and_ignores_move_until_stand_up():
    d = Go2Dynamics(SimGo2Config(latency_s=0.0), t0=0.0)
    d.receive(F.move(0.5, 0.0, 0.0), 0.0)
    d.advance(0.5)
    d.receive(F.damp(), d.t)
    d.advance(0.001)
    tr = d.truth()
    assert tr.damped and tr.vx == 0.0 and d.robot_state().error_code == 1001
    d.receive(F.move(0.5, 0.0, 0.0), d.t)
    d.advance(0.1)
    assert d.truth().cmd_vx == 0.0
    d.receive(F.recovery_stand(), d.t)
    d.receive(F.move(0.5, 0.0, 0.0), d.t)
    d.advance(0.1)
    assert d.truth().cmd_vx == 0.5 and not d.truth().damped


def test_body_command_moves_the_robot_along_its_heading():
    d = Go2Dynamics(SimGo2Config(latency_s=0.0, accel_limit=100.0), t0=0.0, pose=(0.0, 0.0, math.pi / 2))
    d.receive(F.move(0.4, 0.0, 0.0), 0.0)
    d.advance(0.99)  # within the 1 s Move hold
    tr = d.truth()
    s = 0.99
    assert (tr.vx, tr.vy) == pytest.approx((0.0, 0.4 * (1 - math.exp(-s / 0.15))), abs=1e-9)
    assert tr.x == pytest.approx(0.0, abs=1e-9)
    assert tr.y == pytest.approx(0.4 * (s - 0.15 * (1 - math.exp(-s / 0.15))), abs=1e-9)


def test_yaw_rate_integrates():
    d = Go2Dynamics(SimGo2Config(latency_s=0.0, lag_s=0.05, yaw_accel_limit=100.0), t0=0.0, pose=(0, 0, 0))
    d.receive(F.move(0.0, 0.0, 1.0), 0.0)
    d.advance(0.9)
    # yaw(t) = t - tau (1 - e^{-t/tau}) for a unit step in yaw rate
    assert d.truth().yaw == pytest.approx(0.9 - 0.05 * (1 - math.exp(-0.9 / 0.05)), abs=1e-6)
