"""Wire format: byte layouts written out by hand from the unitree_sdk2 IDL (XCDR1, little endian).

XCDR1 aligns each primitive to its size relative to the first byte after the 4-byte
encapsulation header; strings are uint32 length (including the NUL) + bytes + NUL;
sequences are uint32 count + elements; booleans are one byte.
"""

from __future__ import annotations

import json
import math
import struct
import threading

import pytest

from bridge.codec import (
    STATE_SIZE, STATE_SIZE_NO_PATH, RobotState, WireError, decode_request, decode_response, decode_state, encode,
)
from bridge.idl import Request_, Response_, ResponseHeader_, ResponseStatus_, RequestIdentity_, SportModeState_
from bridge.requests import Api, RequestFactory, parse_move
from go2_safety.errors import InputError

HEADER_LE = b"\x00\x01\x00\x00"
IDENT = 0x0123456789ABCDEF


def hand_request(ident: int, api_id: int, param: str, noreply: bool) -> bytes:
    """Request_ laid out field by field from the IDL (data offsets in the comments)."""
    text = param.encode() + b"\x00"
    body = b"".join([
        struct.pack("<q", ident),        # 0  header.identity.id      int64
        struct.pack("<q", api_id),       # 8  header.identity.api_id  int64
        struct.pack("<q", 0),            # 16 header.lease.id         int64
        struct.pack("<i", 0),            # 24 header.policy.priority  int32
        struct.pack("<B", noreply),      # 28 header.policy.noreply   boolean
        b"\x00" * 3,                     # 29 pad to 4 for the string length
        struct.pack("<I", len(text)),    # 32 parameter length (with NUL)
        text,                            # 36 parameter bytes + NUL
    ])
    body += b"\x00" * (-len(body) % 4)   # pad to 4 for the sequence length
    body += struct.pack("<I", 0)         # binary: sequence<uint8> of length 0
    return HEADER_LE + body


def test_move_request_is_the_76_byte_idl_layout():
    factory = RequestFactory()
    req = factory.move(0.5, 0.0, 0.0, identity=IDENT)
    param = '{"x": 0.5, "y": 0.0, "z": 0.0}'  # json.dumps as unitree_sdk2_python's SportClient.Move
    assert req.parameter == param
    expected = hand_request(IDENT, 1008, param, noreply=True)
    assert len(expected) == 76
    assert encode(req) == expected


def test_stop_move_and_damp_layouts():
    factory = RequestFactory()
    for api, make in ((1003, factory.stop_move), (1001, factory.damp)):
        req = make()
        assert req.header.identity.api_id == api and req.parameter == "{}"
        assert req.header.policy.noreply is False  # these calls expect a Response_
        assert encode(req) == hand_request(req.header.identity.id, api, "{}", noreply=False)


def test_request_roundtrip_and_move_parse():
    req = RequestFactory().move(-1.25, 0.5, 2.0)
    back = decode_request(encode(req))
    assert back == req
    assert parse_move(back) == (-1.25, 0.5, 2.0)


@pytest.mark.parametrize("api", [Api.DAMP, Api.BALANCE_STAND, Api.STOP_MOVE, Api.STAND_UP, Api.STAND_DOWN, Api.RECOVERY_STAND])
def test_other_builders_carry_their_api_id(api):
    f = RequestFactory()
    builder = {Api.DAMP: f.damp, Api.BALANCE_STAND: f.balance_stand, Api.STOP_MOVE: f.stop_move,
               Api.STAND_UP: f.stand_up, Api.STAND_DOWN: f.stand_down, Api.RECOVERY_STAND: f.recovery_stand}[api]
    req = decode_request(encode(builder()))
    assert req.header.identity.api_id == int(api)
    assert json.loads(req.parameter) == {}


def test_identity_ids_unique_and_increasing_across_threads():
    f = RequestFactory()
    ids: list[int] = []
    lock = threading.Lock()

    def work():
        mine = [f.move(0, 0, 0).header.identity.id for _ in range(500)]
        assert mine == sorted(mine)
        with lock:
            ids.extend(mine)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(ids)) == 2000


def test_move_refuses_non_finite():
    with pytest.raises(InputError, match="finite"):
        RequestFactory().move(math.nan, 0, 0)


def test_response_layout():
    resp = Response_(header=ResponseHeader_(identity=RequestIdentity_(id=IDENT, api_id=1003),
                                            status=ResponseStatus_(code=3104)), data="", binary=[])
    expected = HEADER_LE + struct.pack("<qqiI", IDENT, 1003, 3104, 1) + b"\x00" + b"\x00" * 3 + struct.pack("<I", 0)
    assert encode(resp) == expected
    assert decode_response(expected).header.status.code == 3104


# --- SportModeState_ -------------------------------------------------------------------------------

def hand_state(with_path: bool) -> bytes:
    """SportModeState_ packed field by field from the IDL (data offsets in the comments)."""
    b = b"".join([
        struct.pack("<iI", 12, 500_000_000),           # 0   stamp.sec, stamp.nanosec
        struct.pack("<I", 1013),                       # 8   error_code
        struct.pack("<4f", 0.5, 0.0, 0.0, 0.5),         # 12  imu.quaternion (w, x, y, z)
        struct.pack("<3f", 0.0, 0.0, 0.25),            # 28  imu.gyroscope
        struct.pack("<3f", 0.0, 0.0, 9.75),            # 40  imu.accelerometer
        struct.pack("<3f", 0.0, 0.0, 1.5),             # 52  imu.rpy (yaw = 1.5)
        struct.pack("<B", 41),                         # 64  imu.temperature
        struct.pack("<B", 3),                          # 65  mode
        b"\x00\x00",                                   # 66  pad to 4
        struct.pack("<f", 0.0),                        # 68  progress
        struct.pack("<B", 1),                          # 72  gait_type
        b"\x00" * 3,                                   # 73  pad to 4
        struct.pack("<f", 0.08),                       # 76  foot_raise_height
        struct.pack("<3f", 1.75, 2.5, 0.0),            # 80  position
        struct.pack("<f", 0.32),                       # 92  body_height
        struct.pack("<3f", 0.5, -0.25, 0.0),           # 96  velocity
        struct.pack("<f", 0.25),                       # 108 yaw_speed
        struct.pack("<4f", 1, 2, 3, 4),                # 112 range_obstacle
        struct.pack("<4h", 10, 20, 30, -40),           # 128 foot_force
        struct.pack("<12f", *range(12)),               # 136 foot_position_body
        struct.pack("<12f", *range(12)),               # 184 foot_speed_body
    ])
    assert len(b) == 232
    if with_path:
        b += b"".join(struct.pack("<7f", k, k, k, k, k, k, k) for k in range(10))  # 232 path_point[10]
    return HEADER_LE + b


@pytest.mark.parametrize("with_path, size", [(True, 516), (False, 236)])
def test_hand_packed_state_decodes(with_path, size):
    payload = hand_state(with_path)
    assert len(payload) == size
    s = RobotState.from_msg(decode_state(payload))
    assert s.stamp == pytest.approx(12.5)
    assert (s.x, s.y, s.yaw) == pytest.approx((1.75, 2.5, 1.5))
    assert (s.vx, s.vy, s.yaw_speed) == pytest.approx((0.5, -0.25, 0.25))
    assert (s.error_code, s.mode) == (1013, 3)
    assert s.body_height == pytest.approx(0.32)


def test_state_roundtrip_is_516_bytes_and_fields_sit_at_the_idl_offsets():
    st = RobotState(stamp=3.25, x=1.0, y=-2.0, yaw=0.75, vx=0.3, vy=-0.1, yaw_speed=0.2, body_height=0.32,
                    error_code=1015, mode=3)
    payload = encode(st.to_msg())
    assert len(payload) == STATE_SIZE == 516
    d = payload[4:]
    assert struct.unpack_from("<iI", d, 0) == (3, 250_000_000)
    assert struct.unpack_from("<f", d, 52 + 8)[0] == pytest.approx(0.75)          # imu.rpy[2]
    w, _, _, z = struct.unpack_from("<4f", d, 12)
    assert (w, z) == pytest.approx((math.cos(0.375), math.sin(0.375)), abs=1e-6)  # yaw quaternion
    assert struct.unpack_from("<3f", d, 80) == pytest.approx((1.0, -2.0, 0.0))    # position
    assert struct.unpack_from("<3f", d, 96) == pytest.approx((0.3, -0.1, 0.0))    # velocity
    assert struct.unpack_from("<f", d, 108)[0] == pytest.approx(0.2)              # yaw_speed
    back = RobotState.from_msg(decode_state(payload))
    for name in ("stamp", "x", "y", "yaw", "vx", "vy", "yaw_speed", "body_height"):
        assert getattr(back, name) == pytest.approx(getattr(st, name), abs=1e-6), name
    assert STATE_SIZE_NO_PATH == 236


def test_big_endian_state_is_accepted():
    msg = SportModeState_()
    msg.position = [1.0, 2.0, 0.0]
    from pycdr2 import Endianness
    payload = msg.serialize(endianness=Endianness.Big)
    assert payload[:4] == b"\x00\x00\x00\x00"
    assert RobotState.from_msg(decode_state(payload)).y == 2.0


@pytest.mark.parametrize(
    "payload, match",
    [
        (b"", "encapsulation header"),
        (b"\x00\x07\x00\x00" + b"\x00" * 512, "encapsulation header"),   # XCDR2 header
        (hand_state(True)[:300], "expected 516"),
        (b"\xff" * 516, "encapsulation header"),
    ],
)
def test_malformed_state_raises_wire_error(payload, match):
    with pytest.raises(WireError, match=match):
        decode_state(payload)


@pytest.mark.parametrize("payload", [
    HEADER_LE + b"\x01\x02",                                  # truncated
    hand_request(1, 1008, "{}", True)[:-6],                   # cut inside the string
    HEADER_LE + struct.pack("<qqqiB3xI", 1, 1008, 0, 0, 1, 1_000_000),  # string longer than the payload
])
def test_malformed_request_raises_wire_error(payload):
    with pytest.raises(WireError):
        decode_request(payload)
    assert issubclass(WireError, ValueError)


def test_parse_move_rejects_bad_json():
    bad = Request_()
    bad.parameter = '{"x": 1}'
    with pytest.raises(InputError, match="Move parameter"):
        parse_move(bad)
