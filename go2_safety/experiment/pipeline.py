"""The in-process pipeline: camera frame -> perception -> Poisson h(x, t) -> planner -> command.

Each stage has one ``step()`` (their boundaries are typed in :mod:`go2_safety.experiment.stages`);
:class:`Pipeline` chains them for one frame and returns a
:class:`CommandMsg` that carries the frame's capture stamp (so the frame -> command latency
is measured end to end) and every stage's wall time. The same stage objects run as
separate Zenoh nodes (``go2_safety.experiment.nodes``).

Safety rules applied here (the bridge's watchdog adds its own):
* a frame that perception could not use (gap, stale, undecodable) keeps the last safety
  field only while it is younger than ``camera.stale_s``; after that the command is zero;
* a planner that fails (status 'failed') or raises commands zero velocity;
* a NaN anywhere in the command gives zero velocity.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import NDArray

from go2_safety.config import Config
from go2_safety.config.controller import CONTROLLER_KINDS
from go2_safety.errors import Go2SafetyError, InputError
from go2_safety.experiment.stages import CommandMsg, FieldStep, PerceptionStep, PlannerStep, Pose
from go2_safety.planning import PlanResult, make_planner
from go2_safety.safety_function import SafetyFunction
from go2_safety.scene.camera import calibrated_camera_config
from perception import PerceptionPipeline, PerceptionResult
from perception.frames import Payload
from perception.geometry import CameraModel
from perception.segmentation import Segmenter
from perception.wire import ObstacleLayers
from poisson_h import GridGeometry, SafetyField, SafetyFieldBuilder

log = logging.getLogger(__name__)

CONTROLLERS = CONTROLLER_KINDS  # the config's list (``controller.kind``), re-exported for the CLIs
__all__ = ["CONTROLLERS", "CommandMsg", "PerceptionStage", "Pipeline", "PlannerStage", "PlanningStage", "SafetyStage",
           "planner_input_box"]


def _zero(stamp: float, status: str, detail: str, timings: dict[str, float], h: float = float("nan")) -> CommandMsg:
    return CommandMsg(stamp, np.zeros(2), status, h, np.zeros((0, 2)), 0.0, timings, detail)


class PerceptionStage:
    """Frame -> :class:`perception.pipeline.PerceptionResult`.

    ``camera``: a :class:`perception.geometry.CameraModel`; None: from ``config.camera``
    (``source: sim`` uncalibrated: the simulated camera's exact calibration).
    """

    def __init__(self, config: Config, segmenter: Segmenter | None = None, camera: CameraModel | None = None) -> None:
        if camera is None:
            camera = CameraModel.from_config(calibrated_camera_config(config.camera))
        self.pipeline = PerceptionPipeline(config, segmenter=segmenter, camera=camera)

    def step(self, stamp: float, image: Payload, robot_pose: Pose | None,
             received: float | None = None) -> PerceptionResult:
        return self.pipeline.step(stamp, image, robot_pose, received)


class SafetyStage:
    """PerceptionResult -> time-varying :class:`poisson_h.SafetyField` (warm-started)."""

    def __init__(self, config: Config, velocity_source: str = "kf") -> None:
        if velocity_source not in ("kf", "flow"):
            raise InputError(f"velocity_source must be 'kf' or 'flow', got {velocity_source!r}")
        self.velocity_source = velocity_source
        self.geometry = GridGeometry.from_arena(config.arena)
        self.builder = SafetyFieldBuilder(self.geometry, config.footprint, config.poisson)

    def velocities(self, p: ObstacleLayers) -> NDArray[np.float64]:
        """(n, 2) obstacle velocities [m/s]: flow where measured, else the Kalman filter's."""
        kf = np.asarray(p.velocities_kf, dtype=float).reshape(-1, 2)
        if self.velocity_source == "kf":
            return kf
        flow = np.asarray(p.velocities_flow, dtype=float).reshape(-1, 2)
        valid = np.asarray(p.flow_valid, dtype=bool).reshape(-1)
        return np.where(valid[:, None], flow, kf)

    def step(self, p: ObstacleLayers, yaw: float | None = None) -> SafetyField:
        """Layers with no cell on the grid (tracks that left the arena) are skipped.

        ``yaw``: the robot's current yaw [rad], for a footprint with ``yaw_conservative: false``.
        """
        vel = self.velocities(p)
        keep = [i for i, layer in enumerate(p.dynamic_layers) if layer.any()]
        return self.builder.step(p.static_occupancy, [p.dynamic_layers[i] for i in keep], vel[keep], p.stamp, yaw=yaw)


def planner_input_box(config: Config, yaw: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World-frame input box (lower (2,), upper (2,)) [m/s] of the planner for a robot at heading yaw [rad].

    The bridge turns the planner's world-frame velocity into the body frame and clamps it
    to ``bridge.body_limits()`` (e.g. v_y to +-1.0 m/s, the Go2's own bound); the planner
    plans with exactly what will pass, further capped by ``controller.v_max``. At a yaw that
    is a multiple of 90 deg the body box maps onto the world axes exactly; otherwise the
    largest world-axis box inside the rotated body box, of the same proportions, is used.
    """
    lim = config.bridge.body_limits()
    v = config.controller.v_max
    bx = (max(lim["vx"][0], -v), min(lim["vx"][1], v))
    by = (max(lim["vy"][0], -v), min(lim["vy"][1], v))
    q = int(round(yaw / (np.pi / 2)))
    if abs(yaw - q * np.pi / 2) < 1e-9:
        # world = R(q 90 deg) body: q = 1 maps body x to world y and body y to world -x
        boxes = {0: (bx, by), 1: ((-by[1], -by[0]), bx), 2: ((-bx[1], -bx[0]), (-by[1], -by[0])),
                 3: (by, (-bx[1], -bx[0]))}
        wx, wy = boxes[q % 4]
        return np.array([wx[0], wy[0]]), np.array([wx[1], wy[1]])
    ax, ay = min(-bx[0], bx[1]), min(-by[0], by[1])     # symmetric half-widths in the body frame
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    a0, b0 = (ax, ay) if c >= s else (ay, ax)           # the nearest quarter turn's world box
    lam = min(1.0, ax / (c * a0 + s * b0), ay / (s * a0 + c * b0))
    return np.array([-lam * a0, -lam * b0]), np.array([lam * a0, lam * b0])


class PlannerStage:
    """(field, robot state) -> :class:`go2_safety.planning.PlanResult` toward the goal.

    The planner's input box is :func:`planner_input_box` at the robot's heading ``yaw``; it is
    rebuilt (cold) if the heading moves by more than ``YAW_REBUILD`` rad.
    """

    YAW_REBUILD = 0.05  # [rad]

    def __init__(self, config: Config, controller: str | None = None, yaw: float = 0.0) -> None:
        kind = controller or config.controller.kind
        ctl = config.controller
        if kind != ctl.kind:
            ctl = ctl.replace(kind=kind)  # validated: an unknown control law is a ConfigError naming ``kind``
        self.kind = kind
        self.config = config
        self._ctl = ctl
        self.goal = np.asarray(config.arena.goal, dtype=float)
        self._build(float(yaw))

    def _build(self, yaw: float) -> None:
        self.yaw = yaw
        self.u_box = planner_input_box(self.config, yaw)
        self.planner = make_planner(self._ctl, u_box=self.u_box)

    def step(self, field: SafetyFunction, position: NDArray[np.float64], now: float,
             yaw: float | None = None) -> PlanResult:
        if yaw is not None and abs(np.angle(np.exp(1j * (yaw - self.yaw)))) > self.YAW_REBUILD:
            log.info("robot heading %.3f rad: planner input box rebuilt", yaw)
            self._build(float(yaw))
        return self.planner.step(np.asarray(position, dtype=float), float(now), field, self.goal)


class PlanningStage:
    """PerceptionResult + robot pose -> :class:`CommandMsg`: h(x, t), then the planner, with the
    safety rules of the module docstring. Runs in-process or as the Zenoh planner node."""

    def __init__(self, config: Config, controller: str | None = None, velocity_source: str = "kf",
                 yaw: float = 0.0) -> None:
        self.config = config
        self.safety: FieldStep = SafetyStage(config, velocity_source)
        self.planner: PlannerStep = PlannerStage(config, controller, yaw)
        self.field: SafetyFunction | None = None  # newest SafetyField
        self.field_stamp = -np.inf   # its capture stamp [s]

    def step(self, p: ObstacleLayers, robot_pose: Pose, now: float,
             timings: dict[str, float] | None = None, plan: bool = True) -> CommandMsg:
        """``p``: a PerceptionResult (in-process, or decoded by the planner node); ``robot_pose`` (x, y, yaw); ``now`` [s].

        ``plan=False``: only the safety field is updated (``controller.replan: tick``, where
        :meth:`plan` runs at the command ticks); the message then carries no command (status
        'field', zero velocity, never sent)."""
        wall0 = time.perf_counter()
        timings = {} if timings is None else timings
        stamp = float(p.stamp)
        try:
            if p.ok:
                pose = np.asarray(robot_pose, dtype=float).reshape(-1)
                self.field = self.safety.step(p, yaw=float(pose[2]) if pose.size >= 3 and np.isfinite(pose[2]) else None)
                self.field_stamp = stamp
                timings["poisson"] = (time.perf_counter() - wall0) * 1e3
        except Exception as err:  # noqa: BLE001 - any stage fault must end in a zero command
            return _failed(stamp, err, timings)
        if not plan:
            return _zero(stamp, "field", p.detail, timings)
        return self.plan(self.field, self.field_stamp, robot_pose, now, stamp, timings, p.detail)

    def plan(self, field: SafetyFunction | None, field_stamp: float, robot_pose: Pose, now: float,
             stamp: float | None = None, timings: dict[str, float] | None = None, detail: str = "") -> CommandMsg:
        """The command at ``now`` [s] from ``robot_pose`` (x, y, yaw) on ``field`` (from the frame
        captured at ``field_stamp`` [s]), with the safety rules of the module docstring: no
        field, or one older than ``camera.stale_s``, or a planner failure -> zero velocity.
        ``stamp``: the message's stamp (default ``field_stamp``, the capture of the frame it rests
        on; ``now`` when there is no field yet)."""
        timings = {} if timings is None else timings
        if stamp is None:
            stamp = float(field_stamp) if field is not None else float(now)
        if field is None or now - field_stamp > self.config.camera.stale_s:
            return _zero(stamp, "stale", detail or "no fresh safety field", timings)
        try:
            w = time.perf_counter()
            pose = np.asarray(robot_pose, dtype=float)
            res = self.planner.step(field, pose[:2], now, float(pose[2]) if pose.shape[0] > 2 else None)
            timings["planner"] = (time.perf_counter() - w) * 1e3
        except Exception as err:  # noqa: BLE001 - any stage fault must end in a zero command
            return _failed(stamp, err, timings)
        u = np.asarray(res.u, dtype=float).reshape(-1)[:2]
        if res.status == "failed" or not np.all(np.isfinite(u)):
            return _zero(stamp, "failed", "planner failed", timings, float(res.h_value))
        plan = np.asarray(res.plan, dtype=float)
        return CommandMsg(stamp, u, res.status, float(res.h_value), plan[:, :2], float(res.slack), timings)


def _failed(stamp: float, err: Exception, timings: dict[str, float]) -> CommandMsg:
    """A stage that raised: logged (a library error as one line, anything else with its traceback), zero command."""
    if isinstance(err, Go2SafetyError):
        log.error("planning failed on the frame at %.3f s: %s -> zero command", stamp, err)
    else:
        log.error("planning raised on the frame at %.3f s -> zero command", stamp, exc_info=err)
    return _zero(stamp, "error", f"{type(err).__name__}: {err}", timings)


class Pipeline:
    """Perception then planning for one frame, in one process."""

    def __init__(self, config: Config, controller: str | None = None, *, segmenter: Segmenter | None = None,
                 camera: CameraModel | None = None, velocity_source: str = "kf", yaw: float = 0.0) -> None:
        self.config = config
        self.perception: PerceptionStep = PerceptionStage(config, segmenter, camera)
        self.planning = PlanningStage(config, controller, velocity_source, yaw)  # a PlanningStep with its field state
        self.last_perception: PerceptionResult | None = None

    @property
    def field(self) -> SafetyFunction | None:
        """The newest safety field (None before the first good frame)."""
        return self.planning.field

    def step(self, stamp: float, image: Payload, robot_pose: Pose, now: float | None = None,
             received: float | None = None, plan: bool = True) -> CommandMsg:
        """Process one frame captured at ``stamp`` [s]; plan from ``robot_pose`` (x, y, yaw) at ``now``.

        ``received`` is the frame's receipt time on the stamp's clock (live sources), for staleness.
        ``plan=False``: perception and h only (see :meth:`PlanningStage.step`).
        """
        wall0 = time.perf_counter()
        now = stamp if now is None else now
        timings: dict[str, float] = {}
        try:
            p = self.perception.step(stamp, image, robot_pose, received)
        except Exception as err:  # noqa: BLE001 - any stage fault must end in a zero command
            log.exception("perception raised on the frame at %.3f s -> zero command", stamp)
            timings["total"] = (time.perf_counter() - wall0) * 1e3
            return _zero(stamp, "error", f"{type(err).__name__}: {err}", timings)
        self.last_perception = p
        timings.update({k: v for k, v in p.timings_ms.items() if k != "total"})
        cmd = self.planning.step(p, robot_pose, now, timings, plan)
        timings["total"] = (time.perf_counter() - wall0) * 1e3
        return cmd
