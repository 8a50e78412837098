"""Pose sources other than NatNet: ArUco on rendered frames, registered odometry, the tracker,
the watchdog's stale-pose stop, and the world -> body rotation by the arena yaw."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from go2_safety.config import load_config
from go2_safety.errors import ConfigError
from go2_safety.pose.odometry import DriftMonitor, Registration, fit_points, fit_pose, load_registration
from go2_safety.pose.types import PoseSample, PoseTracker

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def config():
    return load_config(ROOT / "configs" / "sim.yaml")


# --- ArUco -----------------------------------------------------------------------------------
def test_aruco_pose_on_rendered_frames(config):
    """The marker drawn on the robot's back is found and mapped at its height to the true pose."""
    from go2_safety.pose.aruco import ArucoPoseSource
    from go2_safety.scene import OverheadCamera, SceneRenderer, World, load_scenario
    from go2_safety.scene.renderer import RobotMarker

    sc = load_scenario(ROOT / "configs" / "scenarios" / "dodgeball.yaml")
    cam = OverheadCamera.from_config(config.camera)
    renderer = SceneRenderer(sc, cam, config.camera.jpeg_quality, robot_marker=RobotMarker.from_config(config.pose.aruco))
    world = World(sc)
    src = ArucoPoseSource(config)
    rng = np.random.default_rng(4)
    pos_err, yaw_err = [], []
    for k in range(12):
        pose = (rng.uniform(0.7, 2.9), rng.uniform(0.7, 2.9), rng.uniform(-math.pi, math.pi))
        world.set_robot_pose(pose, (0.0, 0.0, 0.0))
        frame = renderer.render(world.state())
        s = src.on_frame(0.5 + k / 60, frame.jpeg)
        assert s is not None, f"marker not found at {pose}"
        assert s.stamp == 0.5 + k / 60 and s.source == "aruco"  # stamped with its frame
        pos_err.append(math.hypot(s.x - pose[0], s.y - pose[1]))
        yaw_err.append(abs(math.remainder(s.yaw - pose[2], math.tau)))
    # 7.8 mm per pixel at the marker's height: a few mm from sub-pixel corners; a floor-plane
    # map (height 0) would be off by up to 0.4 / 3.2 of the distance to the camera axis
    assert max(pos_err) < 0.01, pos_err
    assert max(yaw_err) < 0.05, yaw_err
    # the same frames without the marker give no pose
    plain = SceneRenderer(sc, cam, config.camera.jpeg_quality)
    assert src.on_frame(1.0, plain.render(world.state()).jpeg) is None


def test_aruco_pose_needs_the_marker_height_not_the_floor(config):
    """Mapping the corners on the floor plane instead of the marker's plane misplaces the robot."""
    from go2_safety.pose.aruco import ArucoPoseSource
    from go2_safety.scene import OverheadCamera, SceneRenderer, World, load_scenario
    from go2_safety.scene.renderer import RobotMarker

    sc = load_scenario(ROOT / "configs" / "scenarios" / "dodgeball.yaml")
    cam = OverheadCamera.from_config(config.camera)
    renderer = SceneRenderer(sc, cam, 90, robot_marker=RobotMarker.from_config(config.pose.aruco))
    world = World(sc)
    pose = (3.0, 3.0, 0.3)
    world.set_robot_pose(pose, (0.0, 0.0, 0.0))
    jpeg = renderer.render(world.state()).jpeg
    floor_cfg = config.replace(pose=config.pose.replace(
        aruco=config.pose.aruco.replace(height_m=0.0, size_m=0.22 * 3.2 / 2.8)))
    s_ok, s_floor = ArucoPoseSource(config).on_frame(0.0, jpeg), ArucoPoseSource(floor_cfg).on_frame(0.0, jpeg)
    cx, cy = config.camera.mount_xy
    expected_shift = math.hypot(pose[0] - cx, pose[1] - cy) * 0.4 / (3.2 - 0.4)  # parallax of a 0.4 m high point
    assert math.hypot(s_ok.x - pose[0], s_ok.y - pose[1]) < 0.01
    assert math.hypot(s_floor.x - pose[0], s_floor.y - pose[1]) == pytest.approx(expected_shift, rel=0.1)


# --- odometry ---------------------------------------------------------------------------------
def test_registration_fit_recovers_a_known_transform():
    true = Registration(0.8, -0.4, 0.5)
    odom = np.array([[0.0, 0.0], [1.5, 0.2], [0.3, 1.8], [-1.0, 0.9]])
    arena = np.array([true.apply(x, y, 0.0)[:2] for x, y in odom])
    reg = fit_points(odom, arena + np.random.default_rng(0).normal(0, 1e-4, arena.shape))
    assert (reg.x, reg.y, reg.yaw) == pytest.approx((0.8, -0.4, 0.5), abs=1e-3)
    assert reg.residual_m < 3e-4 and reg.points == 4
    one = fit_pose((1.0, 0.5, 0.2), true.apply(1.0, 0.5, 0.2))
    assert (one.x, one.y, one.yaw) == pytest.approx((0.8, -0.4, 0.5), abs=1e-12)


def test_odometry_refused_without_registration(tmp_path):
    with pytest.raises(ConfigError, match="no odom -> arena registration") as err:
        load_registration("")
    assert "calibrate-robot" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="does not exist"):
        load_registration(str(tmp_path / "missing.yaml"))
    f = tmp_path / "reg.yaml"
    f.write_text(Registration(1.0, 2.0, 0.3, 0.01, "points", 3).to_yaml())
    reg = load_registration(str(f))
    assert (reg.x, reg.y, reg.yaw, reg.points) == (1.0, 2.0, 0.3, 3)


def test_cli_odometry_without_registration_exits_with_one_line(capsys):
    from go2_safety.cli import main

    rc = main(["experiment", "dodgeball", "--controller", "mpc-dcbf", "--trials", "1", "--pose-source", "odometry",
               "--no-record", "--out", "/nonexistent/never-written"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "registration" in err[0], err


def test_drift_monitor_warns_once_per_period(caplog):
    mon = DriftMonitor(0.1, every_s=5.0)
    a = PoseSample(0.0, 1.0, 1.0, 0.0, "odometry")
    assert mon.check(0.0, a, PoseSample(0.0, 1.05, 1.0, 0.0, "natnet")) == pytest.approx(0.05)
    assert mon.warnings == 0
    for t in (1.0, 2.0, 7.0):
        mon.check(t, a, PoseSample(t, 1.3, 1.0, 0.0, "natnet"))
    assert mon.warnings == 2 and mon.worst_m == pytest.approx(0.3)
    assert "drift" in caplog.text


# --- tracker -----------------------------------------------------------------------------------
def test_polled_sources_read_on_demand_and_extrapolate():
    """Truth and registered odometry are read when asked: pose at the sample's stamp, then
    extrapolated with the sample's velocity (odometry's: rotated into the arena by the registration)."""
    from bridge.codec import RobotState
    from go2_safety.pose.odometry import OdometryPoseSource
    from go2_safety.pose.sources import TruthPoseSource

    truth = TruthPoseSource(lambda: (2.0, 0.5, 0.6, 0.1)).start()
    p = truth.pose_at(2.0)
    assert (p.stamp, p.x, p.y, p.yaw, p.source) == (2.0, 0.5, 0.6, 0.1, "truth")

    class Link:  # what OdometryPoseSource reads of a Go2Link: the newest state and its receipt time
        state = None

        def latest_state_stamped(self):
            return (self.state, None if self.state is None else 5.0)

    link = Link()
    odo = OdometryPoseSource(link, Registration(1.0, 2.0, math.pi / 2))
    assert odo.pose_at(5.0) is None  # no state yet
    link.state = RobotState(stamp=0.0, x=1.0, y=0.0, yaw=0.0, vx=0.4, vy=0.0, yaw_speed=0.0)
    p = odo.pose_at(5.05)  # odometry (1, 0) is arena (1, 3) after a quarter turn; vx 0.4 becomes vy 0.4
    assert (p.x, p.y, p.yaw) == pytest.approx((1.0, 3.0 + 0.4 * 0.05, math.pi / 2))


def test_tracker_extrapolates_constant_velocity_exactly():
    tr = PoseTracker(max_extrapolation_s=0.1)
    for k in range(3):
        t = 0.01 * k
        assert tr.update(PoseSample(t, 1.0 + 0.8 * t, 2.0 - 0.3 * t, 0.1 + 2.0 * t))
    p = tr.at(0.02 + 0.05)
    assert (p.x, p.y, p.yaw) == pytest.approx((1.0 + 0.8 * 0.07, 2.0 - 0.3 * 0.07, 0.1 + 2.0 * 0.07), abs=1e-12)
    capped = tr.at(10.0)  # never beyond max_extrapolation_s
    assert capped.stamp == pytest.approx(0.12) and capped.x == pytest.approx(1.0 + 0.8 * 0.12)
    assert not tr.update(PoseSample(0.0, 9.0, 9.0, 0.0))  # older than the newest: ignored
    assert not tr.update(PoseSample(0.5, float("nan"), 9.0, 0.0))
    assert tr.age(0.05) == pytest.approx(0.03)


# --- watchdog and link -----------------------------------------------------------------------------
def test_watchdog_stops_on_missing_or_stale_pose(config):
    from bridge.codec import RobotState
    from bridge.watchdog import LinkHealth, Watchdog

    wd = Watchdog(config.bridge)
    state = RobotState(0.0, 0, 0, 0, 0, 0, 0)
    base = dict(now=10.0, command_age=0.01, command_fault=None, state=state, state_rx_time=9.99,
                peer_connected=True, peer_ever_connected=True)
    assert wd.check(LinkHealth(**base)) is None  # no pose source attached: as before
    assert wd.check(LinkHealth(**base, pose_stamp=None, pose_stale_s=0.1)).kind == "no_pose"
    assert wd.check(LinkHealth(**base, pose_stamp=9.95, pose_stale_s=0.1)) is None
    stale = wd.check(LinkHealth(**base, pose_stamp=9.85, pose_stale_s=0.1))
    assert stale.kind == "stale_pose" and "pose.stale_s = 0.1" in stale.message


@pytest.mark.network
def test_commands_are_rotated_by_the_arena_yaw_not_the_odometry_yaw(config):
    """The simulated odometry frame is rotated 0.5 rad: a world +x command must move the robot along
    arena +x when the link rotates by the arena yaw (pose provider), and stop when the pose goes stale."""
    from bridge import Go2Link, Lockstep, ManualClock, SimGo2
    from go2_safety.experiment.dodgeball import loopback_endpoint

    ep = loopback_endpoint()
    bcfg = config.bridge.replace(listen=(), connect=(ep,))
    assert bcfg.sim.odom_origin[2] != 0.0
    clock = ManualClock(0.0)
    with SimGo2(bcfg, endpoint=ep, clock=clock, initial_pose=(1.5, 1.5, 0.9)) as sim, \
            Go2Link(bcfg, clock=clock, connect=(ep,)) as link:
        lock = Lockstep(link, sim, clock, timeout=5.0)
        lock.wait_connected()
        stamp = {"t": 0.0}
        link.set_pose_provider(lambda now: (stamp["t"], sim.truth().yaw), 0.1)
        for _ in range(60):
            stamp["t"] = clock.now()
            link.submit(0.5, 0.0, stamp=clock.now())
            lock.step(1 / 60)
        tr = sim.truth()
        assert tr.vx == pytest.approx(0.5, abs=0.02) and abs(tr.vy) < 0.02
        state = link.latest_state()
        assert state.yaw == pytest.approx(0.9 - bcfg.sim.odom_origin[2], abs=1e-6)  # odometry, not arena
        for _ in range(10):  # the pose stops updating: stale after 0.1 s
            link.submit(0.5, 0.0, stamp=clock.now())
            lock.step(1 / 60)
        assert link.stop_reason is not None and link.stop_reason.kind == "stale_pose"


@pytest.mark.network
def test_zenoh_pose_source_receives_stamped_poses(config):
    import zenoh

    from bridge.clock import ManualClock, wait_for
    from go2_safety.experiment.dodgeball import loopback_endpoint
    from go2_safety.pose.sources import open_pose_source
    from go2_safety.pose.zenoh_source import encode_pose
    from _bridge_testkit import peer_config

    ep = loopback_endpoint()
    cfg = config.replace(pose=config.pose.replace(
        source="zenoh", zenoh=config.pose.zenoh.replace(listen=(ep,))))
    src = open_pose_source(cfg, ManualClock(3.0)).start()
    pub_session = zenoh.open(peer_config(connect=(ep,)))
    try:
        pub = pub_session.declare_publisher(cfg.pose.zenoh.key)
        assert wait_for(lambda: pub.matching_status.matching, 10.0)
        pub.put(b"{not json")
        pub.put(b'{"x": 1, "y": 2, "yaw": 0.1, "frame": "odom"}')
        pub.put(encode_pose(PoseSample(2.5, 1.0, 2.0, 0.25, vx=0.2, vy=0.0, yaw_rate=0.0)))
        assert src.tracker.wait_count(1, 10.0)
        p = src.pose_at(2.55)  # extrapolated with the message's own velocity
        assert (p.x, p.y, p.yaw) == pytest.approx((1.01, 2.0, 0.25), abs=1e-9)
        assert src.tracker.latest().stamp == 2.5 and src.malformed == 2
        pub.put(b'{"x": 0.5, "y": 0.5, "yaw": 0.0}')  # no stamp: stamped on receipt
        assert src.tracker.wait_count(2, 10.0)
        assert src.tracker.latest().stamp == 3.0
    finally:
        src.close()
        pub_session.close()


@pytest.mark.network
def test_calibrate_robot_points_registers_the_simulated_odometry(config, tmp_path):
    """The simulated Go2's odometry frame sits at odom_origin in the arena; placing the robot at three
    known points (the 'operator' teleports it when Enter is read) recovers that transform, and the
    odometry source with it reproduces the arena pose."""
    import io

    from bridge import SimGo2
    from bridge.clock import wait_for
    from go2_safety.experiment.dodgeball import loopback_endpoint
    from go2_safety.pose.calibrate import run_calibrate_robot
    from go2_safety.pose.sources import open_pose_source

    ep = loopback_endpoint()
    cfg = config.replace(bridge=config.bridge.replace(listen=(), connect=(ep,)))
    points = [(1.0, 1.0), (2.5, 1.2), (1.8, 2.9)]
    with SimGo2(cfg.bridge, endpoint=ep, initial_pose=(0.5, 0.5, 0.3)) as sim:
        sim.start()

        class Operator(io.StringIO):
            i = 0

            def readline(self):
                x, y = points[self.i]
                with sim._cond:
                    sim.dynamics.x, sim.dynamics.y = x, y
                self.i += 1
                return "\n"

        out = tmp_path / "reg.yaml"
        reg = run_calibrate_robot(cfg, str(out), points, settle_s=0.3, stream=Operator())
        ox, oy, oyaw = cfg.bridge.sim.odom_origin
        assert (reg.x, reg.y, reg.yaw) == pytest.approx((ox, oy, oyaw), abs=1e-3) and reg.residual_m < 1e-3
        cfg2 = cfg.replace(pose=cfg.pose.replace(
            source="odometry", odometry=cfg.pose.odometry.replace(registration=str(out))))
        from bridge import Go2Link

        with Go2Link(cfg2.bridge) as link:
            assert wait_for(lambda: link.latest_state() is not None, 10.0)
            src = open_pose_source(cfg2, link.clock, link=link).start()
            p = src.pose_at(link.clock.now())
            tr = sim.truth()
            assert (p.x, p.y) == pytest.approx((tr.x, tr.y), abs=2e-3)
            assert p.yaw == pytest.approx(tr.yaw, abs=1e-3)


def test_live_pose_odometry_with_natnet_check_warns_on_drift(config, tmp_path, caplog):
    """run's pose: registered odometry, natnet as the check source; 0.3 m apart -> a drift warning;
    the link gets a provider (stamp, arena yaw) for its rotation and watchdog."""
    from bridge.clock import ManualClock
    from bridge.codec import RobotState
    from go2_safety.pose.natnet_server import SimMotive
    from go2_safety.pose.runtime import LivePose

    reg_file = tmp_path / "reg.yaml"
    reg_file.write_text(Registration(0.8, -0.4, 0.5).to_yaml())
    sim = config.pose.sim.replace(position_noise_m=0.0, yaw_noise_rad=0.0, latency_s=0.0)
    with SimMotive(config.pose.natnet.replace(command_port=0), sim) as motive:
        cfg = config.replace(pose=config.pose.replace(
            source="odometry", natnet=motive.client_config(),
            odometry=config.pose.odometry.replace(registration=str(reg_file), check_source="natnet")))

        class FakeLink:
            clock = ManualClock(5.0)
            provider = None

            def latest_state_stamped(self):  # odometry (0, 0, 0) = arena (0.8, -0.4, 0.5)
                return RobotState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 5.0

            def set_pose_provider(self, provider, stale_s):
                self.provider, self.stale_s = provider, stale_s

        link = FakeLink()
        lp = LivePose(cfg, link).start()
        try:
            motive.publish(5.0, (1.1, -0.4, 0.5))  # the mocap sees the robot 0.3 m further along x
            assert lp.check.tracker.wait_count(1, 5.0)
            used = lp.for_frame(5.0, 5.0, None, 5.0)
            assert used.source == "odometry" and (used.x, used.y, used.yaw) == pytest.approx((0.8, -0.4, 0.5))
            assert lp.drift.warnings == 1 and lp.drift.worst_m == pytest.approx(0.3, abs=1e-6)
            assert "pose drift" in caplog.text
            stamp, yaw = link.provider(5.0)
            assert stamp == 5.0 and yaw == pytest.approx(0.5) and link.stale_s == cfg.pose.stale_s
        finally:
            lp.close()


def test_check_pose_source_names_each_refusal(config):
    from go2_safety.pose.sources import check_pose_source

    assert check_pose_source(config, "natnet") == "natnet"
    assert check_pose_source(config, "ros2") == "ros2"  # a live source: nothing to check up front
    with pytest.raises(ConfigError, match="not simulated"):
        check_pose_source(config, "ros2", simulator=True)
    with pytest.raises(ConfigError, match="only in the simulator"):
        check_pose_source(config, "truth")
    assert check_pose_source(config, "truth", simulator=True) == "truth"
