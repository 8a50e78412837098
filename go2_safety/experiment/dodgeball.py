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
``bridge.sim.latency_s`` after receipt. With ``controller.replan: tick`` the frames only
update h, and the planner runs at every Move tick from the pose source's estimate for that
tick on the newest h done by then; its command goes out on the next tick (the authors' Go2
code re-solves its MPC on a timer between frames;
:class:`~go2_safety.experiment.frame_loop.TickPlanner`). The simulation is lock-stepped
(:class:`bridge.Lockstep`) over the real Zenoh wire, one step between consecutive boundaries
of the merged timeline of the camera's captures and the bridge's Move ticks at
``bridge.rate_hz`` (as the live guard streams them), so a command goes out at the first tick
after it is ready; with ``latency.compute: budget`` runs are bit-reproducible.

The planner's pose comes from ``pose.source`` (``go2_safety.pose``), never from the robot's
raw odometry: ``natnet`` (default, as in the paper) is a simulated Motive that sends NatNet
frames of the true pose (noise, latency from ``pose.sim``) over loopback UDP after every
step, ``aruco`` the marker on the rendered robot's back, ``zenoh`` the true pose relayed on
``pose.zenoh.key``, ``odometry`` needs a registration,
``truth`` is the perfect-pose baseline. The pose extrapolated to each frame's capture time is
what perception and the planner use; its error against the simulator's truth is logged
(``/pose/error``) and summarised as ``pose_error_m_p99``.

Success is judged by ground truth only (:mod:`go2_safety.experiment.outcome`).

:func:`run_trial` wires the parts, each with one job: :class:`TrialScene` (world, camera,
truth check), :class:`TrialPose` (the pose source and what the simulator sends it),
:class:`TrialRecording` (the MCAP channels), :class:`LinkStepper` (lock-step, link loss),
:class:`TrialLoop` (one step boundary: capture, log, tick) and, in
:mod:`go2_safety.experiment.frame_loop`, the pipeline's side (pose + pipeline + charged
compute, the frame queue and the commands waiting for a tick).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge import Go2Link, Lockstep, ManualClock, SimGo2
from bridge.clock import wait_for
from bridge.transport import loopback_endpoint
from go2_safety.config import Config
from go2_safety.config.latency import LatencyConfig
from go2_safety.errors import BridgeError
from go2_safety.experiment.annotations import AnnotatedRecorder
from go2_safety.experiment.frame_loop import FrameJob, FrameProcessor, FrameScheduler, TickJob, TickPlanner
from go2_safety.experiment.outcome import TruthCheck, check_truth
from go2_safety.experiment.pipeline import Pipeline
from go2_safety.experiment.report import FIG5_TIMES
from go2_safety.experiment.stages import CommandMsg
from go2_safety.experiment.timeline import FrameTiming, PoseHistory, boundaries
from go2_safety.experiment.trial_log import TrialLog
from go2_safety.pose.natnet_server import SimMotive
from go2_safety.pose.sources import open_pose_source
from go2_safety.pose.types import PoseSample
from go2_safety.pose.zenoh_source import encode_pose
from go2_safety.scene import OverheadCamera, SceneRenderer, ScenarioConfig, World, WorldState
from go2_safety.scene.operator import configure_for_scenario
from go2_safety.scene.renderer import RenderedFrame, RobotMarker

log = logging.getLogger(__name__)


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
    x0, y0 = scenario.robot_start
    # Past the ball's arrival on the floor and while the robot moves (a sidestep at 0.6 m/s with a
    # small heading change), so that the kernels only a dodge reaches are compiled here too: a
    # kernel compiled inside a trial is charged to its simulated clock (seconds, in a fresh checkout).
    for k in range(int((t_floor + 1.0) / dt)):
        st = world.state() if k == 0 else world.step(dt)
        if k < 2 or k * dt > t_floor:
            s = max(0.0, k * dt - t_floor)
            pipe.step(k * dt, renderer.render(st).jpeg, (x0 - 0.6 * s, y0, scenario.robot_yaw + 0.05 * s))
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


def _truth_pose(sim) -> tuple[float, float, float, float]:
    """The simulated Go2's true (t [s], x [m], y [m], yaw [rad])."""
    tr = sim.truth()
    return (tr.t, tr.x, tr.y, tr.yaw)


class TrialPose:
    """The planner's pose source in a trial, and what the simulator sends it after every step:
    NatNet frames from a simulated Motive (``natnet``, unicast on a free loopback port) or its
    true pose on ``pose.zenoh.key`` over its own session (``zenoh``); the other sources are
    sent nothing. Opened into ``stack`` (closed with it); :meth:`start` once the link is up."""

    def __init__(self, stack: ExitStack, config: Config, name: str, clock, link, sim, endpoint: str,
                 seed: int, label: str) -> None:
        self.config, self.name, self.sim, self.label = config, name, sim, label
        self.motive, self._zpub = None, None
        natnet_cfg = None
        if name == "natnet":
            ncfg = config.pose.natnet.replace(server="127.0.0.1", local="127.0.0.1",
                                              command_port=0, multicast=False)
            self.motive = stack.enter_context(SimMotive(ncfg, config.pose.sim, seed=seed))
            natnet_cfg = self.motive.client_config()
        pose_cfg = config
        if name == "zenoh":  # the simulator publishes its true pose on pose.zenoh.key (its own session)
            pose_cfg = config.replace(pose=config.pose.replace(
                zenoh=config.pose.zenoh.replace(listen=(), connect=(endpoint,))))
        self.source = open_pose_source(pose_cfg, clock, source=name, link=link, natnet=natnet_cfg,
                                       truth_fn=lambda: _truth_pose(sim))
        stack.callback(self.source.close)

    def start(self, link) -> None:
        """Start the source, give the link its pose provider, open the Zenoh relay, send the first pose."""
        self.source.start()
        link.set_pose_provider(_pose_provider(self.source), self.config.pose.stale_s)
        if self.name == "zenoh":
            key = self.config.pose.zenoh.key
            self._zpub = self.sim.session.declare_publisher(key)
            if not wait_for(lambda: self._zpub.matching_status.matching, 5.0):
                raise BridgeError(f"trial: nothing subscribes to the pose key {key!r}")
        self.publish()

    def publish(self) -> None:
        """After each step: the pose the simulator's mocap (NatNet) or pose relay (Zenoh) sends,
        waited for until the source has it (2 s)."""
        if self.motive is None and self._zpub is None:
            return
        tr, n = self.sim.truth(), self.source.tracker.count
        if self.motive is not None:
            self.motive.publish(tr.t, (tr.x, tr.y, tr.yaw))
        else:
            self._zpub.put(encode_pose(PoseSample(tr.t, tr.x, tr.y, tr.yaw, "sim")))
        if not self.source.tracker.wait_count(n + 1, 2.0):
            log.warning("trial %s: %s pose at %.3f s not received", self.label, self.name, tr.t)


class TrialRecording:
    """What a trial writes to its annotated recording (MCAP and/or live view); no-ops without one."""

    def __init__(self, recorder: AnnotatedRecorder | None, pose_source: str) -> None:
        self.recorder, self.pose_source = recorder, pose_source

    def image(self, t: float, jpeg: bytes) -> None:
        if self.recorder is not None:
            self.recorder.write_image(t, jpeg)

    def ground_truth(self, t: float, robot, state: WorldState, truth: TruthCheck) -> None:
        if self.recorder is not None:
            self.recorder.write_json("/truth/ground_truth", t, _truth_record(t, robot, state, truth),
                                     "go2_safety.GroundTruth")

    def command(self, job: FrameJob, pipeline: Pipeline, drawn: CommandMsg | None = None) -> None:
        """A frame's outputs (at the instant they are ready) and the error of the pose it used.
        ``drawn``: under ``controller.replan: tick``, the newest tick plan, drawn with the frame
        (tick commands are recorded when they are sent, :meth:`tick_command`)."""
        if self.recorder is None:
            return
        ft, pose, truth = job.timing, job.pose, job.truth_pose
        if drawn is None:
            self.recorder.frame(ft.capture, None, pose, job.command, pipeline, at=ft.ready)
        else:
            self.recorder.frame(ft.capture, None, pose, drawn, pipeline, at=ft.ready, with_command=False)
        self.recorder.write_json("/pose/error", ft.ready, {
            "stamp": ft.capture, "source": self.pose_source, "pose_used": list(pose), "pose_stamp": job.pose_stamp,
            "truth": list(truth), "error_m": job.pose_error,
            "yaw_error_rad": float(np.remainder(pose[2] - truth[2] + np.pi, 2 * np.pi) - np.pi)},
            "go2_safety.PoseError")

    def tick_command(self, t: float, job: TickJob) -> None:
        """A tick's plan, sent at t [s]: /planner/command and /planner/diagnostics."""
        if self.recorder is not None:
            self.recorder.command(t, job.command, job.field)

    def link_record(self, t_end: float, faults: list[str], events) -> None:
        """The link's faults (at the end) and every stop, re-arm, rejection, peer loss (simulated time)."""
        if self.recorder is None:
            return
        for line in faults:
            self.recorder.write_json("/bridge/faults", t_end, {"fault": line}, "go2_safety.BridgeFault")
        for ev in list(events):
            self.recorder.write_json("/events", max(0.0, ev.t), ev.to_json(), "go2_safety.Event")


class TrialScene:
    """The simulated world and its overhead camera; the robot's pose comes from the simulated Go2."""

    def __init__(self, config: Config, scenario: ScenarioConfig) -> None:
        self.scenario = scenario
        self.world = World(scenario)
        self.renderer = SceneRenderer(scenario, OverheadCamera.from_config(config.camera), config.camera.jpeg_quality,
                                      robot_marker=RobotMarker.from_config(config.pose.aruco))

    def state(self, k: int, t: float, robot) -> WorldState:
        """The world at capture k, time t [s], with the robot's true pose and velocity set."""
        self.world.set_robot_pose((robot.x, robot.y, robot.yaw), (robot.vx, robot.vy, robot.yaw_rate))
        return self.world.state() if k == 0 else self.world.step(t - self.world.t)

    def judge(self, t: float, robot, state: WorldState) -> TruthCheck:
        """The ground-truth check of the robot's body against the ball and the walls."""
        sc = self.scenario
        L, W = sc.robot_size[:2]
        return check_truth(t - sc.release_time, (robot.x, robot.y, robot.yaw), state.ball_position[:2],
                           sc.ball.radius, L, W, sc.safe_region)


class LinkStepper:
    """Lock-steps the bridge and the simulated Go2 from one boundary to the next. A lost peer or a
    wire that breaks mid-step is logged and the trial goes on without delivery: the robot keeps
    its last Move for its hold time, then stops by itself, and that is observed and recorded."""

    def __init__(self, lock, link, sim, clock, label: str) -> None:
        self.lock, self.link, self.sim, self.clock, self.label = lock, link, sim, clock, label
        self.lost = False
        self.faults: list[str] = []  # the wire's breaks ("<t>s link: <error>")

    def step(self, b: float, b_next: float) -> None:
        reason = self.link.stop_reason
        if reason is not None and reason.kind == "lost_peer" and not self.lost:
            self.lost = True
            log.warning("trial %s: link lost at t = %.2f s: %s", self.label, b, reason)
        t_before = self.clock.now()
        try:
            self.lock.step(b_next - b, deliver=not self.lost)
        except BridgeError as err:
            self.lost = True
            self.faults.append(f"{b:.3f}s link: {err}")
            log.warning("trial %s: %s", self.label, err)
            if self.clock.now() == t_before:
                self.clock.advance(b_next - b)
                self.sim.advance(b_next - b)


def _prepared_pipeline(config: Config, scenario: ScenarioConfig, controller: str, scene: TrialScene,
                       start: tuple[float, float, float], dt: float) -> Pipeline:
    """The trial's pipeline, configured as the simulated operator does (prompts on the held ball,
    the ramp's footprint as a static polygon), warmed up, and pre-rolled: the lab's pipeline runs
    before the trial, so it sees a few frames of the resting scene before t = 0 (not charged,
    not recorded) and its first-frame costs are behind it."""
    pcfg = configure_for_scenario(config, scenario)
    warm_up(pcfg, scenario, controller)
    pipeline = Pipeline(pcfg, controller, yaw=scenario.robot_yaw)
    first = scene.renderer.render(scene.world.state()).jpeg
    for j in range(PRE_ROLL, 0, -1):
        pipeline.step(-j * dt, first, start, now=-j * dt)
    return pipeline


def _new_log(controller: str, seed: int, scenario: ScenarioConfig, pose_source: str) -> TrialLog:
    tlog = TrialLog(controller=controller, seed=seed, scenario={
        "foot_speed": scenario.foot_speed, "release_height": scenario.release_height,
        "launch_offset": scenario.launch_offset, "ramp_heading": scenario.ramp.heading,
        "robot_start": list(scenario.robot_start)})
    tlog.pose_source = pose_source
    return tlog


class TrialLoop:
    """One trial's work at each step boundary: at a capture, the frame (fault hook, camera,
    ground truth, log, recording); then the pipeline's events up to the next boundary; at a Move
    tick, the ready commands to the bridge."""

    def __init__(self, scene: TrialScene, pipeline: Pipeline, link, sim, processor: FrameProcessor,
                 recording: TrialRecording, tlog: TrialLog, latency: LatencyConfig, dt: float,
                 fault: FaultHook | None, planner: TickPlanner | None = None) -> None:
        self.scene, self.pipeline, self.link, self.sim = scene, pipeline, link, sim
        self.processor, self.recording, self.tlog = processor, recording, tlog
        self.planner = planner  # controller.replan: tick (None: each frame's command is sent)
        self.frames = FrameScheduler(processor.begin, self.command_ready, latency.frame_queue)
        self.camera_s, self.dt, self.fault = latency.camera_s, dt, fault
        self.timings: list[FrameTiming] = []
        self.pose_errors: list[float] = []

    def command_ready(self, job: FrameJob) -> None:
        """A frame's command is ready: its pose error is kept and it is recorded."""
        self.pose_errors.append(job.pose_error)
        if self.planner is None:
            self.recording.command(job, self.pipeline)
            return
        self.planner.field_ready(job)
        newest = self.planner.pending or self.planner.effective
        self.recording.command(job, self.pipeline, job.command if newest is None else newest.command)

    def capture(self, k: int, b: float, robot) -> None:
        """Capture k at b [s]: the fault hook, the camera frame to the pipeline, the truth check and log."""
        state = self.scene.state(k, b, robot)
        ctx = TrialContext(k, b, self.link, self.sim, self.pipeline)
        if self.fault is not None:
            self.fault(ctx)
        frame = self.scene.renderer.render(state)
        ft = FrameTiming(k, b, b + self.camera_s)
        self.timings.append(ft)
        if ctx.camera_on:
            self.frames.arrive(ft, frame.jpeg)
            self.recording.image(b, frame.jpeg)
        truth = self.scene.judge(b, robot, state)
        self._log(truth, robot, state)
        if ctx.camera_on:
            self._snapshot(truth.t, frame, robot, state)
        self.recording.ground_truth(b, robot, state, truth)

    def tick(self, b: float) -> None:
        """The Move tick at b [s]: every command ready by then goes to the bridge (with a
        :class:`TickPlanner`: its plan from the last tick, and it plans the next)."""
        if self.planner is not None:
            job = self.planner.tick(b)
            if job is not None:
                self.link.submit(float(job.command.u[0]), float(job.command.u[1]), stamp=job.ready)
                self.recording.tick_command(b, job)
            return
        for job in self.frames.due(b):
            self.link.submit(float(job.command.u[0]), float(job.command.u[1]), stamp=job.timing.ready)

    def _log(self, truth: TruthCheck, robot, state: WorldState) -> None:
        eff = self.frames.effective if self.planner is None else getattr(self.planner.effective, "command", None)
        status = eff.status if eff is not None else "no-command"
        if self.processor.no_pose:
            status = "no-pose"
        self.tlog.append(t=truth.t, robot=(robot.x, robot.y, robot.yaw), ball=state.ball_position[:2],
                         h=eff.h if eff is not None else float("nan"),
                         command=eff.u if eff is not None else (0.0, 0.0), status=status,
                         solve_ms=eff.timings_ms.get("planner", 0.0) if eff is not None else 0.0,
                         latency_ms=0.0, truth=truth,
                         pose_error=self.pose_errors[-1] if self.pose_errors else float("nan"))

    def _snapshot(self, t_rel: float, frame: RenderedFrame, robot, state: WorldState) -> None:
        """Fig. 5's frames: the camera image, the poses, the robot's newest h slice and the perceived obstacle."""
        if not any(abs(t_rel - ts) < 0.5 * self.dt for ts in FIG5_TIMES):
            return
        p = self.pipeline.last_perception
        obstacle = None
        if p is not None and len(p.dynamic_layers):
            obstacle = np.any(np.stack([np.asarray(x, bool) for x in p.dynamic_layers]), axis=0)
        h = self.pipeline.field
        self.tlog.snapshots.append({
            "t": t_rel, "jpeg": frame.jpeg, "robot": (robot.x, robot.y, robot.yaw), "ball": tuple(state.ball_position[:2]),
            "h": None if h is None else np.array(h.slices[0]), "obstacle": obstacle})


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
    lat, dt = config.latency, 1.0 / config.camera.fps
    ep = endpoint or loopback_endpoint()
    link_ep = link_endpoint or ep
    bcfg = config.bridge.replace(listen=(), connect=(link_ep,))
    start = (scenario.robot_start[0], scenario.robot_start[1], scenario.robot_yaw)
    source_name = pose_source or config.pose.source
    label = f"{controller}/{trial_seed}"
    clock = ManualClock(0.0)
    scene = TrialScene(config, scenario)
    tlog = _new_log(controller, trial_seed, scenario, source_name)
    # The link ticks at bridge.rate_hz, as the live guard streams Move: a command handed over at r
    # goes out at the first tick >= r (one lock-step, i.e. one Zenoh round trip, per boundary).
    timeline = boundaries(duration_s, dt, 1.0 / config.bridge.rate_hz)
    with ExitStack() as stack:
        sim = stack.enter_context(SimGo2(bcfg, endpoint=ep, clock=clock, initial_pose=start))
        link = stack.enter_context(Go2Link(bcfg, clock=clock, connect=(link_ep,)))
        pose = TrialPose(stack, config, source_name, clock, link, sim, ep, trial_seed, label)
        recorder = None
        if mcap_path is not None or live is not None:
            recorder = stack.enter_context(AnnotatedRecorder(mcap_path, config, controller, {
                "scenario": scenario.model_dump_json(), "trial_seed": str(trial_seed),
                "latency": lat.model_dump_json()}, live=live))
        recording = TrialRecording(recorder, source_name)
        lock = Lockstep(link, sim, clock, timeout=2.0)
        lock.wait_connected()
        pose.start(link)
        pipeline = _prepared_pipeline(config, scenario, controller, scene, start, dt)
        truth_history = PoseHistory()
        per_tick = config.controller.replan == "tick"
        processor = FrameProcessor(pose.source, pipeline, truth_history, lat, plan=not per_tick)
        planner = TickPlanner(pose.source, pipeline, lat) if per_tick else None
        loop = TrialLoop(scene, pipeline, link, sim, processor, recording, tlog, lat, dt, fault, planner)
        stepper = LinkStepper(lock, link, sim, clock, label)
        for i, (b, k, is_tick) in enumerate(timeline):
            b_next = timeline[i + 1][0] if i + 1 < len(timeline) else duration_s
            tr = sim.truth()
            truth_history.add(b, (tr.x, tr.y, tr.yaw))
            if k is not None:
                loop.capture(k, b, tr)
            loop.frames.run_until(b_next)
            if is_tick:
                loop.tick(b)
            stepper.step(b, b_next)
            pose.publish()
        end = sim.truth()
        faults = [f"{t:.3f}s {r.kind}: {r}" for t, r in link.faults] + stepper.faults
        recording.link_record(end.t, faults, link.events.events)
    tlog.timings = [ft.as_dict() for ft in loop.timings]
    stopped = float(np.hypot(end.vx, end.vy)) < 0.05
    return TrialResult(tlog, Path(mcap_path) if mcap_path is not None else None, faults, stopped, loop.timings)
