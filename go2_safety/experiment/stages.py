"""The stage boundaries of the pipeline, typed: what each stage takes and what it returns.

One frame's way through :meth:`go2_safety.experiment.pipeline.Pipeline.step` (and, split at
the perception message, through the Zenoh nodes of :mod:`go2_safety.experiment.nodes`)::

    PerceptionStep.step(stamp, image, robot_pose, received) -> perception.wire.PerceptionResult
        (over Zenoh: perception.wire.encode_perception / decode_perception, the same type)
    PlanningStep.step(p: ObstacleLayers, robot_pose, now, timings) -> CommandMsg, made of
        FieldStep.step(p, yaw) -> SafetyFunction (poisson_h.SafetyField: h(x, t))
        PlannerStep.step(field, position (2,), now, yaw) -> go2_safety.planning.PlanResult
    CommandSink.submit(vx, vy, stamp=, hold=)   (bridge.Go2Link, bridge.guard_client.GuardClient)

The concrete stages are ``PerceptionStage``, ``SafetyStage``, ``PlannerStage`` and
``PlanningStage`` of :mod:`go2_safety.experiment.pipeline`; ``tests/test_stages.py`` checks
that they (and the bridge's links) have these signatures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bridge.codec import RobotState
from go2_safety.planning import PlanResult
from go2_safety.safety_function import SafetyFunction
from perception.frames import Payload
from perception.wire import ObstacleLayers, PerceptionResult

#: A planar robot pose (x [m], y [m], yaw [rad]) in the arena frame.
Pose = tuple[float, float, float]


@dataclass(frozen=True)
class CommandMsg:
    """The pipeline's output for one frame.

    Attributes:
        capture_stamp: camera capture time of the frame this command answers [s].
        u: (2,) world-frame velocity command [m/s] (zeros unless status is solved/slack).
        status: planner status ('solved', 'slack', 'failed') or 'stale' / 'error', or 'field' (a frame
            that only updated h: ``controller.replan: tick`` plans at the command ticks).
        h: perceived h at the robot at capture time [m] (NaN when no field).
        plan: (N+1, 2) planned positions [m] (empty when none).
        slack: largest DCBF slack of the solution [m].
        timings_ms: wall time per stage [ms]: perception's decode/segment/grid/flow,
            'poisson', 'planner', and 'total'.
        detail: one line on what went wrong ('' when nothing did).
    """

    capture_stamp: float
    u: NDArray[np.float64]
    status: str
    h: float
    plan: NDArray[np.float64]
    slack: float
    timings_ms: dict[str, float] = field(default_factory=dict)
    detail: str = ""

    @property
    def fresh(self) -> bool:
        return self.status in ("solved", "slack")



@runtime_checkable
class PerceptionStep(Protocol):
    """Camera frame -> perception message."""

    def step(self, stamp: float, image: Payload, robot_pose: Pose | None,
             received: float | None = None) -> PerceptionResult:
        """``stamp``: capture time [s]; ``image``: BGR (H, W, 3) uint8 or JPEG/PNG bytes; ``robot_pose``: masked out
        (None: unknown); ``received``: receipt time [s] on the stamp's clock (live sources)."""
        ...


@runtime_checkable
class FieldStep(Protocol):
    """Perception message -> time-varying safety function h(x, t) (the Poisson field builder)."""

    def step(self, p: ObstacleLayers, yaw: float | None = None) -> SafetyFunction:
        """``yaw``: the robot's current heading [rad] (footprint buffering), None: yaw-swept."""
        ...


@runtime_checkable
class PlannerStep(Protocol):
    """(h, robot position, time) -> one velocity plan toward the goal."""

    def step(self, field: SafetyFunction, position: NDArray[np.float64], now: float,
             yaw: float | None = None) -> PlanResult:
        """``position``: (2,) [m]; ``now``: plan time [s] (the field's clock); ``yaw``: heading [rad]."""
        ...


@runtime_checkable
class PlanningStep(Protocol):
    """Perception message + robot pose -> command (the field builder, then the planner, with the safety rules)."""

    def step(self, p: ObstacleLayers, robot_pose: Pose, now: float,
             timings: dict[str, float] | None = None, plan: bool = True) -> CommandMsg:
        ...

    def plan(self, field, field_stamp: float, robot_pose: Pose, now: float) -> CommandMsg:
        """The planner alone on a given field (``controller.replan: tick``)."""
        ...


@runtime_checkable
class CommandSink(Protocol):
    """Where the planner node's commands go and where it reads the robot's state (a bridge link)."""

    def latest_state(self) -> RobotState | None:
        """The newest robot state (None before the first)."""
        ...

    def submit(self, vx_world: float, vy_world: float, /, stamp: float | None = None, *,
               hold: bool = False) -> object:
        """World-frame velocity [m/s] stamped on the link's clock [s]; ``hold``: a safety zero."""
        ...
