"""``go2-safety sim-lab``: the whole lab simulated in real time, for the unchanged ``go2-safety run``.

One process plays everything the room holds: the simulated Go2 on Zenoh (``bridge.SimGo2``,
real time), the guard beside it (in process, as ``sim-go2 --guard``), the motion-capture
pose stream (a simulated Motive speaking NatNet, or the Zenoh pose key), and the overhead
camera: the scene (ramp, ball, robot with its marker) is rendered from the same world at
``camera.fps`` on the wall clock and published on ``camera.uri`` as
``foxglove.CompressedImage`` with its capture stamp, as a real camera node would. ``run``
with the live configuration (:func:`live_config`, shipped as ``configs/sim_live.yaml``)
then drives the robot through its real-time threads, Zenoh camera, watchdog and recorder.

The ball is held on the ramp until released: on a timer, on Enter, or on any put to
``<guard prefix>/sim/release`` (Zenoh). The ground truth (robot pose, ball, clearance,
wall margin) is recorded per frame to an MCAP (``/truth/ground_truth``) and judged as in
the experiment: a collision is body-to-ball clearance <= 0, leaving the safe region a
negative wall margin. Faults on demand (seconds after the release): the camera stops
publishing (``camera_drop_after_s``) or the robot stops publishing its state
(``state_drop_after_s``); each must end in the documented stop.
"""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from bridge.guard import Guard
from bridge.requests import Api
from bridge.sim import SimGo2
from go2_safety.config import Config
from go2_safety.errors import InputError
from go2_safety.experiment.outcome import check_truth
from go2_safety.pose.simulate import start_sim_pose
from go2_safety.recording import Recorder
from go2_safety.scene import OverheadCamera, SceneRenderer, World
from go2_safety.scene.operator import configure_for_scenario
from go2_safety.scene.renderer import RobotMarker
from go2_safety.scene.scenario import ScenarioConfig
from perception.sources.zenoh import encode_compressed_image

log = logging.getLogger(__name__)

__all__ = ["SimLab", "SimLabOptions", "SimLabResult", "live_config"]

RELEASE_KEY = "sim/release"


def live_config(cfg: Config, scenario: ScenarioConfig, camera_key: str = "go2_safety/camera/image",
                pose_source: str = "natnet") -> Config:
    """The configuration ``run`` uses against sim-lab: the simulated camera's calibration
    (floor homography and pinhole intrinsics of the rendered camera), prompts and the ramp
    polygon of ``scenario``, ``camera.source: zenoh`` on ``camera_key``, the pose source."""
    cam = OverheadCamera.from_config(cfg.camera)
    hom = cam.pixel_to_plane_homography(0.0)
    hom = hom / hom[2, 2]
    K = cam.K
    scene_cfg = configure_for_scenario(cfg.replace(arena=cfg.arena.replace(
        goal=tuple(scenario.robot_start))), scenario)
    return scene_cfg.replace(
        name="sim_live",
        camera=scene_cfg.camera.replace(
            source="zenoh", uri=camera_key,
            homography=[[float(v) for v in row] for row in hom],
            intrinsics=[float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
            distortion=[float(v) for v in np.ravel(cam.dist)] if np.any(cam.dist) else [],
        ),
        pose=scene_cfg.pose.replace(source=pose_source),
    )


@dataclass(frozen=True)
class SimLabOptions:
    """release: timer | key | zenoh; release_after_s [s] after the first Move request arrived
    (timer: the planner is running); after_release_s [s] judged after the release, then
    sim-lab ends (None: until Ctrl-C); timeout_s [s]: end anyway this long after start
    (None: never); truth_out: the ground-truth MCAP; faults: camera_drop_after_s /
    state_drop_after_s [s] after the release (None: none)."""

    release: Literal["timer", "key", "zenoh"] = "timer"
    release_after_s: float = 2.0
    after_release_s: float | None = 3.0
    timeout_s: float | None = None
    truth_out: str | None = None
    pose_source: str = "natnet"
    camera_drop_after_s: float | None = None
    state_drop_after_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("release_after_s", "after_release_s", "timeout_s", "camera_drop_after_s", "state_drop_after_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.0 <= v <= 3600.0):
                raise InputError(f"sim-lab: {name} must be a number of seconds in [0, 3600], got {v!r}")


@dataclass
class SimLabResult:
    """The verdict and what happened; JSON-ready via :meth:`as_dict`."""

    released: bool = False
    release_wall: float | None = None
    frames: int = 0
    min_clearance_m: float = math.inf
    min_region_margin_m: float = math.inf
    collision_t: float | None = None
    left_region_t: float | None = None
    moves_received: int = 0
    stop_moves_received: int = 0
    last_request: str | None = None
    faults: list[str] = field(default_factory=list)
    final_speed_mps: float = 0.0
    stopped_after_fault_s: float | None = None

    @property
    def success(self) -> bool:
        return self.released and self.collision_t is None and self.left_region_t is None

    def as_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items()}
        d["success"] = self.success
        for k in ("min_clearance_m", "min_region_margin_m"):
            d[k] = None if not math.isfinite(d[k]) else d[k]
        return d


class SimLab:
    """The simulated lab; :meth:`run` blocks until the judged window ends (or Ctrl-C)."""

    def __init__(self, cfg: Config, scenario: ScenarioConfig, options: SimLabOptions = SimLabOptions(),
                 guard: bool = True) -> None:
        self.cfg, self.scenario, self.options, self.use_guard = cfg, scenario, options, guard
        self.result = SimLabResult()
        self._release = threading.Event()
        self._first_move: float | None = None
        self._sim = self._guard = self._pose = self._rel_sub = None

    # --- lifecycle --------------------------------------------------------------------
    def start(self) -> "SimLab":
        b = self.cfg.bridge
        start = (self.scenario.robot_start[0], self.scenario.robot_start[1], self.scenario.robot_yaw)
        self._sim = SimGo2(self.cfg, endpoint=b.connect[0] if b.connect else None, initial_pose=start).start()
        self._sim.add_listener(self._on_request)
        try:
            if self.use_guard:
                self._guard = Guard(self.cfg, robot_listen=(), robot_connect=tuple(self._sim.listen),
                                    simulator=True).start()
            self._pose = start_sim_pose(self.cfg, self._sim, self.options.pose_source)
            self._camera = self._sim.session.declare_publisher(self.cfg.camera.uri)
            rel_key = f"{b.guard.prefix.strip('/')}/{RELEASE_KEY}"
            self._rel_sub = self._sim.session.declare_subscriber(rel_key, lambda s: self._release.set())
        except Exception:
            self.close()
            raise
        return self

    def close(self) -> None:
        for obj in (self._rel_sub,):
            if obj is not None:
                obj.undeclare()
        if self._pose is not None:
            self._pose.close()
        if self._guard is not None:
            self._guard.close()
        if self._sim is not None:
            self._sim.close()
        self._sim = self._guard = self._pose = self._rel_sub = None

    def __enter__(self) -> "SimLab":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _on_request(self, req, t: float) -> None:
        api = req.header.identity.api_id
        if api == Api.MOVE:
            if self.result.moves_received == 0:
                self._first_move = time.monotonic()
            self.result.moves_received += 1
        elif api == Api.STOP_MOVE:
            self.result.stop_moves_received += 1
        self.result.last_request = {Api.MOVE: "Move", Api.STOP_MOVE: "StopMove"}.get(api, str(api))

    def release(self) -> None:
        """Let the ball go now (the key press / trigger)."""
        self._release.set()

    # --- the camera and the judge -------------------------------------------------------
    def run(self) -> SimLabResult:
        cfg, sc, opt, res = self.cfg, self.scenario, self.options, self.result
        # the world releases the ball at its first step after the trigger
        world = World(sc.replace(release_time=0.0))
        cam = OverheadCamera.from_config(cfg.camera)
        renderer = SceneRenderer(sc, cam, cfg.camera.jpeg_quality, robot_marker=RobotMarker.from_config(cfg.pose.aruco))
        L, W = sc.robot_size[:2]
        dt = 1.0 / cfg.camera.fps
        t0 = time.monotonic()
        if opt.release == "key" and sys.stdin is not None and sys.stdin.isatty():
            threading.Thread(target=lambda: (sys.stdin.readline(), self._release.set()), daemon=True).start()
            print("sim-lab: press Enter to release the ball", flush=True)
        rec = Recorder(opt.truth_out) if opt.truth_out else None
        if threading.current_thread() is threading.main_thread():  # SIGTERM ends it like Ctrl-C (verdict kept)
            signal.signal(signal.SIGTERM, _raise_interrupt)
        next_t, t_rel, fault_t = t0, None, None
        try:
            while True:
                now = time.monotonic()
                if opt.timeout_s is not None and now - t0 >= opt.timeout_s:
                    log.warning("sim-lab: timeout after %.1f s", opt.timeout_s)
                    break
                timer_due = (opt.release == "timer" and self._first_move is not None
                             and now - self._first_move >= opt.release_after_s)
                if t_rel is None and (self._release.is_set() or timer_due):
                    t_rel = now
                    res.released, res.release_wall = True, time.time()
                    log.info("sim-lab: ball released")
                since = None if t_rel is None else now - t_rel
                if since is not None and opt.after_release_s is not None and since >= opt.after_release_s:
                    break
                tr = self._sim.truth()
                world.set_robot_pose((tr.x, tr.y, tr.yaw))
                state = world.step(dt) if t_rel is not None else world.state()
                drop_cam = since is not None and opt.camera_drop_after_s is not None and since >= opt.camera_drop_after_s
                drop_state = since is not None and opt.state_drop_after_s is not None and since >= opt.state_drop_after_s
                if drop_cam and "camera_drop" not in res.faults:
                    res.faults.append("camera_drop")
                    fault_t = now
                if drop_state and "state_drop" not in res.faults:
                    res.faults.append("state_drop")
                    self._sim.mute_state.set()
                    fault_t = now
                if not drop_cam:
                    wall = time.time()
                    frame = renderer.render(state)
                    self._camera.put(encode_compressed_image(wall, frame.jpeg))
                    res.frames += 1
                speed = float(math.hypot(tr.vx, tr.vy))
                res.final_speed_mps = speed
                if fault_t is not None and res.stopped_after_fault_s is None and speed < 0.02 and now - fault_t > 0.0:
                    res.stopped_after_fault_s = now - fault_t
                ball = state.ball_position[:2] if state.ball_phase in ("floor", "stopped", "ramp") else None
                chk = check_truth(since or 0.0, (tr.x, tr.y, tr.yaw), ball, sc.ball.radius, L, W, sc.safe_region)
                if t_rel is not None:
                    res.min_clearance_m = min(res.min_clearance_m, chk.ball_clearance)
                    res.min_region_margin_m = min(res.min_region_margin_m, chk.region_margin)
                    if chk.ball_clearance <= 0.0 and res.collision_t is None:
                        res.collision_t = since
                    if chk.region_margin < 0.0 and res.left_region_t is None:
                        res.left_region_t = since
                if rec is not None:
                    rec.write_json("/truth/ground_truth", time.time(), {
                        "t_since_release": since, "robot_pose": [tr.x, tr.y, tr.yaw],
                        "ball_position": state.ball_position.tolist(), "ball_velocity": state.ball_velocity.tolist(),
                        "ball_phase": state.ball_phase, "clearance_m": _finite(chk.ball_clearance),
                        "region_margin_m": _finite(chk.region_margin), "camera_published": not drop_cam})
                next_t += dt
                time.sleep(max(0.0, next_t - time.monotonic()))
        except KeyboardInterrupt:
            log.warning("sim-lab: interrupted")
        finally:
            if rec is not None:
                rec.write_json("/truth/verdict", time.time(), res.as_dict())
                rec.close()
        return res


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def write_live_config(cfg: Config, scenario: ScenarioConfig, path: str | Path) -> Path:
    """Write :func:`live_config` as YAML (what configs/sim_live.yaml holds)."""
    import yaml

    live = live_config(cfg, scenario)
    p = Path(path)
    header = ("# The live configuration for `go2-safety run` against `go2-safety sim-lab` (the dress rehearsal):\n"
              "# camera frames over Zenoh from the simulated overhead camera (its calibration below), the pose\n"
              "# from the simulated Motive (NatNet), the simulated Go2 and its guard on loopback.\n"
              "# Generated by `go2-safety sim-lab --write-config configs/sim_live.yaml` from configs/sim.yaml.\n")
    p.write_text(header + yaml.safe_dump(json.loads(live.model_dump_json()), sort_keys=False), encoding="utf-8")
    return p
