"""Per-trial time series and the summary numbers the experiment reports."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: A command above this speed counts as the start of an avoidance manoeuvre [m/s].
AVOID_SPEED = 0.15


@dataclass
class TrialLog:
    """Time series of one closed-loop trial, appended once per camera frame.

    Times are simulated seconds since the ball's release (t = 0).
    """

    controller: str
    seed: int
    scenario: dict = field(default_factory=dict)
    t: list[float] = field(default_factory=list)
    robot: list[tuple[float, float, float]] = field(default_factory=list)   # true (x, y, yaw) [m, m, rad]
    ball: list[tuple[float, float] | None] = field(default_factory=list)    # true ball centre [m]
    h: list[float] = field(default_factory=list)                            # perceived h at the robot [m]
    command: list[tuple[float, float]] = field(default_factory=list)        # planner output, world frame [m/s]
    status: list[str] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)                   # unused by the closed loop (see timings)
    clearance: list[float] = field(default_factory=list)                    # true body-to-ball distance [m]
    margin: list[float] = field(default_factory=list)                       # true body-to-wall distance [m]
    pose_error: list[float] = field(default_factory=list)                   # |pose the planner used - truth| [m]
    pose_source: str = ""
    failure: str = ""               # ground truth: "collision" | "left safe region" ("" = none)
    failure_t: float | None = None
    solver_failure_t: float | None = None   # first frame (after release) whose planner step failed -> zero command
    #: Fig. 5's frames: dicts of t [s], jpeg (the camera frame), robot (x, y, yaw), ball (x, y), h (the
    #: newest h slice the robot had, (rows, cols) [m], or None), obstacle (perceived obstacle cells or None)
    snapshots: list[dict] = field(default_factory=list)
    #: every frame's passage through the loop (``FrameTiming.as_dict``; times on the trial clock [s])
    timings: list[dict] = field(default_factory=list)

    def append(self, *, t, robot, ball, h, command, status, solve_ms, latency_ms, truth,
               pose_error: float = float("nan")) -> None:
        self.t.append(float(t))
        self.pose_error.append(float(pose_error))
        self.robot.append(tuple(float(v) for v in robot))
        self.ball.append(None if ball is None else (float(ball[0]), float(ball[1])))
        self.h.append(float(h))
        self.command.append((float(command[0]), float(command[1])))
        self.status.append(str(status))
        self.solve_ms.append(float(solve_ms))
        self.latency_ms.append(float(latency_ms))
        self.clearance.append(float(truth.ball_clearance))
        self.margin.append(float(truth.region_margin))
        if status == "failed" and self.solver_failure_t is None and t >= 0.0:
            self.solver_failure_t = float(t)
        if not truth.safe and not self.failure:
            self.failure = "collision" if truth.ball_clearance <= 0.0 else "left safe region"
            self.failure_t = float(t)

    @property
    def success(self) -> bool:
        return not self.failure and len(self.t) > 0

    def failure_kinds(self) -> dict[str, float]:
        """Every failure kind of the trial -> when it first happened [s since release]:
        "collision" / "left safe region" (ground truth, ends success) and "solver failure"
        (a planner step failed and the command was zero; the trial may still be safe)."""
        kinds = {}
        if self.failure:
            kinds[self.failure] = self.failure_t
        if self.solver_failure_t is not None:
            kinds["solver failure"] = self.solver_failure_t
        return kinds

    def summary(self) -> dict:
        cmd = np.asarray(self.command, dtype=float).reshape(-1, 2)
        speed = np.hypot(cmd[:, 0], cmd[:, 1]) if len(cmd) else np.zeros(0)
        t = np.asarray(self.t)
        moving = np.flatnonzero((speed > AVOID_SPEED) & (t >= 0.0))
        solve = np.asarray(self.solve_ms) if self.solve_ms else np.zeros(1)
        done = [f for f in self.timings if f.get("ready") is not None]
        if done:  # capture -> command handed to the bridge, and the compute charged for it
            lat = np.array([1e3 * (f["ready"] - f["capture"]) for f in done])
            comp = np.array([1e3 * f["compute"] for f in done])
        else:
            lat = np.asarray(self.latency_ms) if self.latency_ms else np.zeros(1)
            comp = np.zeros(1)
        perr = np.asarray(self.pose_error, dtype=float)
        perr = perr[np.isfinite(perr)]
        h = np.asarray(self.h, dtype=float)
        h = h[np.isfinite(h)]  # NaN: no command (and so no h) yet at that step
        return {
            "controller": self.controller,
            "seed": self.seed,
            "success": self.success,
            "failure": self.failure or None,
            "failure_t": self.failure_t,
            # every failure kind of this trial with the time it first happened [s since release]
            "failure_kinds": self.failure_kinds(),
            "min_h": float(h.min()) if h.size else None,
            "min_clearance_m": float(np.min(self.clearance)) if self.clearance else None,
            "min_wall_margin_m": float(np.min(self.margin)) if self.margin else None,
            "t_first_avoid_s": float(t[moving[0]]) if moving.size else None,
            "peak_command_mps": float(speed.max()) if speed.size else 0.0,
            "solve_ms_p50": float(np.percentile(solve, 50)),
            "solve_ms_p99": float(np.percentile(solve, 99)),
            "latency_ms_p50": float(np.percentile(lat, 50)),
            "latency_ms_p99": float(np.percentile(lat, 99)),
            "compute_ms_p50": float(np.percentile(comp, 50)),
            "compute_ms_p99": float(np.percentile(comp, 99)),
            "frames_dropped": sum(bool(f.get("dropped")) for f in self.timings),
            "pose_source": self.pose_source or None,
            "pose_error_m_p50": float(np.percentile(perr, 50)) if perr.size else None,
            "pose_error_m_p99": float(np.percentile(perr, 99)) if perr.size else None,
            "pose_error_m_max": float(perr.max()) if perr.size else None,
            "statuses": {s: self.status.count(s) for s in sorted(set(self.status))},
        }


def aggregate(summaries: list[dict]) -> dict:
    """Success rate and medians over the trials of one controller."""
    if not summaries:
        return {"trials": 0, "success_rate": None}

    def med(key):
        vals = [s[key] for s in summaries if s[key] is not None]
        return float(np.median(vals)) if vals else None

    def worst(key, fn):
        vals = [s[key] for s in summaries if s[key] is not None]
        return float(fn(vals)) if vals else None

    return {
        "trials": len(summaries),
        "success_rate": sum(s["success"] for s in summaries) / len(summaries),
        "failures": {f: sum(s["failure"] == f for s in summaries)
                     for f in sorted({s["failure"] for s in summaries if s["failure"]})},
        "trials_with_solver_failure": sum("solver failure" in s.get("failure_kinds", {}) for s in summaries),
        "median_failure_t": med("failure_t"),
        "min_h": worst("min_h", min),
        "median_min_h": med("min_h"),
        "min_clearance_m": worst("min_clearance_m", min),
        "median_t_first_avoid_s": med("t_first_avoid_s"),
        "median_peak_command_mps": med("peak_command_mps"),
        "peak_command_mps": worst("peak_command_mps", max),
        "solve_ms_p50": med("solve_ms_p50"),
        "solve_ms_p99": worst("solve_ms_p99", max),
        "latency_ms_p50": med("latency_ms_p50"),
        "latency_ms_p99": worst("latency_ms_p99", max),
        "compute_ms_p50": med("compute_ms_p50") if all("compute_ms_p50" in s for s in summaries) else None,
        "frames_dropped": sum(s.get("frames_dropped", 0) for s in summaries),
        "pose_source": summaries[0].get("pose_source"),
        "pose_error_m_p50": med("pose_error_m_p50") if all("pose_error_m_p50" in s for s in summaries) else None,
        "pose_error_m_p99": worst("pose_error_m_p99", max) if all("pose_error_m_p99" in s for s in summaries) else None,
    }
