"""The closed-loop dodgeball experiment of the paper (Sec. V, Fig. 5), simulated end to end.

One trial: the scene (ball rolling down a ramp toward the robot holding (1.75, 2.75) m) is
rendered by the overhead camera at ``camera.fps``; the real perception runs on the JPEG
frames, poisson_h turns them into h(x, t), the planner computes a world-frame velocity, and
the bridge streams it as Go2 ``Move`` requests over loopback Zenoh to the simulated Go2
(first-order velocity lag, latency, acceleration bound).

Time is simulated and charged as in the lab (``config.latency``): frame k is captured at
t_k = k / fps and reaches the pipeline at t_k + ``latency.camera_s``; the pipeline takes it
when it is free (frames arriving meanwhile wait in a bounded queue, the oldest dropped, as
``go2-safety run``'s frame feed holds them); the pipeline then takes the pose source's estimate for
the frame's capture time from what the source has received by then, and the frame's command
becomes available after the charged compute (its measured CPU or wall time, or a budget);
the bridge sends it on its next Move tick, and the simulated Go2 acts
``bridge.sim.latency_s`` after receipt. The simulation is lock-stepped
(:class:`bridge.Lockstep`) over the real Zenoh wire, one step per camera frame (the link
ticks at the capture instants, so a command goes out at the first capture after it is
ready); with ``latency.compute: budget`` runs are bit-reproducible.

The planner's pose comes from ``pose.source`` (``go2_safety.pose``), never from the robot's
raw odometry: ``natnet`` (default, as in the paper) is a simulated Motive that sends NatNet
frames of the true pose (noise, latency from ``pose.sim``) over loopback UDP after every
step, ``aruco`` the marker on the rendered robot's back, ``zenoh`` the true pose relayed on
``pose.zenoh.key``, ``odometry`` needs a registration,
``truth`` is the perfect-pose baseline. The pose extrapolated to each frame's capture time is
what perception and the planner use; its error against the simulator's truth is logged
(``/pose/error``) and summarised as ``pose_error_m_p99``.

Success is judged by ground truth only (:mod:`go2_safety.experiment.outcome`).
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge import Go2Link, Lockstep, ManualClock, SimGo2
from bridge.clock import wait_for
from go2_safety.config import Config
from go2_safety.errors import BridgeError
from go2_safety.experiment.annotations import AnnotatedRecorder
from go2_safety.experiment.outcome import check_truth
from go2_safety.experiment.pipeline import CommandMsg, Pipeline
from go2_safety.experiment.report import FIG5_TIMES
from go2_safety.experiment.timeline import FrameQueue, FrameTiming, PoseHistory, boundaries
from go2_safety.experiment.trial_log import TrialLog
from go2_safety.pose.natnet_server import SimMotive
from go2_safety.pose.sources import open_pose_source
from go2_safety.pose.types import PoseSample
from go2_safety.pose.zenoh_source import encode_pose
from go2_safety.scene import OverheadCamera, SceneRenderer, ScenarioConfig, World
from go2_safety.scene.operator import configure_for_scenario
from go2_safety.scene.renderer import RobotMarker

log = logging.getLogger(__name__)


def loopback_endpoint() -> str:
    """A free TCP endpoint on 127.0.0.1 for one trial's Zenoh link."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@dataclass
class TrialContext:
    """What a fault hook may touch during a trial (tests inject faults through it)."""

    k: int
    t: float
    link: object
    sim: object
    pipeline: Pipeline
    camera_on: bool = True


FaultHook = Callable[[TrialContext], None]


@dataclass(frozen=True)
class TrialResult:
    log: TrialLog
    mcap: Path | None
    link_faults: list[str] = field(default_factory=list)
    robot_stopped: bool = True   # |v| of the robot < 0.05 m/s at the end of the run
    timings: list[FrameTiming] = field(default_factory=list)  # every frame's capture -> command times


def _truth_record(t: float, robot, state, truth) -> dict:
    """The /truth/ground_truth message of one frame (world frame, m, m/s, rad)."""
    return {"stamp": t, "robot_pose": [robot.x, robot.y, robot.yaw],
            "robot_velocity": [robot.vx, robot.vy, robot.yaw_rate],
            "ball_position": state.ball_position.tolist(), "ball_velocity": state.ball_velocity.tolist(),
            "ball_phase": state.ball_phase, "ball_robot_clearance": truth.ball_clearance,
            "wall_margin": truth.region_margin}


_WARM: set[str] = set()
PRE_ROLL = 3  # frames the trial's pipeline sees before t = 0


def warm_up(config: Config, scenario: ScenarioConfig, controller: str) -> None:
    """Run a throw-away pipeline on a few frames once per process and controller, so that one-time
    costs (JIT compilation, caches) are not charged to a trial's first frames (the lab's
    pipeline runs before the ball is let go)."""
    if controller in _WARM:
        return
    cam = OverheadCamera.from_config(config.camera)
    renderer = SceneRenderer(scenario, cam, config.camera.jpeg_quality)
    world = World(scenario)
    pipe = Pipeline(config, controller, yaw=scenario.robot_yaw)
    dt = 1.0 / config.camera.fps
    t_floor = scenario.release_time + math.sqrt(2.0 * scenario.release_distance / scenario.ramp_acceleration) + 0.2
    pose = (*scenario.robot_start, scenario.robot_yaw)
    for k in range(int(t_floor / dt) + 4):
        st = world.state() if k == 0 else world.step(dt)
        if k < 2 or k * dt > t_floor:
            pipe.step(k * dt, renderer.render(st).jpeg, pose)
    _WARM.add(controller)


def _pose_provider(source):
    """now -> (stamp, yaw) of the source's newest arena pose, for the link's rotation and watchdog."""
    def provider(now: float):
        last = source.tracker.latest()
        if last is None:
            return None
        at = source.tracker.at(now)
        return (last.stamp, at.yaw)
    return provider


def run_trial(config: Config, scenario: ScenarioConfig, controller: str, *, duration_s: float = 4.0,
              mcap_path: str | Path | None = None, fault: FaultHook | None = None,
              trial_seed: int = 0, endpoint: str | None = None, link_endpoint: str | None = None,
              live=None, pose_source: str | None = None) -> TrialResult:
    """Run one closed-loop trial; see the module docstring. Times in the log are since ball release.

    Args:
        duration_s: simulated length [s].
        mcap_path: write the annotated recording here (None: no recording).
        fault: called at every capture with a :class:`TrialContext` (fault injection in tests).
        endpoint: where the simulated Go2 listens (default: a free loopback port).
        link_endpoint: where the bridge connects (default: ``endpoint``; e.g. a proxy).
        live: a :class:`go2_safety.liveview.LiveView` fed with the recording's channels.
        pose_source: overrides ``config.pose.source`` (natnet, aruco, odometry, zenoh, truth).
    """
    if tuple(config.arena.goal) != tuple(scenario.robot_start):  # the robot holds where it starts (paper Sec. V)
        config = config.replace(arena=config.arena.replace(goal=tuple(scenario.robot_start)))
    lat = config.latency
    fps = config.camera.fps
    dt = 1.0 / fps
    ep = endpoint or loopback_endpoint()
    link_ep = link_endpoint or ep
    bcfg = config.bridge.replace(listen=(), connect=(link_ep,))
    start = (scenario.robot_start[0], scenario.robot_start[1], scenario.robot_yaw)
    L, W = scenario.robot_size[:2]
    clock = ManualClock(0.0)
    cam = OverheadCamera.from_config(config.camera)
    renderer = SceneRenderer(scenario, cam, config.camera.jpeg_quality,
                             robot_marker=RobotMarker.from_config(config.pose.aruco))
    world = World(scenario)
    tlog = TrialLog(controller=controller, seed=trial_seed, scenario={
        "foot_speed": scenario.foot_speed, "release_height": scenario.release_height,
        "launch_offset": scenario.launch_offset, "ramp_heading": scenario.ramp.heading,
        "robot_start": list(scenario.robot_start)})
    source_name = pose_source or config.pose.source
    tlog.pose_source = source_name
    # The lock-stepped link ticks at every capture (one Zenoh round trip per frame): a command
    # handed over at r goes out at the first capture instant >= r (bridge.rate_hz is not simulated).
    timeline = boundaries(duration_s, dt, dt)
    timings: list[FrameTiming] = []
    recorder = None
    with ExitStack() as stack:
        sim = stack.enter_context(SimGo2(bcfg, endpoint=ep, clock=clock, initial_pose=start))
        link = stack.enter_context(Go2Link(bcfg, clock=clock, connect=(link_ep,)))
        motive, natnet_cfg = None, None
        if source_name == "natnet":  # the simulated Motive, unicast on a free loopback port

            ncfg = config.pose.natnet.replace(server="127.0.0.1", local="127.0.0.1",
                                              command_port=0, multicast=False)
            motive = stack.enter_context(SimMotive(ncfg, config.pose.sim, seed=trial_seed))
            natnet_cfg = motive.client_config()
        pose_cfg = config
        if source_name == "zenoh":  # the simulator publishes its true pose on pose.zenoh.key (its own session)
            pose_cfg = config.replace(pose=config.pose.replace(
                zenoh=config.pose.zenoh.replace(listen=(), connect=(ep,))))
        source = open_pose_source(pose_cfg, clock, source=source_name, link=link, natnet=natnet_cfg,
                                  truth_fn=lambda: (lambda tr: (tr.t, tr.x, tr.y, tr.yaw))(sim.truth()))
        stack.callback(source.close)
        if mcap_path is not None or live is not None:
            recorder = stack.enter_context(AnnotatedRecorder(mcap_path, config, controller, {
                "scenario": scenario.model_dump_json(), "trial_seed": str(trial_seed),
                "latency": lat.model_dump_json()}, live=live))
        lock = Lockstep(link, sim, clock, timeout=2.0)
        lock.wait_connected()
        source.start()
        link.set_pose_provider(_pose_provider(source), config.pose.stale_s)

        zpub = None
        if source_name == "zenoh":
            zpub = sim.session.declare_publisher(config.pose.zenoh.key)
            if not wait_for(lambda: zpub.matching_status.matching, 5.0):
                raise BridgeError(f"trial: nothing subscribes to the pose key {config.pose.zenoh.key!r}")

        def publish_mocap() -> None:
            """After each step: the pose the simulator's mocap (NatNet) or pose relay (Zenoh) sends."""
            if motive is None and zpub is None:
                return
            tr_now, n = sim.truth(), source.tracker.count
            if motive is not None:
                motive.publish(tr_now.t, (tr_now.x, tr_now.y, tr_now.yaw))
            else:
                zpub.put(encode_pose(PoseSample(tr_now.t, tr_now.x, tr_now.y, tr_now.yaw, "sim")))
            if not source.tracker.wait_count(n + 1, 2.0):
                log.warning("trial %s/%d: %s pose at %.3f s not received", controller, trial_seed, source_name, tr_now.t)

        publish_mocap()
        # The simulated operator: prompts on the held ball, the ramp's footprint as a static polygon.
        pcfg = configure_for_scenario(config, scenario)
        warm_up(pcfg, scenario, controller)
        pipeline = Pipeline(pcfg, controller, yaw=scenario.robot_yaw)
        # Pre-roll: the lab's pipeline runs before the trial; a few frames of the resting scene
        # before t = 0 (not charged, not recorded) so that its first-frame costs are behind it.
        first = renderer.render(world.state()).jpeg
        for j in range(PRE_ROLL, 0, -1):
            pipeline.step(-j * dt, first, start, now=-j * dt)
        queue = FrameQueue(lat.frame_queue)
        arrivals: list[tuple[float, FrameTiming, bytes, bool, tuple]] = []  # (arrival, timing, jpeg, on, truth pose)
        busy: tuple | None = None                         # (timing, command, pose used, pose error, pose stamp)
        unsent: list[tuple[FrameTiming, CommandMsg]] = []  # commands ready, not yet ticked out
        effective: CommandMsg | None = None                # the command the bridge streams now
        no_pose = False                                    # the last frame taken found no pose
        pose_errors: list[float] = []
        truth_history = PoseHistory()
        link_lost = False
        lost: list[str] = []

        def begin(ft: FrameTiming, jpeg: bytes, truth_pose: tuple, t0: float):
            """Take a frame at simulated time t0: the pose source's estimate for its capture time
            (extrapolated from what it has received by t0; its newest pose if that is newer: the
            sources never go backwards), then the pipeline; its command is ready after the
            charged compute. None when the source has no pose (nothing is commanded).
            The pose error is against the truth at the instant the estimate is for."""
            nonlocal no_pose
            ft.start = t0
            wall, cpu = time.perf_counter(), time.process_time()
            source.on_frame(ft.capture, jpeg)  # ArUco detects the marker on this frame; the others ignore it
            used = source.pose_at(ft.capture)
            pose_ms = (time.perf_counter() - wall) * 1e3
            no_pose = used is None
            if used is None:
                ft.compute = 0.0
                return None
            pose = tuple(used.pose)
            truth_pose = truth_history.at(used.stamp)
            err = float(np.hypot(pose[0] - truth_pose[0], pose[1] - truth_pose[1]))
            cmd = pipeline.step(ft.capture, jpeg, pose, now=t0, received=ft.arrival)
            cmd.timings_ms["pose"] = pose_ms
            cmd.timings_ms["total"] = cmd.timings_ms.get("total", 0.0) + pose_ms
            charged = {"cpu": time.process_time() - cpu, "wall": time.perf_counter() - wall}
            ft.compute = charged.get(lat.compute, lat.compute_budget_s)
            ft.ready = t0 + ft.compute
            return ft, cmd, pose, err, used.stamp, truth_pose

        def finish(job) -> None:
            ft, cmd, pose, err, pose_stamp, truth_pose = job
            unsent.append((ft, cmd))
            pose_errors.append(err)
            if recorder is not None:
                recorder.frame(ft.capture, None, pose, cmd, pipeline, at=ft.ready)
                recorder.write_json("/pose/error", ft.ready, {
                    "stamp": ft.capture, "source": source_name, "pose_used": list(pose), "pose_stamp": pose_stamp,
                    "truth": list(truth_pose), "error_m": err,
                    "yaw_error_rad": float(np.remainder(pose[2] - truth_pose[2] + np.pi, 2 * np.pi) - np.pi)},
                    "go2_safety.PoseError")

        def take(ft, jpeg, truth_pose, t0) -> None:
            """Start frames at t0 until one is running or none is left."""
            nonlocal busy
            busy = begin(ft, jpeg, truth_pose, t0)
            while busy is None and len(queue):
                busy = begin(*queue.pop(), t0)

        def run_events(t_end: float) -> None:
            """Arrivals, starts and finished frames strictly before t_end (the next step boundary)."""
            nonlocal busy
            while True:
                t_arr = arrivals[0][0] if arrivals else math.inf
                t_done = busy[0].ready if busy is not None else math.inf
                if min(t_arr, t_done) >= t_end:
                    return
                if t_done <= t_arr:  # the pipeline finishes a frame; it takes the next queued one
                    job, busy = busy, None
                    finish(job)
                    if len(queue):
                        take(*queue.pop(), job[0].ready)
                    continue
                t, ft, jpeg, on, truth_pose = arrivals.pop(0)
                if not on:
                    continue
                if busy is None:
                    take(ft, jpeg, truth_pose, t)
                else:
                    old = queue.push((ft, jpeg, truth_pose))
                    if old is not None:
                        old[0].dropped = True

        for i, (b, k, is_tick) in enumerate(timeline):
            b_next = timeline[i + 1][0] if i + 1 < len(timeline) else duration_s
            tr = sim.truth()
            truth_history.add(b, (tr.x, tr.y, tr.yaw))
            if k is not None:
                world.set_robot_pose((tr.x, tr.y, tr.yaw), (tr.vx, tr.vy, tr.yaw_rate))
                state = world.state() if k == 0 else world.step(b - world.t)
                ctx = TrialContext(k, b, link, sim, pipeline)
                if fault is not None:
                    fault(ctx)
                frame = renderer.render(state)
                ft = FrameTiming(k, b, b + lat.camera_s)
                timings.append(ft)
                if ctx.camera_on:
                    arrivals.append((ft.arrival, ft, frame.jpeg, True, (tr.x, tr.y, tr.yaw)))
                    if recorder is not None:
                        recorder.write_image(b, frame.jpeg)
                ball = state.ball_position[:2]
                truth = check_truth(b - scenario.release_time, (tr.x, tr.y, tr.yaw), ball, scenario.ball.radius,
                                    L, W, scenario.safe_region)
                eff = effective
                status = eff.status if eff is not None else "no-command"
                if no_pose:
                    status = "no-pose"
                tlog.append(t=b - scenario.release_time, robot=(tr.x, tr.y, tr.yaw), ball=ball,
                            h=eff.h if eff is not None else float("nan"),
                            command=eff.u if eff is not None else (0.0, 0.0), status=status,
                            solve_ms=eff.timings_ms.get("planner", 0.0) if eff is not None else 0.0,
                            latency_ms=0.0, truth=truth,
                            pose_error=pose_errors[-1] if pose_errors else float("nan"))
                t_rel = b - scenario.release_time
                if any(abs(t_rel - ts) < 0.5 * dt for ts in FIG5_TIMES) and ctx.camera_on:
                    p = pipeline.last_perception
                    obstacle = None
                    if p is not None and len(p.dynamic_layers):
                        obstacle = np.any(np.stack([np.asarray(x, bool) for x in p.dynamic_layers]), axis=0)
                    tlog.snapshots.append({
                        "t": t_rel, "jpeg": frame.jpeg, "robot": (tr.x, tr.y, tr.yaw), "ball": tuple(ball),
                        "h": None if pipeline.field is None else np.array(pipeline.field.slices[0]),
                        "obstacle": obstacle})
                if recorder is not None:
                    recorder.write_json("/truth/ground_truth", b, _truth_record(b, tr, state, truth),
                                        "go2_safety.GroundTruth")
            run_events(b_next)
            if is_tick:
                for ft, cmd in [u for u in unsent if u[0].ready <= b + 1e-12]:
                    link.submit(float(cmd.u[0]), float(cmd.u[1]), stamp=ft.ready)
                    ft.sent, effective = b, cmd
                    unsent.remove((ft, cmd))
            reason = link.stop_reason
            if reason is not None and reason.kind == "lost_peer" and not link_lost:
                link_lost = True
                log.warning("trial %s/%d: link lost at t = %.2f s: %s", controller, trial_seed, b, reason)
            t_before = clock.now()
            try:
                lock.step(b_next - b, deliver=not link_lost)
            except BridgeError as err:
                # The wire broke mid-step: the robot keeps its last Move for its hold time, then stops
                # by itself; the trial goes on without delivery so that this is observed and recorded.
                link_lost = True
                lost.append(f"{b:.3f}s link: {err}")
                log.warning("trial %s/%d: %s", controller, trial_seed, err)
                if clock.now() == t_before:
                    clock.advance(b_next - b)
                    sim.advance(b_next - b)
            publish_mocap()
        end = sim.truth()
        faults = [f"{t:.3f}s {r.kind}: {r}" for t, r in link.faults] + lost
        if recorder is not None:
            for line in faults:
                recorder.write_json("/bridge/faults", end.t, {"fault": line}, "go2_safety.BridgeFault")
            for ev in list(link.events.events):  # every stop, re-arm, rejection, peer loss (simulated time)
                recorder.write_json("/events", max(0.0, ev.t), ev.to_json(), "go2_safety.Event")
    tlog.timings = [ft.as_dict() for ft in timings]
    stopped = float(np.hypot(end.vx, end.vy)) < 0.05
    return TrialResult(tlog, Path(mcap_path) if mcap_path is not None else None, faults, stopped, timings)
