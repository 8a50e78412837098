"""Robot link: Zenoh session, key expressions, command streaming, watchdog, e-stop."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from go2_safety.config._base import NonNegFloat, PositiveFloat, Section

#: Longest a watchdog may wait for a fresh command, state, frame or heartbeat [s]: the Go2
#: keeps a Move for 1 s by itself, so a longer limit would watch nothing.
MAX_STALE_S = 1.0
#: Documented Go2 Move limits: (low, high) for vx [m/s], vy [m/s], vyaw [rad/s] (the bridge's clamp,
#: ``bridge.requests``, and the body limits below; here because config imports nothing of the bridge).
GO2_LIMITS = {"vx": (-2.5, 3.8), "vy": (-1.0, 1.0), "vyaw": (-4.0, 4.0)}
#: Command / state stream rates [Hz]: at least 20 (a Move every 50 ms), at most 1000.
MIN_RATE_HZ, MAX_RATE_HZ = 20.0, 1000.0


class EStopConfig(Section):
    enabled: bool = Field(False, description="watch a CAN e-stop heartbeat")
    interface: str = Field("socketcan", description="python-can interface ('socketcan', 'virtual', ...)")
    channel: str = Field("can0", description="python-can channel")
    arbitration_id: int = Field(0x0E5, ge=0, le=0x1FFFFFFF, description="heartbeat frame id")
    period_s: float = Field(0.02, gt=0.0, le=MAX_STALE_S, description="expected heartbeat period [s]")
    timeout_s: float = Field(0.1, gt=0.0, le=MAX_STALE_S, description="heartbeat lost after this (<= 1 s) [s]")
    pressed_byte: int = Field(0, ge=0, le=7, description="byte holding the pressed bit")
    pressed_bit: int = Field(0, ge=0, le=7, description="bit set while pressed")
    action: Literal["damp", "stop_move"] = Field("damp", description="request sent on e-stop")

    @model_validator(mode="after")
    def _check(self) -> "EStopConfig":
        if self.period_s >= self.timeout_s:
            raise ValueError(f"timeout_s ({self.timeout_s} s) must exceed the heartbeat period_s ({self.period_s} s)")
        return self


class TlsConfig(Section):
    root_ca_certificate: str = Field("", description="PEM file of the CA")
    listen_certificate: str = Field("", description="PEM certificate presented when listening")
    listen_private_key: str = Field("", description="PEM key for listen_certificate")
    connect_certificate: str = Field("", description="PEM certificate presented when connecting (mTLS)")
    connect_private_key: str = Field("", description="PEM key for connect_certificate")
    enable_mtls: bool = Field(False, description="require client certificates")


class SimGo2Config(Section):
    """The simulated Go2 (``go2-safety sim-go2``): how it tracks a Move, what it publishes."""

    lag_s: float = Field(0.15, gt=0.0, le=5.0, description="first-order velocity tracking time constant [s]")
    latency_s: float = Field(0.02, ge=0.0, le=1.0, description="request -> actuation transport latency [s]")
    accel_limit: PositiveFloat = Field(3.0, description="linear acceleration bound (vector norm) [m/s^2]")
    yaw_accel_limit: PositiveFloat = Field(8.0, description="yaw acceleration bound [rad/s^2]")
    hold_s: float = Field(1.0, gt=0.0, le=10.0, description="a Move is kept this long, then zero velocity [s]")
    rate_hz: float = Field(200.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ, description="SportModeState_ publish rate (real-time mode) [Hz]")
    max_substep_s: float = Field(0.005, gt=0.0, le=0.1, description="integration substep bound [s]")
    initial_pose: tuple[float, float, float] = Field(
        (1.75, 2.75, 0.0), description="start pose x [m], y [m], yaw [rad] in the arena frame"
    )
    body_height: float = Field(0.32, gt=0.0, le=2.0, description="reported standing body height [m]")
    auto_rearm: bool = Field(
        False, description="simulator only: resume after a fault stop without an operator re-arm "
        "(honoured only by links built with simulator=True, never by `go2-safety guard`)")
    odom_origin: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="arena pose (x [m], y [m], yaw [rad]) of the odometry frame's origin; "
                                     "SportModeState_ reports the pose in that frame (zeros: odometry = arena)")
    odom_at_boot: bool = Field(False, description="the odometry origin is the boot pose, as on a real Go2 (overrides odom_origin)")


_SPEED_CAP = {"vx_limit": 5.0, "vy_limit": 5.0, "vyaw_limit": 10.0}  # [m/s], [m/s], [rad/s]


class PlausibilityConfig(Section):
    """Limits a real Go2 state stays within; states beyond them are rejected (counted, logged)."""

    max_abs_position: PositiveFloat = Field(100.0, description="|x|, |y| in the odometry frame [m]")
    max_speed: PositiveFloat = Field(5.0, description="planar speed (Go2 top speed 3.8 m/s) [m/s]")
    max_yaw_rate: PositiveFloat = Field(8.0, description="|yaw rate| [rad/s]")
    max_body_height: PositiveFloat = Field(1.0, description="body height [m]")
    jump_margin: NonNegFloat = Field(0.05, description="position jump allowance beyond max_speed * elapsed [m]")
    relocate_after: int = Field(10, ge=2, le=1000, description="consistent states after a jump that make it a "
                                "relocation (accepted, and a fault stop) [-]")


class GuardConfig(Section):
    """`go2-safety guard`: the only writer of sport requests, beside zenoh-bridge-dds on the robot."""

    prefix: str = Field("go2_safety/guard", description="key prefix: command, status, events, state, rearm")
    listen: tuple[str, ...] = Field(("tcp/127.0.0.1:7448",), description="where the guard listens for planners")
    connect: tuple[str, ...] = Field(("tcp/127.0.0.1:7448",), description="where a planner (`run`) finds the guard")
    status_hz: float = Field(20.0, ge=5.0, le=MAX_RATE_HZ,
                             description="status publish rate, >= 5 Hz (the planner calls the guard lost after 5 periods) [Hz]")
    start_armed: bool = Field(False, description="arm at start (else the first `run` / `go2-safety rearm` arms)")


class BridgeConfig(Section):
    mode: Literal["peer", "client"] = Field("peer", description="Zenoh session mode")
    listen: tuple[str, ...] = Field((), description="Zenoh listen endpoints, e.g. tcp/127.0.0.1:7447")
    connect: tuple[str, ...] = Field(("tcp/127.0.0.1:7447",), description="Zenoh connect endpoints")
    key_preset: Literal["zenoh-bridge-dds", "zenoh-bridge-ros2dds", "custom"] = Field(
        "zenoh-bridge-dds", description="default key expressions for the bridge in use"
    )
    scope: str = Field("", description="zenoh-bridge-dds --scope prefix (empty: none)")
    request_key: str = Field("", description="override of the request key (empty: from preset)")
    response_key: str = Field("", description="override of the response key (empty: from preset)")
    state_key: str = Field("", description="override of the state key (empty: from preset)")
    rate_hz: float = Field(100.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ, description="Move streaming rate (20-1000) [Hz]")
    stale_s: float = Field(0.2, gt=0.0, le=MAX_STALE_S, description="planner command older than this -> stop (<= 1 s) [s]")
    state_stale_s: float = Field(0.2, gt=0.0, le=MAX_STALE_S, description="robot state older than this -> stop (<= 1 s) [s]")
    vx_limit: tuple[float, float] = Field((-1.5, 1.5), description="body vx command range [m/s]")
    vy_limit: tuple[float, float] = Field((-1.0, 1.0), description="body vy command range [m/s]")
    vyaw_limit: tuple[float, float] = Field((-2.0, 2.0), description="yaw rate command range [rad/s]")
    accel_limit: PositiveFloat = Field(4.0, description="command change limit (norm of vx, vy) [m/s^2]")
    yaw_accel_limit: PositiveFloat = Field(8.0, description="yaw-rate command change limit [rad/s^2]")
    stop_resend_s: float = Field(0.5, gt=0.0, le=MAX_STALE_S, description="while stopped, repeat StopMove/Damp this often [s]")
    stop_on_lost_peer: bool = Field(True, description="stop when no robot subscribes to the request key")
    zenoh_config: str = Field("", description="JSON5 Zenoh config file used as the base (TLS, ACL); empty: none")
    insecure: bool = Field(False, description="allow listening on all interfaces without TLS")
    tls: TlsConfig | None = Field(None, description="TLS/mTLS settings (None: plain TCP)")
    estop: EStopConfig = Field(default_factory=EStopConfig)
    sim: SimGo2Config = Field(default_factory=SimGo2Config)
    guard: GuardConfig = Field(default_factory=GuardConfig)
    plausibility: PlausibilityConfig = Field(default_factory=PlausibilityConfig)

    def body_limits(self) -> dict[str, tuple[float, float]]:
        """The body-frame command ranges the bridge clamps every Move to: the tighter of the
        Go2's own limits (:data:`GO2_LIMITS`) and ``vx_limit``, ``vy_limit``,
        ``vyaw_limit`` ([m/s], [m/s], [rad/s]). The one place both the streamer's clamp and
        the planner's input box (``go2_safety.experiment.pipeline.planner_input_box``) come from."""
        def tighter(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
            return max(a[0], b[0]), min(a[1], b[1])

        return {"vx": tighter(GO2_LIMITS["vx"], self.vx_limit), "vy": tighter(GO2_LIMITS["vy"], self.vy_limit),
                "vyaw": tighter(GO2_LIMITS["vyaw"], self.vyaw_limit)}

    @model_validator(mode="after")
    def _check(self) -> "BridgeConfig":
        for name in ("vx_limit", "vy_limit", "vyaw_limit"):
            lo, hi = getattr(self, name)
            if not lo <= 0.0 <= hi:
                raise ValueError(f"{name} must contain 0 as (low, high) with low <= 0 <= high")
            if max(-lo, hi) > _SPEED_CAP[name]:
                raise ValueError(f"{name} must lie within +-{_SPEED_CAP[name]} (the Go2 cannot go faster), got {(lo, hi)}")
        if not (self.listen or self.connect):
            raise ValueError("give at least one listen or connect endpoint")
        return self
