"""The unitree_sdk2 IDL types of the Go2 sport service, as pycdr2 structs.

Field order, types and type names follow unitree_sdk2 (``unitree_api::msg::dds_`` and
``unitree_go::msg::dds_``); all structs are ``@final`` and serialize as XCDR1 with the
4-byte encapsulation header, byte-compatible with what zenoh-bridge-dds forwards.
See ``/work/shared/go2_sport_api.md`` (repository docs) for the IDL text.

Sizes (with the header): a Move ``Request_`` whose parameter has 30 characters is 76 bytes,
a full ``SportModeState_`` is 516 bytes, ``SportModeStateNoPath_`` (ROS 2 definitions that
omit ``path_point``) is 236 bytes.
"""

# no "from __future__ import annotations": pycdr2 resolves the real annotation objects

from dataclasses import dataclass, field

import pycdr2.annotations as annotate
from pycdr2 import IdlStruct
from pycdr2.types import array, float32, int16, int32, int64, sequence, uint8, uint32

_API = "unitree_api.msg.dds_."
_GO = "unitree_go.msg.dds_."


@dataclass
@annotate.final
class RequestIdentity_(IdlStruct, typename=_API + "RequestIdentity_"):
    id: int64 = 0
    api_id: int64 = 0


@dataclass
@annotate.final
class RequestLease_(IdlStruct, typename=_API + "RequestLease_"):
    id: int64 = 0


@dataclass
@annotate.final
class RequestPolicy_(IdlStruct, typename=_API + "RequestPolicy_"):
    priority: int32 = 0
    noreply: bool = False


@dataclass
@annotate.final
class RequestHeader_(IdlStruct, typename=_API + "RequestHeader_"):
    identity: RequestIdentity_ = field(default_factory=RequestIdentity_)
    lease: RequestLease_ = field(default_factory=RequestLease_)
    policy: RequestPolicy_ = field(default_factory=RequestPolicy_)


@dataclass
@annotate.final
class Request_(IdlStruct, typename=_API + "Request_"):
    header: RequestHeader_ = field(default_factory=RequestHeader_)
    parameter: str = ""
    binary: sequence[uint8] = field(default_factory=list)


@dataclass
@annotate.final
class ResponseStatus_(IdlStruct, typename=_API + "ResponseStatus_"):
    code: int32 = 0


@dataclass
@annotate.final
class ResponseHeader_(IdlStruct, typename=_API + "ResponseHeader_"):
    identity: RequestIdentity_ = field(default_factory=RequestIdentity_)
    status: ResponseStatus_ = field(default_factory=ResponseStatus_)


@dataclass
@annotate.final
class Response_(IdlStruct, typename=_API + "Response_"):
    header: ResponseHeader_ = field(default_factory=ResponseHeader_)
    data: str = ""
    binary: sequence[uint8] = field(default_factory=list)


@dataclass
@annotate.final
class TimeSpec_(IdlStruct, typename=_GO + "TimeSpec_"):
    sec: int32 = 0
    nanosec: uint32 = 0


def _zeros(n: int, value: float = 0.0):
    return field(default_factory=lambda: [value] * n)


@dataclass
@annotate.final
class IMUState_(IdlStruct, typename=_GO + "IMUState_"):
    quaternion: array[float32, 4] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])  # w, x, y, z
    gyroscope: array[float32, 3] = _zeros(3)  # [rad/s]
    accelerometer: array[float32, 3] = _zeros(3)  # [m/s^2]
    rpy: array[float32, 3] = _zeros(3)  # roll, pitch, yaw [rad]
    temperature: uint8 = 0


@dataclass
@annotate.final
class PathPoint_(IdlStruct, typename=_GO + "PathPoint_"):
    t_from_start: float32 = 0.0
    x: float32 = 0.0
    y: float32 = 0.0
    yaw: float32 = 0.0
    vx: float32 = 0.0
    vy: float32 = 0.0
    vyaw: float32 = 0.0


@dataclass
@annotate.final
class SportModeStateNoPath_(IdlStruct, typename=_GO + "SportModeState_"):
    """``SportModeState_`` without ``path_point`` (236 bytes): some ROS 2 definitions."""

    stamp: TimeSpec_ = field(default_factory=TimeSpec_)
    error_code: uint32 = 0
    imu_state: IMUState_ = field(default_factory=IMUState_)
    mode: uint8 = 0
    progress: float32 = 0.0
    gait_type: uint8 = 0
    foot_raise_height: float32 = 0.0
    position: array[float32, 3] = _zeros(3)  # odometry frame [m]
    body_height: float32 = 0.0  # [m]
    velocity: array[float32, 3] = _zeros(3)  # odometry frame [m/s]
    yaw_speed: float32 = 0.0  # [rad/s]
    range_obstacle: array[float32, 4] = _zeros(4)
    foot_force: array[int16, 4] = field(default_factory=lambda: [0] * 4)
    foot_position_body: array[float32, 12] = _zeros(12)
    foot_speed_body: array[float32, 12] = _zeros(12)


@dataclass
@annotate.final
class SportModeState_(IdlStruct, typename=_GO + "SportModeState_"):
    """The full firmware ``SportModeState_`` (516 bytes)."""

    stamp: TimeSpec_ = field(default_factory=TimeSpec_)
    error_code: uint32 = 0
    imu_state: IMUState_ = field(default_factory=IMUState_)
    mode: uint8 = 0
    progress: float32 = 0.0
    gait_type: uint8 = 0
    foot_raise_height: float32 = 0.0
    position: array[float32, 3] = _zeros(3)
    body_height: float32 = 0.0
    velocity: array[float32, 3] = _zeros(3)
    yaw_speed: float32 = 0.0
    range_obstacle: array[float32, 4] = _zeros(4)
    foot_force: array[int16, 4] = field(default_factory=lambda: [0] * 4)
    foot_position_body: array[float32, 12] = _zeros(12)
    foot_speed_body: array[float32, 12] = _zeros(12)
    path_point: array[PathPoint_, 10] = field(default_factory=lambda: [PathPoint_() for _ in range(10)])
