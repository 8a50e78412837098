"""The pipeline's side of the simulated closed loop (see :mod:`go2_safety.experiment.dodgeball`).

Times are simulated seconds on the trial's clock.

* :class:`FrameProcessor` takes one frame: the pose source's estimate for the frame's capture
  time, then the pipeline; the frame's command is ready after the charged compute
  (``latency.compute``: the step's measured CPU or wall time, or ``compute_budget_s``).
* :class:`FrameScheduler` orders the events between two step boundaries: frames arriving,
  waiting in the bounded :class:`~go2_safety.experiment.timeline.FrameQueue` while the
  pipeline is busy (the oldest dropped), the pipeline finishing a frame and taking the next,
  and the finished commands waiting for the bridge's next Move tick.
* :class:`TickPlanner` (``controller.replan: tick``): the frames only update h, and the
  planner runs at every Move tick from the pose source's estimate for that tick, on the
  newest field whose frame is done by then; its command goes out on the next tick.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from go2_safety.config.latency import LatencyConfig
from go2_safety.cputime import critical_process_time
from go2_safety.experiment.pipeline import Pipeline
from go2_safety.experiment.stages import CommandMsg
from go2_safety.experiment.timeline import FrameQueue, FrameTiming, PoseHistory


@dataclass(frozen=True)
class FrameJob:
    """A frame the pipeline took; its command is handed to the bridge at ``timing.ready``."""

    timing: FrameTiming
    command: CommandMsg
    pose: tuple[float, float, float]        # the pose the pipeline used (x [m], y [m], yaw [rad])
    pose_stamp: float                       # the instant that pose estimate is for [s]
    truth_pose: tuple[float, float, float]  # the true pose at pose_stamp
    pose_error: float                       # |pose - truth| in the plane [m]
    field: object = None                    # the pipeline's newest safety field after this frame (None: none yet)
    field_stamp: float = -math.inf          # the capture time of the frame that field was built from [s]


class FrameProcessor:
    """Runs the pose source and the pipeline on one frame and charges its compute time.

    Args:
        source: the trial's pose source (``go2_safety.pose.sources``): ``on_frame(stamp, jpeg)``
            and ``pose_at(stamp)`` (None when it has no pose yet).
        pipeline: the perception -> h -> planner pipeline.
        truth: the true robot poses at the step boundaries (the pose error's reference).
        latency: what the loop charges (``latency.compute``, ``compute_budget_s``).
        plan: the pipeline plans on each frame (``controller.replan: frame``); False: it only
            updates h (a :class:`TickPlanner` plans).
    """

    def __init__(self, source, pipeline: Pipeline, truth: PoseHistory, latency: LatencyConfig,
                 plan: bool = True) -> None:
        self.source, self.pipeline, self.truth, self.latency = source, pipeline, truth, latency
        self.plan = plan
        self.no_pose = False  # the last frame taken found no pose

    def begin(self, ft: FrameTiming, jpeg: bytes, t0: float) -> FrameJob | None:
        """Take a frame at simulated time t0: the pose source's estimate for its capture time
        (extrapolated from what it has received by t0; its newest pose if that is newer: the
        sources never go backwards), then the pipeline; its command is ready after the
        charged compute. None when the source has no pose (nothing is commanded).
        The pose error is against the truth at the instant the estimate is for."""
        ft.start = t0
        wall, cpu = time.perf_counter(), critical_process_time()
        self.source.on_frame(ft.capture, jpeg)  # ArUco detects the marker on this frame; the others ignore it
        used = self.source.pose_at(ft.capture)
        pose_ms = (time.perf_counter() - wall) * 1e3
        self.no_pose = used is None
        if used is None:
            ft.compute = 0.0
            return None
        pose = tuple(used.pose)
        truth_pose = self.truth.at(used.stamp)
        err = float(np.hypot(pose[0] - truth_pose[0], pose[1] - truth_pose[1]))
        cmd = self.pipeline.step(ft.capture, jpeg, pose, now=t0, received=ft.arrival, plan=self.plan)
        cmd.timings_ms["pose"] = pose_ms
        cmd.timings_ms["total"] = cmd.timings_ms.get("total", 0.0) + pose_ms
        charged = {"cpu": critical_process_time() - cpu, "wall": time.perf_counter() - wall}
        ft.compute = charged.get(self.latency.compute, self.latency.compute_budget_s)
        ft.ready = t0 + ft.compute
        planning = self.pipeline.planning
        return FrameJob(ft, cmd, pose, used.stamp, truth_pose, err, planning.field, planning.field_stamp)


class FrameScheduler:
    """Frames from arrival to a command the bridge may send.

    Args:
        begin: takes a frame (timing, JPEG) at a time [s]; the job, or None when it made no command.
        done: called with each job when its command is ready.
        queue_size: frames that may wait while the pipeline is busy.
    """

    def __init__(self, begin: Callable[[FrameTiming, bytes, float], FrameJob | None],
                 done: Callable[[FrameJob], None], queue_size: int) -> None:
        self._begin, self._done = begin, done
        self.queue = FrameQueue(queue_size)
        self.arrivals: list[tuple[float, FrameTiming, bytes]] = []  # (arrival [s], timing, jpeg), in order
        self.busy: FrameJob | None = None                          # the frame the pipeline works on
        self.unsent: list[FrameJob] = []                           # commands ready, not yet ticked out
        self.effective: CommandMsg | None = None                   # the command the bridge streams now

    def arrive(self, ft: FrameTiming, jpeg: bytes) -> None:
        """A captured frame that will reach the pipeline at ``ft.arrival``."""
        self.arrivals.append((ft.arrival, ft, jpeg))

    def run_until(self, t_end: float) -> None:
        """Arrivals, starts and finished frames strictly before t_end (the next step boundary)."""
        while True:
            t_arr = self.arrivals[0][0] if self.arrivals else math.inf
            t_done = self.busy.timing.ready if self.busy is not None else math.inf
            if min(t_arr, t_done) >= t_end:
                return
            if t_done <= t_arr:  # the pipeline finishes a frame; it takes the next queued one
                job, self.busy = self.busy, None
                self.unsent.append(job)
                self._done(job)
                if len(self.queue):
                    self._take(*self.queue.pop(), job.timing.ready)
                continue
            t, ft, jpeg = self.arrivals.pop(0)
            if self.busy is None:
                self._take(ft, jpeg, t)
            else:
                old = self.queue.push((ft, jpeg))
                if old is not None:
                    old[0].dropped = True

    def due(self, tick: float) -> list[FrameJob]:
        """The commands ready by the Move tick at ``tick`` [s], oldest first: marked sent then,
        the last of them the command the bridge streams from now on."""
        ready = [j for j in self.unsent if j.timing.ready <= tick + 1e-12]
        self.unsent = [j for j in self.unsent if j.timing.ready > tick + 1e-12]
        for job in ready:
            job.timing.sent, self.effective = tick, job.command
        return ready

    def _take(self, ft: FrameTiming, jpeg: bytes, t0: float) -> None:
        """Start frames at t0 until one is running or none is left."""
        self.busy = self._begin(ft, jpeg, t0)
        while self.busy is None and len(self.queue):
            self.busy = self._begin(*self.queue.pop(), t0)


@dataclass(frozen=True)
class TickJob:
    """A plan made at a Move tick: it goes out on the first later tick at or after ``ready``."""

    t: float                                # the tick it was planned at [s]
    ready: float                            # t + its charged compute [s]
    command: CommandMsg
    pose: tuple[float, float, float]        # the pose the planner used (x [m], y [m], yaw [rad])
    field: object                           # the safety field it planned on


class TickPlanner:
    """``controller.replan: tick``: the planner at every Move tick, between frames (the authors'
    Go2 code re-solves its MPC on a 4 ms timer from the newest OptiTrack pose on the newest h).

    At tick t: the plan made at an earlier tick goes out once its charged compute is over
    (``latency.compute``: its CPU or wall time; 0 under ``budget``, whose budget is per frame);
    then, unless the planner is still busy, a new plan from the pose source's estimate for t
    (None: no pose, nothing planned), on the newest field whose frame was done by t.

    Args:
        source: the trial's pose source (``pose_at(t)``).
        pipeline: the frames' pipeline (its :class:`~go2_safety.experiment.pipeline.PlanningStage` plans).
        latency: what the loop charges.
    """

    def __init__(self, source, pipeline: Pipeline, latency: LatencyConfig) -> None:
        self.source, self.planning, self.latency = source, pipeline.planning, latency
        self._fields: list[tuple[float, object, float]] = []  # (ready [s], field, its capture [s]), ready order
        self.pending: TickJob | None = None                    # planned, not yet sent
        self.effective: TickJob | None = None                  # the plan the bridge streams now

    def field_ready(self, job: FrameJob) -> None:
        """A frame's h is done at ``job.timing.ready``."""
        if job.field is not None:
            self._fields.append((job.timing.ready, job.field, job.field_stamp))

    def _field_at(self, t: float) -> tuple[object, float]:
        """The newest field done by t [s] and its capture stamp (None, -inf before the first)."""
        while len(self._fields) > 1 and self._fields[1][0] <= t + 1e-12:
            self._fields.pop(0)
        if self._fields and self._fields[0][0] <= t + 1e-12:
            return self._fields[0][1], self._fields[0][2]
        return None, -math.inf

    def tick(self, t: float) -> TickJob | None:
        """The Move tick at t [s]: the plan to send now (None: nothing new), then the next plan."""
        out = None
        if self.pending is not None and self.pending.ready <= t + 1e-12:
            out, self.pending = self.pending, None
            self.effective = out
        if self.pending is None:
            self.pending = self._plan(t)
        return out

    def _plan(self, t: float) -> TickJob | None:
        used = self.source.pose_at(t)
        if used is None:
            return None
        field, stamp = self._field_at(t)
        wall, cpu = time.perf_counter(), critical_process_time()
        pose = tuple(used.pose)
        cmd = self.planning.plan(field, stamp, pose, t)
        charged = {"cpu": critical_process_time() - cpu, "wall": time.perf_counter() - wall}.get(self.latency.compute, 0.0)
        return TickJob(t, t + charged, cmd, pose, field)
