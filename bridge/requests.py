"""Sport-service requests with Unitree's API ids, JSON parameters and unique identity ids.

The builders mirror unitree_sdk2_python's ``SportClient``: Move is sent without reply
(``policy.noreply = true``) with ``json.dumps({"x": vx, "y": vy, "z": vyaw})`` (body frame,
m/s and rad/s); the other calls carry ``"{}"`` and expect a Response_.
"""

from __future__ import annotations

import json
import math
import threading
import time
from enum import IntEnum

from bridge.idl import Request_, RequestHeader_, RequestIdentity_, RequestLease_, RequestPolicy_
from go2_safety.config.bridge import GO2_LIMITS  # documented Go2 Move limits (re-exported; defined with the config)
from go2_safety.errors import InputError


class Api(IntEnum):
    """Go2 sport-service API ids."""

    DAMP = 1001
    BALANCE_STAND = 1002
    STOP_MOVE = 1003
    STAND_UP = 1004
    STAND_DOWN = 1005
    RECOVERY_STAND = 1006
    EULER = 1007
    MOVE = 1008
    SIT = 1009
    RISE_SIT = 1010
    SWITCH_GAIT = 1011
    BODY_HEIGHT = 1013
    SPEED_LEVEL = 1015
    TRAJECTORY_FOLLOW = 1018
    GET_STATE = 1034
    HEART = 1036




class RequestFactory:
    """Builds Request_ messages with strictly increasing identity ids.

    Ids start at the wall clock in nanoseconds (unique across restarts, as in the SDK)
    and increase by at least one per request, also across threads.
    """

    def __init__(self, first_id: int | None = None) -> None:
        self._lock = threading.Lock()
        self._last = (time.time_ns() if first_id is None else first_id) - 1

    def _next_id(self) -> int:
        with self._lock:
            self._last = max(self._last + 1, time.time_ns())
            return self._last

    def make(self, api: Api, parameter: str = "{}", *, noreply: bool = False, identity: int | None = None) -> Request_:
        ident = self._next_id() if identity is None else identity
        header = RequestHeader_(
            identity=RequestIdentity_(id=ident, api_id=int(api)),
            lease=RequestLease_(id=0),
            policy=RequestPolicy_(priority=0, noreply=noreply),
        )
        return Request_(header=header, parameter=parameter, binary=[])

    def move(self, vx: float, vy: float, vyaw: float, *, identity: int | None = None) -> Request_:
        """Move(vx, vy, vyaw) in the body frame [m/s, m/s, rad/s]; no clamping here."""
        values = (float(vx), float(vy), float(vyaw))
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"Move({vx}, {vy}, {vyaw}): velocities must be finite numbers")
        param = json.dumps({"x": values[0], "y": values[1], "z": values[2]})
        return self.make(Api.MOVE, param, noreply=True, identity=identity)

    def stop_move(self) -> Request_:
        return self.make(Api.STOP_MOVE)

    def damp(self) -> Request_:
        return self.make(Api.DAMP)

    def balance_stand(self) -> Request_:
        return self.make(Api.BALANCE_STAND)

    def stand_up(self) -> Request_:
        return self.make(Api.STAND_UP)

    def stand_down(self) -> Request_:
        return self.make(Api.STAND_DOWN)

    def recovery_stand(self) -> Request_:
        return self.make(Api.RECOVERY_STAND)


def parse_move(request: Request_) -> tuple[float, float, float]:
    """(vx, vy, vyaw) of a Move request; :class:`InputError` if it is not a plausible Move.

    The parameter must be a JSON object with exactly the numbers ``x``, ``y``, ``z`` (JSON
    numbers, not strings or booleans: ``{"x": "1.0", "y": true}`` is refused), finite and
    within the documented Go2 limits :data:`GO2_LIMITS`.
    """
    try:
        p = json.loads(request.parameter)
    except ValueError as err:
        raise InputError(f"Move parameter {request.parameter!r} is not JSON: {err}") from None
    if not isinstance(p, dict) or set(p) != {"x", "y", "z"}:
        raise InputError(f"Move parameter {request.parameter!r} is not a JSON object with exactly x, y, z")
    values = []
    for name, key in (("vx", "x"), ("vy", "y"), ("vyaw", "z")):
        v = p[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"Move parameter {key!r} = {v!r} is a {type(v).__name__}, not a number")
        v = float(v)
        lo, hi = GO2_LIMITS[name]
        if not math.isfinite(v) or not lo <= v <= hi:
            raise InputError(f"Move parameter {key!r} = {v!r} outside the Go2 limits [{lo}, {hi}]")
        values.append(v)
    return values[0], values[1], values[2]
