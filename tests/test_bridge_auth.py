"""Issue 13, findings 3 and 4: authenticated links off loopback, plausibility of requests and states.

Finding 3: anyone on the network could command the robot or fake its state (a state of a
header + random bytes decoded as valid, ``{"x":"1.0","y":true}`` was obeyed as (1, 1)).
Finding 4: the camera's Zenoh session listened on all interfaces, bypassing the listen
guard, and the guard was a string match (``tcp/0``, ``tcp/[::0]``, ``tcp/0x0`` passed).
"""

from __future__ import annotations

import json
import math
import random
import struct
from pathlib import Path

import pytest

from _bridge_testkit import loopback, sim_and_link, wait_until
from bridge.codec import RobotState, encode
from bridge.idl import Request_, RequestHeader_, RequestIdentity_, RequestLease_, RequestPolicy_
from bridge.plausibility import StateChecker
from bridge.requests import Api, parse_move
from bridge.transport import check_endpoint_security, endpoint_is_loopback, session_config
from go2_safety.config import Config, load_config
from go2_safety.config.bridge import BridgeConfig, PlausibilityConfig
from go2_safety.errors import ConfigError, InputError

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "configs" / "zenoh-secure.json5"


def _move_request(parameter: str) -> Request_:
    header = RequestHeader_(identity=RequestIdentity_(id=1, api_id=int(Api.MOVE)), lease=RequestLease_(id=0),
                            policy=RequestPolicy_(priority=0, noreply=True))
    return Request_(header=header, parameter=parameter, binary=[])


# -- finding 4: the endpoint rule resolves addresses ----------------------------------------------
@pytest.mark.parametrize("ep", ["tcp/0:7447", "tcp/[::0]:7447", "tcp/0x0:7447", "tcp/0.0.0.0:7447", "udp/[::]:7447",
                                "tcp/192.168.123.18:7447", "tcp/10.0.0.1:7447"])
def test_non_loopback_plain_endpoints_are_refused_for_listen_and_connect(ep):
    assert not endpoint_is_loopback(ep)
    with pytest.raises(ConfigError, match="refusing to listen on"):
        session_config(BridgeConfig(listen=(ep,)))
    with pytest.raises(ConfigError, match="refusing to connect to"):
        session_config(BridgeConfig(connect=(ep,)))


@pytest.mark.parametrize("ep", ["tcp/127.0.0.1:7447", "tcp/127.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447",
                                "tcp/2130706433:7447", "unixsock-stream//tmp/go2.sock"])
def test_loopback_spellings_are_loopback(ep):
    assert endpoint_is_loopback(ep)
    session_config(BridgeConfig(listen=(ep,), connect=()))


def test_tls_off_loopback_needs_mutual_tls_and_a_deny_by_default_acl():
    ep = "tls/192.168.123.18:7447"
    with pytest.raises(ConfigError, match="enable_mtls"):  # TLS alone is not enough
        session_config(BridgeConfig(connect=(ep,)))
    zc = session_config(BridgeConfig(connect=(ep,), zenoh_config=str(TEMPLATE)))  # mTLS + ACL: accepted
    assert json.loads(zc.get_json("connect/endpoints")) == [ep]
    with pytest.raises(ConfigError, match="plain tcp"):  # the template does not make plain tcp acceptable
        session_config(BridgeConfig(connect=("tcp/192.168.123.18:7447",), zenoh_config=str(TEMPLATE)))
    check_endpoint_security((ep,), (), session_config(BridgeConfig()), insecure=True)  # explicit opt-out only


def test_every_session_goes_through_the_rule_camera_nodes_guard(monkeypatch):
    from bridge.guard import Guard
    from bridge.guard_client import GuardClient
    from go2_safety.experiment.nodes import run_perception_node
    from perception.sources.zenoh import ZenohSource

    base = load_config(ROOT / "configs" / "sim.yaml")
    bad = base.replace(
        camera=base.camera.replace(source="zenoh", uri="lab/camera"),
        bridge=base.bridge.replace(listen=("tcp/0x0:7447",)))
    with pytest.raises(ConfigError, match="camera: refusing to listen on 'tcp/0x0:7447'"):
        ZenohSource.from_config(bad)
    with pytest.raises(ConfigError, match="refusing to listen"):
        session_config(base.bridge, listen=("tcp/[::0]:7447",), what="camera")
    with pytest.raises(ConfigError, match="refusing to listen"):
        run_perception_node(bad, duration_s=0.0)
    guard_bad = base.bridge.replace(guard=base.bridge.guard.replace(listen=("tcp/0:7448",),
                                                                    connect=("tcp/0:7448",)))
    with pytest.raises(ConfigError, match="refusing to"):
        Guard(guard_bad.replace(connect=(loopback(),)))
    with pytest.raises(ConfigError, match="planner: refusing to connect to 'tcp/0:7448'"):
        GuardClient(guard_bad)


def _listening_sockets() -> set[str]:
    """Local addresses of this process's listening TCP sockets (from /proc)."""
    import os

    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:  # 0A = LISTEN
                    out.add(cols[1])
    return out


@pytest.mark.network
@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
def test_camera_session_listens_only_where_configured():
    """The camera session is built by session_config: no listener unless bridge.listen names one."""
    from perception.sources.zenoh import ZenohSource

    base = Config()
    cfg = base.replace(camera=base.camera.replace(source="zenoh", uri="lab/camera"),
                       bridge=base.bridge.replace(connect=(loopback(),)))
    before = _listening_sockets()
    src = ZenohSource.from_config(cfg)
    try:
        assert _listening_sockets() - before == set()  # the old code listened on every interface (a peer's default)
    finally:
        src.close()
    ep = loopback()
    port = int(ep.rsplit(":", 1)[1])
    src = ZenohSource.from_config(cfg.replace(bridge=cfg.bridge.replace(listen=(ep,))))
    try:
        assert _listening_sockets() - before == {f"0100007F:{port:04X}"}  # 127.0.0.1:port, nothing else
    finally:
        src.close()


def test_shipped_lab_config_uses_the_secure_template():
    b = load_config(ROOT / "configs" / "lab.yaml").bridge
    assert Path(b.zenoh_config).name == "zenoh-secure.json5"
    zc = session_config(b)
    assert json.loads(zc.get_json("access_control/enabled")) is True
    assert json.loads(zc.get_json("transport/link/tls/enable_mtls")) is True
    assert all(ep.startswith("tls/") for ep in b.connect + b.guard.listen + b.guard.connect)


# -- finding 3: plausibility of Moves and states --------------------------------------------------
@pytest.mark.parametrize("param", ['{"x":"1.0","y":true}', '{"x":"1.0","y":0.0,"z":0.0}', '{"x":1.0,"y":true,"z":0}',
                                   '{"x":1e309,"y":0,"z":0}', '{"x":9.0,"y":0,"z":0}', '{"x":0,"y":0,"z":0,"w":1}',
                                   '[1, 2, 3]', '{"x":0,"y":0}', 'NaN'])
def test_implausible_moves_are_refused(param):
    with pytest.raises(InputError):
        parse_move(_move_request(param))


def test_plausible_move_parses():
    assert parse_move(_move_request('{"x": 1, "y": -0.5, "z": 0.25}')) == (1.0, -0.5, 0.25)


def test_state_checker_ranges_and_jumps():
    chk = StateChecker(PlausibilityConfig())
    nan = RobotState(stamp=0.0, x=math.nan, y=2.0, yaw=0.1, vx=0.5, vy=0.0, yaw_speed=0.0)
    assert chk.check(nan, 0.0)[0] == "state_nonfinite"
    ok = RobotState(stamp=0.0, x=1.0, y=2.0, yaw=0.1, vx=0.5, vy=0.0, yaw_speed=0.0, body_height=0.32)
    assert chk.check(ok, 0.0) is None
    for bad, code in [(dict(x=-1.8e19), "state_position_range"), (dict(vx=40.0), "state_speed_range"),
                      (dict(yaw=7.0), "state_yaw_range"), (dict(yaw_speed=50.0), "state_yaw_rate_range"),
                      (dict(body_height=-3.0), "state_height_range")]:
        s = RobotState(**{f: getattr(ok, f) for f in ok.__slots__} | bad)
        assert chk.check(s, 0.005)[0] == code
    # 0.1 s later the robot can have moved at most 5 m/s * 0.1 s + 0.05 m = 0.55 m
    near = RobotState(**{f: getattr(ok, f) for f in ok.__slots__} | {"x": 1.5})
    far = RobotState(**{f: getattr(ok, f) for f in ok.__slots__} | {"x": 1.6})
    assert chk.check(far, 0.1)[0] == "state_position_jump"
    assert chk.check(near, 0.1) is None
    # a jump that then stays put (one consistent stream: carried, odometry reset) is a relocation
    moved = RobotState(**{f: getattr(ok, f) for f in ok.__slots__} | {"x": 3.0})
    codes = [chk.check(moved, 0.1 + 0.005 * k)[0] for k in range(1, 11)]
    assert codes == ["state_position_jump"] * 9 + ["state_relocated"]
    assert chk.check(moved, 0.16) is None  # from then on the new position is the robot's
    # a spoofer alternating with the real stream never gets there
    chk.reset()
    assert chk.check(ok, 0.0) is None
    spoof = RobotState(**{f: getattr(ok, f) for f in ok.__slots__} | {"x": 0.2, "y": 0.3})
    other = RobotState(**{f: getattr(ok, f) for f in ok.__slots__} | {"x": 3.2, "y": 3.3})
    got = [chk.check(spoof if k % 2 else other, 0.005 * k) for k in range(1, 41)]
    assert all(g is not None and g[0] == "state_position_jump" for g in got)


@pytest.mark.network
def test_random_state_bytes_and_a_spoofed_pose_are_rejected_counted_and_never_reach_the_planner():
    with sim_and_link() as (sim, link, _clock):
        assert wait_until(lambda: sim.advance(0.0) is not None and link.latest_state() is not None, 10.0)
        rng = random.Random(13)
        header = encode(link.latest_state().to_msg())[:4]
        n_junk = 0
        for _ in range(40):
            body = bytes(rng.getrandbits(8) for _ in range(512))
            sim.session.put(link.keys.state, header + body)
            n_junk += 1
        spoof = RobotState(stamp=1.0, x=0.2, y=0.3, yaw=0.0, vx=0.0, vy=0.0, yaw_speed=0.0, body_height=0.32)
        sim.session.put(link.keys.state, encode(spoof.to_msg()))  # plausible by itself, 2.8 m from the robot
        assert wait_until(lambda: sum(link.rejected.values()) >= n_junk + 1, 10.0), link.rejected
        assert wait_until(lambda: link.rejected["state_position_jump"] >= 1, 10.0)
        st = link.latest_state()
        assert all(math.isfinite(v) and abs(v) < 100 for v in (st.x, st.y, st.vx, st.vy))
        assert (st.x, st.y) == pytest.approx((1.75, 2.75), abs=1e-6)  # still the real robot's pose
        assert wait_until(lambda: sum(link.rejected.values()) == len(link.events.of_kind("rejected")), 10.0)
        rejected = link.events.of_kind("rejected")
        assert rejected and all(e.reason.startswith("state_") for e in rejected)


@pytest.mark.network
def test_string_and_boolean_moves_are_not_obeyed_by_the_simulated_robot():
    with sim_and_link() as (sim, link, _clock):
        assert wait_until(lambda: link.peer_connected, 10.0)
        link._pub.put(encode(_move_request('{"x":"1.0","y":true}')))
        link._pub.put(encode(_move_request('{"x":"1.0","y":true,"z":0}')))
        assert wait_until(lambda: sim.rejected["bad_move"] == 2, 10.0)
        sim.advance(0.5)
        tr = sim.truth()
        assert (tr.cmd_vx, tr.cmd_vy) == (0.0, 0.0) and math.hypot(tr.vx, tr.vy) == 0.0


def test_guard_command_wire_rejects_bad_types_sizes_and_nan():
    from bridge.guard_wire import GuardCommand, decode_command, encode_command

    good = encode_command(GuardCommand(7, 1.0, 0.5, -0.25, 0.0))
    assert decode_command(good) == GuardCommand(7, 1.0, 0.5, -0.25, 0.0)
    for data, code in [(good[:20], "command_size"), (b"XXXX" + good[4:], "command_magic"),
                       (good[:-1] + b"\x80", "command_flags"), (json.dumps({"x": "1.0", "y": True}).encode(), "command_"),
                       (encode_command(GuardCommand(8, 1.0, math.nan, 0.0, 0.0)), "nonfinite_command")]:
        with pytest.raises(InputError, match=code):
            decode_command(data)
    assert struct.calcsize("<4sQdddddB") == len(good)
