"""The Go2 dodgeball experiment (paper Sec. V) as a typed, frozen scenario description.

World frame: x right, y up (away from the camera's bottom image edge), z up, metres; the
floor is z = 0. The arena walls stand just outside ``safe_region`` so that their inner
faces bound it. A ramp of fixed height sends a dodgeball toward the robot, which holds
``robot_start`` = (1.75, 2.75) m as in the paper.

A ball rolling without slipping has the effective acceleration factor
``k = 1 / (1 + I / (m r^2))``. A dodgeball is a thin rubber shell: I = 2/3 m r^2, k = 0.6
(``ball.inertia_ratio``; 2/5 would be a solid ball). On the ramp (slope angle theta) its
centre accelerates along the slope by ``a_ramp = k g (sin theta - c_rr cos theta)``; on the
floor it decelerates by ``a_floor = k g c_rr``.

The ball is released **at rest** (paper Sec. V: "a fixed-height ramp"): ``release_height``
is the height of its contact point on the ramp surface. Its centre then drops by
``drop = release_height - r (1 - cos theta)`` until the ball meets the floor (the foot has a
short fillet: the ball turns onto the floor keeping its speed, its centre at height r), so
the speed at the foot is ``v_foot = sqrt(2 k g drop (1 - c_rr cot theta))``, without friction
``sqrt(2 g drop / (1 + 2/3)) = sqrt(6 g drop / 5)``. ``foot_speed`` is derived from it; a
scenario may give ``foot_speed`` instead, and is then released at the height that gives it
(refused when the ramp is too low for it). Trials draw ``randomize.release_height``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from go2_safety.errors import ConfigError
from go2_safety.config._base import (NonNegFloat, PositiveFloat, Region, Section, Vec2, in_region, read_yaml,
                                     validate_mapping)


DEFAULT_RELEASE_HEIGHT = 0.70  # [m]: 2.77 m/s at the foot of the default ramp


class RampConfig(Section):
    """A straight ramp whose lower edge (the foot) lies on the floor."""

    foot: Vec2 = Field((1.75, 0.75), description="centre of the ramp's lower edge on the floor (x, y) [m]")
    heading: float = Field(math.pi / 2, description="direction the ball rolls off the foot, from +x toward +y [rad]")
    height: PositiveFloat = Field(0.80, description="height of the ramp's top edge [m]")
    length: PositiveFloat = Field(0.52, description="horizontal length from top edge to foot [m]")
    width: PositiveFloat = Field(0.40, description="ramp width across the rolling direction [m]")

    @property
    def slope(self) -> float:
        """Slope angle theta [rad]."""
        return math.atan2(self.height, self.length)

    @property
    def slope_length(self) -> float:
        """Length along the slope surface [m]."""
        return math.hypot(self.height, self.length)

    @property
    def direction(self) -> np.ndarray:
        """Unit horizontal rolling direction, shape (2,)."""
        return np.array([math.cos(self.heading), math.sin(self.heading)])

    @property
    def lateral(self) -> np.ndarray:
        """Unit horizontal direction across the ramp (direction rotated by +90 deg), shape (2,)."""
        return np.array([-math.sin(self.heading), math.cos(self.heading)])

    def corners(self) -> np.ndarray:
        """The ramp's top surface, shape (4, 3) [m]: foot-left, foot-right, top-right, top-left."""
        f = np.array(self.foot, dtype=float)
        d, n = self.direction, self.lateral
        w = 0.5 * self.width
        top = f - d * self.length
        pts = [(f + n * w, 0.0), (f - n * w, 0.0), (top - n * w, self.height), (top + n * w, self.height)]
        return np.array([[p[0], p[1], z] for p, z in pts])


class BallConfig(Section):
    radius: PositiveFloat = Field(0.11, description="dodgeball radius [m]")
    inertia_ratio: float = Field(2.0 / 3.0, ge=0.0, le=1.0, description="I / (m r^2): 2/3 thin shell, 2/5 solid [-]")
    colour_bgr: tuple[int, int, int] = Field((40, 40, 215), description="ball colour as drawn (B, G, R) [0-255]")

    @property
    def k(self) -> float:
        """Rolling acceleration factor 1 / (1 + I/(m r^2)) [-]."""
        return 1.0 / (1.0 + self.inertia_ratio)


class RandomizationConfig(Section):
    """Ranges that :meth:`ScenarioConfig.sample` draws from (uniformly)."""

    release_height: tuple[PositiveFloat, PositiveFloat] = Field(
        (0.40, 0.75), description="height of the ball's contact point on the ramp at release [m] (sets the foot "
        "speed; above 0.75 m the overhead camera no longer sees the held ball whole)"
    )
    heading_jitter: NonNegFloat = Field(0.15, description="ramp heading = nominal +- this [rad]")
    launch_offset: NonNegFloat = Field(0.08, description="lateral release offset = +- this [m]")


class DistractorConfig(Section):
    """A static object drawn into the scene that is not an obstacle (a mat, a parked ball)."""

    kind: Literal["ball", "mat", "shell"] = Field("ball", description="sphere on the floor, flat mat, or dome [-]")
    centre: Vec2 = Field(description="floor position of its centre (x, y) [m]")
    size: tuple[PositiveFloat, PositiveFloat] = Field(
        (0.22, 0.22), description="ball: diameter (twice); mat and shell: length, width [m]")
    height: NonNegFloat = Field(0.08, description="shell dome height [m] (ignored otherwise)")
    yaw: float = Field(0.0, description="heading of the length axis from +x [rad]")
    colour_bgr: tuple[int, int, int] = Field((40, 40, 215), description="colour (B, G, R) [0-255]")


class RenderConfig(Section):
    """Camera effects of the rendered overhead view (the camera geometry is ``camera`` in the main config)."""

    exposure_s: NonNegFloat = Field(1.0 / 240.0, description="shutter time; the ball is blurred over it [s]")
    noise_sigma: NonNegFloat = Field(3.0, description="Gaussian sensor noise std-dev [8-bit levels]")
    vignetting: float = Field(0.25, ge=0.0, le=0.9, description="brightness loss at the image corners [-]")
    light_gradient: float = Field(0.10, ge=0.0, le=0.5, description="left-to-right brightness ramp [-]")
    seed: int = Field(0, ge=0, description="seed of the floor texture and the noise [-]")
    # --- variations (go2_safety.scene.variations); the defaults draw the plain scene ---
    floor_texture: Literal["tiles", "wood", "speckle", "plain"] = Field(
        "tiles", description="floor pattern: foam tiles, wood planks, speckled vinyl or plain [-]")
    floor_bgr: tuple[int, int, int] = Field((150, 128, 112), description="mean floor colour (B, G, R) [0-255]")
    brightness: float = Field(1.0, ge=0.3, le=2.0, description="global exposure gain [-]")
    white_balance: tuple[float, float, float] = Field(
        (1.0, 1.0, 1.0), description="per-channel gains (B, G, R) of the camera's white balance [-]")
    exposure_drift: float = Field(
        0.0, ge=0.0, le=0.5, description="amplitude of a slow sinusoidal exposure drift (0.15 = +-15 %) [-]")
    white_balance_drift: float = Field(
        0.0, ge=0.0, le=0.3, description="amplitude of a slow blue/red gain drift in opposite senses [-]")
    drift_period_s: PositiveFloat = Field(4.0, description="period of the exposure and white-balance drifts [s]")
    shadows: float = Field(0.0, ge=0.0, le=0.8, description="darkness of the soft cast shadows (0: none) [-]")
    light_slope: Vec2 = Field(
        (0.35, 0.25), description="horizontal shadow offset per metre of height (x, y): the light's direction [-]")
    obstacle_shape: Literal["sphere", "shell"] = Field(
        "sphere", description="the moving obstacle: the ball, or a toy turtle shell (flattened elliptical dome) [-]")
    shell_size: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(
        (0.36, 0.26, 0.09), description="turtle shell length, width, dome height [m]")
    distractors: tuple[DistractorConfig, ...] = Field((), description="static objects that are not obstacles [-]")


class ScenarioConfig(Section):
    """One run of the dodgeball experiment; every field has the paper-like default."""

    safe_region: Region = Field(
        (0.05, 0.05, 3.55, 3.55), description="(xmin, ymin, xmax, ymax) bounded by the walls' inner faces [m]"
    )
    wall_thickness: PositiveFloat = Field(0.05, description="wall thickness [m]")
    wall_height: PositiveFloat = Field(0.25, description="wall height [m]")
    robot_start: Vec2 = Field((1.75, 2.75), description="where the robot stands and holds (paper Sec. V) [m]")
    robot_yaw: float = Field(0.0, description="initial body heading, from +x [rad]")
    robot_size: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(
        (0.74, 0.37, 0.40), description="Go2 body length, width, top height above the floor [m]"
    )
    ramp: RampConfig = Field(default_factory=RampConfig)
    ball: BallConfig = Field(default_factory=BallConfig)
    release_height: float | None = Field(
        None, gt=0.0, description="height of the ball's contact point on the ramp, released at rest [m] (None: 0.70 m "
        "unless foot_speed is given)"
    )
    foot_speed: float | None = Field(
        None, ge=0.1, le=10.0, description="speed at the ramp foot [m/s]: derived from release_height, or give it "
        "instead of release_height"
    )
    release_speed: NonNegFloat = Field(
        0.0, description="along-slope speed given at release, a push [m/s]; 0: at rest, as the paper's ramp (the "
        "experiment's ground-truth check refuses anything else; rendering tests use it for fast balls)"
    )
    launch_offset: float = Field(0.0, description="lateral release offset across the ramp [m]")
    release_time: NonNegFloat = Field(0.25, description="time the ball is let go [s]")
    rolling_friction: float = Field(0.03, ge=0.0, le=1.0, description="rolling resistance coefficient c_rr [-]")
    wall_restitution: float = Field(0.7, ge=0.0, le=1.0, description="normal restitution of ball-wall bounces [-]")
    gravity: PositiveFloat = Field(9.81, description="[m/s^2]")
    randomize: RandomizationConfig = Field(default_factory=RandomizationConfig)
    render: RenderConfig = Field(default_factory=RenderConfig)

    @model_validator(mode="after")
    def _check(self) -> "ScenarioConfig":
        xmin, ymin, xmax, ymax = self.safe_region
        if not in_region(self.robot_start, self.safe_region):
            raise ValueError("robot_start must lie inside safe_region")
        corners = self.ramp.corners()
        r = self.ball.radius
        if (corners[:, 0].min() < xmin or corners[:, 0].max() > xmax
                or corners[:, 1].min() < ymin or corners[:, 1].max() > ymax):
            raise ValueError("the ramp must lie inside safe_region: move ramp.foot or shorten ramp.length")
        if abs(self.launch_offset) > 0.5 * self.ramp.width - r:
            raise ValueError(f"|launch_offset| must be <= ramp.width/2 - ball.radius = {0.5 * self.ramp.width - r:.3f} m")
        if self.ramp_acceleration <= 0.0:
            raise ValueError("the ball cannot roll down this ramp: raise ramp.height or lower rolling_friction")
        if self.release_height is None:
            h = DEFAULT_RELEASE_HEIGHT if self.foot_speed is None else self.release_height_for(self.foot_speed)
        else:
            h = self.release_height
        self._check_height(h, "release_height")
        v = self.foot_speed_for(h)
        if self.foot_speed is not None and abs(v - self.foot_speed) > 1e-6:
            raise ValueError(f"foot_speed {self.foot_speed} m/s and release_height {h} m disagree "
                             f"(that height gives {v:.4f} m/s): give one of them")
        object.__setattr__(self, "release_height", float(h))
        object.__setattr__(self, "foot_speed", float(v))
        lo, hi = self.randomize.release_height
        if lo > hi:
            raise ValueError("randomize.release_height must be (low, high) with low <= high")
        return self

    def _check_height(self, h: float, name: str) -> None:
        lo = self.ball.radius * (1.0 - math.cos(self.ramp.slope))
        if not (lo < h <= self.ramp.height):
            raise ValueError(f"{name} {h} m must lie in ({lo:.3f}, ramp.height = {self.ramp.height}] m: the ball is "
                             "placed on the ramp, at rest, above the point where it meets the floor")

    # --- derived ramp kinematics -------------------------------------------------------
    @property
    def ramp_acceleration(self) -> float:
        """a_ramp = k g (sin theta - c_rr cos theta): along-slope acceleration of the centre [m/s^2]."""
        th = self.ramp.slope
        return self.ball.k * self.gravity * (math.sin(th) - self.rolling_friction * math.cos(th))

    @property
    def floor_deceleration(self) -> float:
        """a_floor = k g c_rr: deceleration of a ball rolling on the floor [m/s^2]."""
        return self.ball.k * self.gravity * self.rolling_friction

    @property
    def drop(self) -> float:
        """Drop of the ball's centre from release to the floor, release_height - r (1 - cos theta) [m]."""
        return self.drop_for(self.release_height)

    def drop_for(self, release_height: float) -> float:
        return release_height - self.ball.radius * (1.0 - math.cos(self.ramp.slope))

    @property
    def release_distance(self) -> float:
        """Distance the centre rolls along the slope from release (at rest) to the floor, drop / sin theta [m]."""
        return self.drop / math.sin(self.ramp.slope)

    def foot_speed_for(self, release_height: float) -> float:
        """Speed at the ramp foot of a ball released at this contact height with ``release_speed`` [m/s]."""
        s = self.drop_for(release_height) / math.sin(self.ramp.slope)
        return math.sqrt(max(0.0, self.release_speed**2 + 2.0 * self.ramp_acceleration * s))

    def release_height_for(self, foot_speed: float) -> float:
        """The release (contact) height that gives ``foot_speed`` [m/s] at the foot [m]; ValueError if the ramp is too low."""
        th = self.ramp.slope
        if foot_speed < self.release_speed:
            raise ValueError(f"foot_speed {foot_speed} m/s is below release_speed {self.release_speed} m/s")
        h = ((foot_speed**2 - self.release_speed**2) / (2.0 * self.ramp_acceleration) * math.sin(th)
             + self.ball.radius * (1.0 - math.cos(th)))
        if h > self.ramp.height + 1e-12:
            raise ValueError(f"foot_speed {foot_speed} m/s needs a release height of {h:.3f} m, above ramp.height = "
                             f"{self.ramp.height} m (at most {self.foot_speed_for(self.ramp.height):.2f} m/s): "
                             "raise ramp.height or ask for less speed")
        return h

    def max_speed_at(self, centre_height: float) -> float:
        """Energy bound: the fastest the ball can move with its centre at this height [m/s].

        A ball rolling without slipping from rest converts its centre's drop into
        m v^2 / 2 (1 + I / (m r^2)), so v <= sqrt(2 k g (z_release - z)); friction and wall
        bounces only lose energy.
        """
        z0 = self.ramp_release_centre_height
        return math.sqrt(max(0.0, 2.0 * self.ball.k * self.gravity * (z0 - centre_height)))

    @property
    def ramp_release_centre_height(self) -> float:
        """Height of the ball's centre at release: release_height + r cos theta [m]."""
        return self.release_height + self.ball.radius * math.cos(self.ramp.slope)

    # --- randomisation and loading -----------------------------------------------------
    def sample(self, seed: int) -> "ScenarioConfig":
        """A copy with release height, ramp heading and launch offset drawn from ``randomize`` (deterministic in seed)."""
        rng = np.random.default_rng(seed)
        rz = self.randomize
        for h in rz.release_height:
            try:
                self._check_height(h, "randomize.release_height")
            except ValueError as err:
                raise ConfigError(f"sample(seed={seed}): {err}") from None
        height = float(rng.uniform(*rz.release_height))
        heading = float(self.ramp.heading + rng.uniform(-rz.heading_jitter, rz.heading_jitter))
        max_off = max(0.0, 0.5 * self.ramp.width - self.ball.radius)
        offset = float(np.clip(rng.uniform(-rz.launch_offset, rz.launch_offset), -max_off, max_off))
        data = self.model_dump()
        data.update(release_height=height, foot_speed=None, launch_offset=offset)
        data["ramp"]["heading"] = heading
        return scenario_from_dict(data, f"sample(seed={seed})")


def scenario_from_dict(data: dict | None, source: str = "scenario") -> ScenarioConfig:
    """Validate a mapping into a :class:`ScenarioConfig`; errors name the field."""
    return validate_mapping(ScenarioConfig, data, source, "scenario")


def load_scenario(path: str | Path) -> ScenarioConfig:
    """Read a scenario YAML file (every key optional; see ``configs/scenarios/dodgeball.yaml``)."""
    return scenario_from_dict(read_yaml(path, "scenario"), str(path))
