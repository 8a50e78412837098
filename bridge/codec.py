"""CDR encode/decode of the sport-service messages, and the decoded robot state.

Payloads are what zenoh-bridge-dds forwards: a 4-byte encapsulation header
(``00 01 00 00`` = CDR little endian; ``00 00 00 00`` = big endian is accepted on
decode) followed by XCDR1 data. Anything else raises :class:`WireError`, never a
pycdr2 or struct traceback, so callers can count and drop malformed samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pycdr2 import Endianness

from bridge.idl import IMUState_, Request_, Response_, SportModeState_, SportModeStateNoPath_, TimeSpec_
from go2_safety.errors import InputError

#: Sizes of a serialized SportModeState_ with the header [bytes].
STATE_SIZE = 516
STATE_SIZE_NO_PATH = 236
_CDR_HEADERS = (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00")  # CDR_LE, CDR_BE (XCDR1 plain)


class WireError(InputError):
    """A payload is not a valid XCDR1 message of the expected type."""


def _check_header(payload: bytes, what: str) -> None:
    if len(payload) < 4 or bytes(payload[:2]) + b"\x00\x00" not in _CDR_HEADERS:
        head = bytes(payload[:4]).hex(" ") or "empty"
        raise WireError(
            f"{what}: payload ({len(payload)} bytes) does not start with an XCDR1 CDR "
            f"encapsulation header 00 01 00 00 (got {head}); is the sender a DDS/XCDR1 writer?"
        )


def _decode(cls, payload: bytes, what: str):
    _check_header(payload, what)
    try:
        return cls.deserialize(bytes(payload), has_header=True)
    except Exception as err:  # pycdr2 raises struct.error, IndexError, UnicodeDecodeError, ...
        raise WireError(f"{what}: malformed CDR payload of {len(payload)} bytes ({type(err).__name__}: {err})") from None


def encode(msg: Request_ | Response_ | SportModeState_ | SportModeStateNoPath_) -> bytes:
    """Serialize a message as XCDR1 little endian with the encapsulation header."""
    return msg.serialize(endianness=Endianness.Little, use_version_2=False)


def decode_request(payload: bytes) -> Request_:
    return _decode(Request_, payload, "Request_")


def decode_response(payload: bytes) -> Response_:
    return _decode(Response_, payload, "Response_")


def decode_state(payload: bytes) -> SportModeState_ | SportModeStateNoPath_:
    """Decode a 516-byte SportModeState_ or a 236-byte one without ``path_point``."""
    n = len(payload)
    if n == STATE_SIZE:
        return _decode(SportModeState_, payload, "SportModeState_")
    if n == STATE_SIZE_NO_PATH:
        return _decode(SportModeStateNoPath_, payload, "SportModeState_")
    _check_header(payload, "SportModeState_")
    raise WireError(
        f"SportModeState_: payload has {n} bytes, expected {STATE_SIZE} (full) or "
        f"{STATE_SIZE_NO_PATH} (without path_point); check the state key expression"
    )


@dataclass(frozen=True, slots=True)
class RobotState:
    """The part of SportModeState_ the bridge uses, in SI units, odometry (world) frame.

    Attributes: stamp [s] (robot clock), x, y [m], yaw [rad] (imu_state.rpy[2]),
    vx, vy [m/s] (world frame), yaw_speed [rad/s], body_height [m], error_code and mode
    (sport state machine codes, e.g. 1001 Damping, 1013 Balance Standing).
    """

    stamp: float
    x: float
    y: float
    yaw: float
    vx: float
    vy: float
    yaw_speed: float
    body_height: float = 0.0
    error_code: int = 0
    mode: int = 0

    @classmethod
    def from_msg(cls, msg: SportModeState_ | SportModeStateNoPath_) -> "RobotState":
        return cls(
            stamp=msg.stamp.sec + 1e-9 * msg.stamp.nanosec,
            x=msg.position[0], y=msg.position[1], yaw=msg.imu_state.rpy[2],
            vx=msg.velocity[0], vy=msg.velocity[1], yaw_speed=msg.yaw_speed,
            body_height=msg.body_height, error_code=msg.error_code, mode=msg.mode,
        )

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.x, self.y, self.yaw, self.vx, self.vy, self.yaw_speed))

    def to_msg(self) -> SportModeState_:
        """A full 516-byte message: stamp, position, velocity, yaw (rpy, quaternion, gyro z)."""
        sec = math.floor(self.stamp)
        half = 0.5 * self.yaw
        imu = IMUState_(
            quaternion=[math.cos(half), 0.0, 0.0, math.sin(half)],
            gyroscope=[0.0, 0.0, self.yaw_speed], accelerometer=[0.0, 0.0, 9.81],
            rpy=[0.0, 0.0, self.yaw], temperature=40,
        )
        return SportModeState_(
            stamp=TimeSpec_(sec=int(sec), nanosec=min(int(round((self.stamp - sec) * 1e9)), 999_999_999)),
            error_code=self.error_code, imu_state=imu, mode=self.mode,
            position=[self.x, self.y, 0.0], body_height=self.body_height,
            velocity=[self.vx, self.vy, 0.0], yaw_speed=self.yaw_speed,
        )
