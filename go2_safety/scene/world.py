"""Deterministic physics of the dodgeball scene; the robot pose is set from outside.

The ball goes through three phases: ``held`` (at the release point until
``release_time``), ``ramp`` (1-D motion along the slope with constant acceleration
``a_ramp``) and ``floor`` (2-D rolling with constant deceleration ``a_floor`` along the
velocity, bouncing off the walls with normal restitution ``e``), ending ``stopped``.
:meth:`World.step` integrates it with fixed sub-steps of at most ``max_substep`` seconds;
each sub-step uses the exact constant-acceleration update and locates wall contacts and
the ramp foot inside the sub-step, so the result matches the event-driven closed form in
:mod:`go2_safety.scene.analytic` to rounding.

The ball is released at rest (``ScenarioConfig.release_height``). Ramp-to-floor
transition: on the ramp the centre moves on a line ``r`` above the slope (along the
surface normal) until it is at height ``r``, where the ball touches the floor (its contact
with the ramp is then ``r tan(theta / 2)`` up the slope from the foot edge); the foot's
short fillet turns it onto the floor there, keeping its speed. The centre's path is
continuous and the energy bound ``v^2 <= 2 k g (z_release - z)`` holds at every instant
(``ScenarioConfig.max_speed_at``).

The robot does not push the ball: contact is reported (``contact``) and the ball passes
through; a run that touches the ball has failed anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from go2_safety.errors import InputError
from go2_safety.scene.footprint import footprint_clearance
from go2_safety.scene.scenario import ScenarioConfig


@dataclass(frozen=True)
class WorldState:
    """Ground truth at time ``t`` [s]. Positions in the world frame [m], velocities [m/s]."""

    t: float
    ball_position: np.ndarray  # (3,) centre [m]
    ball_velocity: np.ndarray  # (3,) [m/s]
    ball_phase: str  # held | ramp | floor | stopped
    robot_pose: np.ndarray  # (3,) x [m], y [m], yaw [rad]
    robot_velocity: np.ndarray  # (3,) vx, vy [m/s], yaw rate [rad/s]
    ball_robot_clearance: float  # distance from the ball surface to the robot footprint rectangle [m] (<0: overlap)

    @property
    def contact(self) -> bool:
        return self.ball_robot_clearance <= 0.0


def ramp_geometry(sc: ScenarioConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(release centre (3,), unit slope direction of the centre's motion (3,), floor start centre (3,)).

    The centre moves from the release point along the slope direction for
    ``sc.release_distance`` metres to the floor start (centre at height r, a distance
    ``r tan(theta / 2)`` past the foot edge), where it continues on the floor.
    """
    ramp, r = sc.ramp, sc.ball.radius
    th = ramp.slope
    d2 = ramp.direction
    foot = np.array(ramp.foot, dtype=float) + ramp.lateral * sc.launch_offset
    down = np.array([d2[0] * math.cos(th), d2[1] * math.cos(th), -math.sin(th)])
    ahead = r * math.tan(0.5 * th)
    floor_start = np.array([foot[0] + d2[0] * ahead, foot[1] + d2[1] * ahead, r])
    release = floor_start - down * sc.release_distance
    return release, down, floor_start


class World:
    """The scene's state and its :meth:`step`. Deterministic: no randomness after construction."""

    def __init__(self, scenario: ScenarioConfig, max_substep: float = 1e-3) -> None:
        if not (0.0 < max_substep <= 0.01):
            raise InputError(f"max_substep must be in (0, 0.01] s, got {max_substep}")
        self.scenario = scenario
        self.max_substep = float(max_substep)
        self._release, self._down, self._floor_start = ramp_geometry(scenario)
        self.t = 0.0
        self._phase = "held"
        self._s = 0.0  # distance travelled along the slope [m]
        self._v_ramp = scenario.release_speed  # 0: released at rest
        self._p = self._release.copy()
        self._v = np.zeros(3)
        self._robot_pose = np.array([*scenario.robot_start, scenario.robot_yaw], dtype=float)
        self._robot_vel = np.zeros(3)

    # --- robot ------------------------------------------------------------------------
    def set_robot_pose(self, pose: np.ndarray | tuple[float, float, float],
                       velocity: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Set the robot body pose (x [m], y [m], yaw [rad]) and velocity (vx, vy [m/s], wz [rad/s])."""
        p = np.asarray(pose, dtype=float)
        v = np.asarray(velocity, dtype=float)
        if p.shape != (3,) or v.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(v).all()):
            raise InputError(f"robot pose and velocity must be finite arrays of shape (3,), got {p.shape}, {v.shape}")
        self._robot_pose, self._robot_vel = p.copy(), v.copy()

    # --- ball -------------------------------------------------------------------------
    def step(self, dt: float) -> WorldState:
        """Advance by dt [s] (> 0) and return the new state."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise InputError(f"dt must be a positive number of seconds, got {dt}")
        n = max(1, math.ceil(dt / self.max_substep - 1e-9))
        h = dt / n
        for _ in range(n):
            self._substep(h)
            self.t += h
        return self.state()

    def _substep(self, h: float) -> None:
        sc = self.scenario
        if self._phase == "held":
            wait = sc.release_time - self.t
            if wait >= h:
                return
            self._phase = "ramp"
            self._v = self._down * self._v_ramp
            h -= max(wait, 0.0)
        if self._phase == "ramp":
            a, left = sc.ramp_acceleration, sc.release_distance - self._s
            v = self._v_ramp
            if v * h + 0.5 * a * h * h < left:
                self._s += v * h + 0.5 * a * h * h
                self._v_ramp = v + a * h
                self._p = self._release + self._down * self._s
                self._v = self._down * self._v_ramp
                return
            tau = (-v + math.sqrt(v * v + 2.0 * a * left)) / a  # time to the foot
            speed = v + a * tau
            self._phase = "floor"
            self._p = self._floor_start.copy()
            d2 = sc.ramp.direction
            self._v = np.array([d2[0] * speed, d2[1] * speed, 0.0])
            h -= tau
        if self._phase == "floor":
            self._roll(h)

    def _roll(self, h: float) -> None:
        """Floor rolling for h seconds with wall bounces located inside the interval."""
        sc = self.scenario
        a, e, r = sc.floor_deceleration, sc.wall_restitution, sc.ball.radius
        xmin, ymin, xmax, ymax = sc.safe_region
        lo = np.array([xmin + r, ymin + r])
        hi = np.array([xmax - r, ymax - r])
        for _ in range(8):  # at most a few bounces per sub-step
            p, v = self._p[:2], self._v[:2]
            speed = float(np.hypot(*v))
            if speed <= 0.0:
                self._phase = "stopped"
                self._v = np.zeros(3)
                return
            u = v / speed
            t_stop = speed / a if a > 0.0 else math.inf
            hh = min(h, t_stop)
            # first wall the straight path s(t) = speed t - a t^2 / 2 reaches within hh
            t_hit, axis = hh, -1
            for i in range(2):
                if u[i] > 0.0:
                    gap = (hi[i] - p[i]) / u[i]
                elif u[i] < 0.0:
                    gap = (lo[i] - p[i]) / u[i]
                else:
                    continue
                gap = max(gap, 0.0)
                t_gap = _time_to_distance(speed, a, gap)
                if t_gap is not None and t_gap < t_hit:
                    t_hit, axis = t_gap, i
            dist = speed * t_hit - 0.5 * a * t_hit * t_hit
            new_speed = speed - a * t_hit
            self._p = np.array([p[0] + u[0] * dist, p[1] + u[1] * dist, r])
            self._v = np.array([u[0] * new_speed, u[1] * new_speed, 0.0])
            h -= t_hit
            if axis >= 0:
                self._p[axis] = lo[axis] if u[axis] < 0.0 else hi[axis]
                self._v[axis] *= -e
            if t_hit >= t_stop:
                self._phase = "stopped"
                self._v = np.zeros(3)
                return
            if h <= 1e-12:
                return

    def state(self) -> WorldState:
        sc = self.scenario
        clear = footprint_clearance(self._p[:2], sc.ball.radius, self._robot_pose, sc.robot_size[0], sc.robot_size[1])
        return WorldState(
            t=self.t,
            ball_position=self._p.copy(),
            ball_velocity=self._v.copy(),
            ball_phase=self._phase,
            robot_pose=self._robot_pose.copy(),
            robot_velocity=self._robot_vel.copy(),
            ball_robot_clearance=clear,
        )


def _time_to_distance(speed: float, a: float, dist: float) -> float | None:
    """Smallest t >= 0 with speed t - a t^2 / 2 = dist, or None if the ball stops first."""
    if a <= 0.0:
        return dist / speed
    disc = speed * speed - 2.0 * a * dist
    if disc < 0.0:
        return None
    return (speed - math.sqrt(disc)) / a
