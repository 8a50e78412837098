"""Scene physics: hand-derived rolling formulas, wall bounces, the closed-form reference, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from go2_safety.errors import ConfigError, InputError
from go2_safety.scene import AnalyticBall, ScenarioConfig, World, scenario_from_dict

G = 9.81


def test_default_scenario_is_the_papers():
    sc = ScenarioConfig()
    assert sc.robot_start == (1.75, 2.75)
    assert sc.ball.radius == 0.11
    assert sc.safe_region == (0.05, 0.05, 3.55, 3.55)  # = ArenaConfig default
    # thin shell: I = 2/3 m r^2 -> k = 1 / (1 + 2/3) = 0.6
    assert sc.ball.k == pytest.approx(0.6)
    # ramp 0.3 m over 0.6 m: sin = 1/sqrt(5), cos = 2/sqrt(5)
    a_hand = 0.6 * G * (1 / math.sqrt(5) - 0.03 * 2 / math.sqrt(5))
    assert sc.ramp_acceleration == pytest.approx(a_hand, rel=1e-12)
    assert sc.floor_deceleration == pytest.approx(0.6 * G * 0.03, rel=1e-12)


def _run_until(world: World, phase: str, dt: float = 1e-3, t_max: float = 5.0):
    prev = world.state()
    while world.t < t_max:
        st = world.step(dt)
        if st.ball_phase == phase:
            return prev, st
        prev = st
    raise AssertionError(f"phase {phase} not reached")


@pytest.mark.parametrize("speed", [1.0, 2.0, 3.5, 6.0])
def test_speed_at_ramp_foot_is_the_configured_one(speed):
    # slow speeds: released part way up at rest; fast ones: pushed at the top
    sc = scenario_from_dict({"foot_speed": speed, "rolling_friction": 0.0})
    assert (sc.release_speed == 0.0) == (speed**2 <= 2 * sc.ramp_acceleration * sc.ramp.slope_length)
    _, st = _run_until(World(sc), "floor")
    assert np.hypot(*st.ball_velocity[:2]) == pytest.approx(speed, abs=1e-9)
    assert st.ball_position[2] == pytest.approx(0.11)


def test_floor_rolling_matches_constant_deceleration_by_hand():
    sc = scenario_from_dict({"foot_speed": 2.0, "rolling_friction": 0.05, "release_time": 0.0})
    w = World(sc)
    _, first = _run_until(w, "floor")
    a = 0.6 * G * 0.05  # k g c_rr
    # back out the exact foot time and place from the first floor sample
    t_ramp = (math.sqrt(sc.release_speed**2 + 2 * sc.ramp_acceleration * sc.release_distance)
              - sc.release_speed) / sc.ramp_acceleration
    y_foot = 0.75 + 0.11 * math.sin(math.atan2(0.3, 0.6))  # foot + r sin(theta) along +y
    for _ in range(500):
        st = w.step(1e-3)
        tau = st.t - t_ramp
        y_hand = y_foot + 2.0 * tau - 0.5 * a * tau**2
        assert st.ball_position[1] == pytest.approx(y_hand, abs=1e-9)
        assert st.ball_position[0] == pytest.approx(1.75, abs=1e-12)
        assert st.ball_velocity[1] == pytest.approx(2.0 - a * tau, abs=1e-9)
    assert first.ball_phase == "floor"


def test_wall_bounce_scales_normal_velocity_by_restitution():
    sc = scenario_from_dict({"foot_speed": 4.0, "rolling_friction": 0.0, "wall_restitution": 0.6})
    w = World(sc)
    _run_until(w, "floor")
    y_wall = 3.55 - 0.11
    before = w.state()
    while True:
        st = w.step(1e-3)
        if st.ball_velocity[1] < 0:
            break
        before = st
        assert st.ball_position[1] <= y_wall + 1e-12
    assert before.ball_velocity[1] == pytest.approx(4.0, abs=1e-9)
    assert st.ball_velocity[1] == pytest.approx(-0.6 * 4.0, abs=1e-9)
    # exact contact time: the ball travels y_wall - y_foot at 4 m/s
    y_foot = 0.75 + 0.11 * math.sin(math.atan2(0.3, 0.6))
    t_contact = AnalyticBall(sc).t_foot + (y_wall - y_foot) / 4.0
    assert st.t - 1e-3 <= t_contact + 1e-12 and t_contact <= st.t + 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_world_matches_closed_form_reference(seed):
    sc = ScenarioConfig().sample(seed)
    ref = AnalyticBall(sc)
    w = World(sc)
    worst = 0.0
    for _ in range(int(4.0 * 60)):
        st = w.step(1 / 60)
        worst = max(worst, float(np.linalg.norm(st.ball_position - ref.position(st.t))))
        assert np.allclose(st.ball_velocity, ref.velocity(st.t), atol=1e-6)
    assert worst < 1e-6  # [m]


def test_sample_is_deterministic_and_in_range():
    base = ScenarioConfig()
    a, b, c = base.sample(7), base.sample(7), base.sample(8)
    assert a == b and a != c
    for seed in range(30):
        s = base.sample(seed)
        assert 1.0 <= s.foot_speed <= 6.0
        assert abs(s.ramp.heading - math.pi / 2) <= 0.15
        assert abs(s.launch_offset) <= 0.08


def test_robot_pose_is_set_externally_and_contact_reported():
    sc = ScenarioConfig()
    w = World(sc)
    w.set_robot_pose((1.75, 1.5, 0.0), (0.0, 0.5, 0.0))
    st = w.state()
    assert np.allclose(st.robot_pose, (1.75, 1.5, 0.0))
    # ball held at the ramp top (y ~ 0.2): clearance = (1.5 - 0.37/2) - y_ball - r, by hand
    y = st.ball_position[1]
    assert st.ball_robot_clearance == pytest.approx(1.5 - 0.185 - y - 0.11, abs=1e-12)
    w.set_robot_pose(tuple(st.ball_position[:2]) + (0.3,))
    assert w.state().contact


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan")])
def test_bad_dt_is_rejected(dt):
    with pytest.raises(InputError, match="dt"):
        World(ScenarioConfig()).step(dt)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"ramp": {"foot": [3.5, 0.75]}}, "ramp"),
        ({"foot_speed": 20.0}, "foot_speed"),
        ({"launch_offset": 0.3}, "launch_offset"),
        ({"robot_start": [5.0, 1.0]}, "robot_start"),
        ({"bal": {}}, "bal"),
    ],
)
def test_bad_scenario_names_the_field(data, field):
    with pytest.raises(ConfigError, match=field):
        scenario_from_dict(data, "test.yaml")


def test_shipped_scenario_file_is_the_default():
    from pathlib import Path

    from go2_safety.scene import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "configs/scenarios/dodgeball.yaml")
    assert sc.robot_start == (1.75, 2.75) and sc.foot_speed == 3.0
    assert sc.ramp.heading == pytest.approx(math.pi / 2, abs=1e-6)
