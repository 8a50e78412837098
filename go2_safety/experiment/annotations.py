"""Writes what the pipeline saw and decided into an MCAP that opens in Foxglove as is.

Channels (Foxglove schemas where one exists):
  /camera/image           foxglove.CompressedImage   the frame (JPEG as received)
  /robot/pose             foxglove.PoseInFrame       the robot pose the planner used
  /perception/occupancy   foxglove.Grid (uint8)      static 1, dynamic obstacles 2 (every n-th frame)
  /safety/h               foxglove.Grid (float32)    h slice at capture time [m] (every n-th frame)
  /camera/annotations     foxglove.ImageAnnotations  obstacles, plan, active DCBF rows, robot on the image
  /scene                  foxglove.SceneUpdate       robot body, perceived obstacles, plan, active DCBF rows
                                                     (entities 'robot', 'obstacles', 'plan', 'dcbf_active')
  /robot/velocity         JSON                       measured world velocity from successive poses [m/s]
  /planner/command        JSON                       world-frame velocity command [m/s]
  /planner/diagnostics    JSON                       h, alpha, slack, status, solve and stage times, the
                                                     active DCBF rows (go2_safety.recording.overlays)
Extra channels (ground truth, bridge faults) are written by the callers with ``write_json``.

With a live view (:class:`go2_safety.liveview.LiveView`) and a file, the file's bytes are
handed to the view. With a live view and no file (``--no-record``) only the channels a client
subscribes to are built: on the loop thread after the command by default, or, with
``liveview.build_without_file: publisher``, on the view's publisher thread from references to
the frame's existing objects (:meth:`AnnotatedRecorder.frame` then only hands those over; see
:mod:`go2_safety.liveview.server` for why that is not the default).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from go2_safety.config import Config
from go2_safety.recording import Box, ImageCircle, ImageLine, Polyline, Recorder, Spheres
from go2_safety.recording.messages import image_format
from go2_safety.recording.overlays import ACTIVE_TOL, VelocityEstimate, dcbf_residuals, project_to_image

log = logging.getLogger(__name__)

COMMAND_SCHEMA = "go2_safety.PlannerCommand"  # world-frame planner output (the wire carries body-frame Moves)
DIAGNOSTICS_SCHEMA = "go2_safety.PlannerDiagnostics"  # see go2_safety.recording.messages
VELOCITY_SCHEMA = "go2_safety.MeasuredVelocity"  # world velocity from successive poses [m/s]


class AnnotatedRecorder:
    """Context manager around :class:`go2_safety.recording.Recorder` for pipeline outputs."""

    def __init__(self, path: str | Path | None, config: Config, controller: str, metadata: dict[str, str] | None = None,
                 live=None) -> None:
        """``path`` None: no file, only the live view (a :class:`go2_safety.liveview.LiveView`) is fed."""
        rc = config.recording
        meta = {"controller": controller, "config": config.model_dump_json(), **(metadata or {})}
        # no file and the live view says so (liveview.build_without_file: publisher): build everything on its
        # publisher thread, the loop only hands off references; else on the loop thread, subscribed channels only
        self._defer = (getattr(live, "defer", None)
                       if path is None and getattr(live, "build_without_file", "loop") == "publisher" else None)
        self.live = live
        self.rec = Recorder(path, chunk_size=rc.chunk_size, compression=rc.compression, metadata=meta,
                            live=live.direct if self._defer is not None else live, flush_interval_s=rc.flush_interval_s)
        self.config = config
        self.controller = controller
        self.alpha = 0.0 if controller == "mpc" else config.controller.alpha
        self.every = rc.record_h_every
        self._n = 0
        self._warned_image = False
        self._velocity = VelocityEstimate()
        L, W = config.footprint.length, config.footprint.width
        self._body = (L, W, 0.4)

    def write_json(self, topic: str, stamp: float, obj: dict, schema: str) -> None:
        if self._defer is not None:
            self._defer(self.rec.write_json, topic, stamp, obj, schema)
        else:
            self.rec.write_json(topic, stamp, obj, schema=schema)

    def write_image(self, stamp: float, jpeg: bytes | None) -> None:
        """/camera/image: a JPEG/PNG/WebP frame captured at ``stamp`` [s] (other payloads are not recorded)."""
        if self._defer is not None:
            self._defer(self._write_image, stamp, jpeg)
        else:
            self._write_image(stamp, jpeg)

    def _write_image(self, stamp: float, jpeg: bytes | None) -> None:
        fmt = None if jpeg is None else image_format(jpeg)
        if fmt is not None:
            self.rec.write_image("/camera/image", stamp, jpeg, fmt=fmt)
        elif jpeg is not None and not self._warned_image:
            self._warned_image = True
            log.warning("/camera/image: frames are not JPEG/PNG/WebP bytes (they start %s); not recorded",
                        bytes(jpeg[:8]).hex(" "))

    def frame(self, stamp: float, jpeg: bytes | None, pose, cmd, pipeline, at: float | None = None,
              with_command: bool = True) -> None:
        """One pipeline step: the image, the pose used, grids (every n-th), scene, command, diagnostics.

        ``stamp``: the frame's capture time [s] (the image's and its annotations' log time);
        ``at``: when the pipeline's outputs became available [s] (their log time; default ``stamp``).
        ``with_command=False``: ``cmd``'s plan is drawn, but its command and diagnostics are
        recorded on their own (:meth:`command`, ``controller.replan: tick``).
        The pipeline's outputs are taken by reference (they are fresh or read-only per frame).
        """
        camera = getattr(getattr(getattr(pipeline, "perception", None), "pipeline", None), "camera", None)
        self._dispatch(self._frame, stamp, jpeg, pose, cmd, pipeline.last_perception, pipeline.field, camera, at,
                       with_command)

    def command(self, t: float, cmd, field) -> None:
        """A command sent at t [s] (log time) that was planned on ``field``: /planner/command and
        /planner/diagnostics (their ``stamp`` is the capture of the frame the field came from)."""
        self._dispatch(self._command, float(t), cmd, field)

    def _dispatch(self, fn, *args) -> None:
        """fn(*args) on the publisher thread (deferred), or here inside one live-view hold."""
        if self._defer is not None:
            self._defer(fn, *args)
            return
        hold = getattr(self.live, "hold", None)
        if hold is None:
            fn(*args)
            return
        hold()  # the live view's publisher wakes once, after the last message
        try:
            fn(*args)
        finally:
            self.live.release()

    def _frame(self, stamp: float, jpeg: bytes | None, pose, cmd, p, field, camera, at: float | None,
               with_command: bool = True) -> None:
        rec, arena = self.rec, self.config.arena
        self._write_image(stamp, jpeg)
        capture = stamp
        stamp = stamp if at is None else float(at)
        x, y, yaw = (float(v) for v in pose)
        rec.write_pose("/robot/pose", stamp, x, y, yaw)
        if self._n % self.every == 0 and p is not None:
            if rec.wants("/perception/occupancy"):
                occ = p.static_occupancy.astype(np.uint8)
                for layer in p.dynamic_layers:
                    occ[layer] = 2
                rec.write_grid("/perception/occupancy", stamp, occ, arena.origin, arena.resolution, field="occupancy")
            if field is not None and rec.wants("/safety/h"):
                h0 = np.asarray(field.slices[0], dtype=np.float32)
                rec.write_grid("/safety/h", stamp, h0, arena.origin, arena.resolution, field="h")
        self._n += 1
        # Entities with fixed ids, written every frame (possibly empty), so nothing stale stays on screen.
        centroids = np.zeros((0, 2)) if p is None else np.asarray(p.centroids, dtype=float).reshape(-1, 2)
        plan = cmd.plan if cmd.plan.shape[0] > 1 else np.array([[x, y], [x, y]])
        want_scene, resid = rec.wants("/scene"), None
        if want_scene or rec.wants("/camera/annotations"):  # (a file wants everything)
            resid = dcbf_residuals(field, cmd.plan, stamp, self.config.controller.dt, self.alpha)
            active = np.flatnonzero(resid <= ACTIVE_TOL)
            active_xy = cmd.plan[active + 1] if active.size else np.zeros((0, 2))
            if want_scene:
                rec.write_scene("/scene", stamp, [
                    Box("robot", (x, y, self._body[2] / 2), self._body, yaw),
                    Spheres("obstacles", np.c_[centroids, np.full(len(centroids), 0.11)], 0.11, (1.0, 0.5, 0.0, 0.8)),
                    Polyline("plan", plan, (0.1, 0.8, 0.3, 1.0), 0.02),
                    Spheres("dcbf_active", np.c_[active_xy, np.full(len(active_xy), 0.03)], 0.045, (0.9, 0.1, 0.6, 0.9)),
                ])
            self._annotate_image(capture, camera, (x, y), centroids, cmd.plan, active_xy)
        vx_m, vy_m = self._velocity.update(stamp, x, y)
        rec.write_json("/robot/velocity", stamp, {"stamp": stamp, "vx": vx_m, "vy": vy_m, "speed": float(np.hypot(vx_m, vy_m)),
                                                   "source": "successive poses"}, VELOCITY_SCHEMA)
        if with_command:
            self._command(stamp, cmd, field, capture, resid)

    def _command(self, stamp: float, cmd, field, capture: float | None = None, resid=None) -> None:
        """/planner/command and /planner/diagnostics at log time ``stamp`` [s]; ``capture``: the
        answered frame's capture time (default: the command's own stamp); ``resid``: the plan's
        DCBF residuals at ``stamp`` when the frame already computed them."""
        rec = self.rec
        capture = float(cmd.capture_stamp) if capture is None else capture
        rec.write_json("/planner/command", stamp, {"stamp": capture, "vx": float(cmd.u[0]), "vy": float(cmd.u[1]),
                                                    "speed": float(np.hypot(cmd.u[0], cmd.u[1])),
                                                    "status": cmd.status}, COMMAND_SCHEMA)
        if not rec.wants("/planner/diagnostics"):
            return
        if resid is None:
            resid = dcbf_residuals(field, cmd.plan, stamp, self.config.controller.dt, self.alpha)
        active = np.flatnonzero(resid <= ACTIVE_TOL)
        rec.write_json("/planner/diagnostics", stamp, {
            "stamp": capture, "controller": self.controller, "alpha": self.alpha, "h": _finite(cmd.h),
            "solve_time_s": cmd.timings_ms.get("planner", 0.0) * 1e-3,
            "slack": cmd.slack, "status": cmd.status, "detail": cmd.detail,
            "dcbf_active_rows": active.tolist(),
            "dcbf_min_residual": _finite(float(resid.min())) if resid.size else None,
            "timings_ms": {k: round(v, 4) for k, v in cmd.timings_ms.items()},
        }, DIAGNOSTICS_SCHEMA)

    def _annotate_image(self, stamp: float, camera, robot_xy, centroids, plan, active_xy) -> None:
        """/camera/annotations: obstacles, plan, active DCBF rows and the robot drawn on the camera image."""
        if camera is None or not self.rec.wants("/camera/annotations"):
            return
        items = []
        obs = project_to_image(camera, centroids, self.config.perception.obstacle_height)
        for c in [] if obs is None else obs:
            items.append(ImageCircle((float(c[0]), float(c[1])), 28.0, (1.0, 0.5, 0.0, 1.0), 3.0))
        pl = project_to_image(camera, plan) if len(plan) > 1 else None
        if pl is not None:
            items.append(ImageLine(pl, (0.1, 0.8, 0.3, 1.0), 3.0))
        act = project_to_image(camera, active_xy)
        if act is not None:
            items.append(ImageLine(act, (0.9, 0.1, 0.6, 1.0), 8.0, points_only=True))
        rb = project_to_image(camera, np.asarray([robot_xy]))
        if rb is not None:
            items.append(ImageCircle((float(rb[0, 0]), float(rb[0, 1])), 18.0, (0.2, 0.6, 1.0, 1.0), 3.0))
        self.rec.write_image_annotations("/camera/annotations", stamp, items)

    def close(self) -> None:
        if self._defer is not None:
            self._defer(self.rec.close)  # after the frames still queued for the publisher thread
        else:
            self.rec.close()

    def __enter__(self) -> "AnnotatedRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None
