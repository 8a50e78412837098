"""The perception -> planner wire form (perception.wire): exact byte layout, round trip of every
field, and the node path (real Zenoh) against the in-process pipeline on the same frames."""

from __future__ import annotations

import dataclasses
import json
import struct
import typing
from pathlib import Path

import numpy as np
import pytest

from go2_safety.errors import InputError
from perception.wire import LOCAL_ONLY, ObstacleLayers, PerceptionResult, decode_perception, encode_perception

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"


def _msg(layers: int = 2) -> PerceptionResult:
    rng = np.random.default_rng(0)
    static = rng.random((13, 21)) < 0.3
    dyn = [rng.random((13, 21)) < 0.1 for _ in range(layers)]
    return PerceptionResult(stamp=1.25, ok=True, gap=False, status="ok", detail="", dropped_frames=3, age_s=0.0,
                            static_occupancy=static, dynamic_layers=dyn,
                            track_ids=np.arange(7, 7 + layers, dtype=np.int64), centroids=rng.random((layers, 2)),
                            velocities_flow=rng.random((layers, 2)), flow_valid=np.array([True, False][:layers]),
                            velocities_kf=rng.random((layers, 2)),
                            image_coverage=np.full((4, 5), 255, np.uint8), timings_ms={"decode": 1.5})


def test_layout_is_length_json_then_packed_bits():
    m = _msg()
    data = encode_perception(m)
    (n,) = struct.unpack_from("<I", data, 0)
    head = json.loads(data[4:4 + n])
    assert head["shape"] == [13, 21] and head["layers"] == 2 and head["stamp"] == 1.25
    per_grid = (13 * 21 + 7) // 8  # 273 cells -> 35 bytes
    assert per_grid == 35
    assert len(data) == 4 + n + 3 * per_grid
    # The first grid's first byte: cells (0,0)..(0,7) of the static layer, most significant bit first.
    bits = m.static_occupancy.reshape(-1)[:8]
    assert data[4 + n] == int("".join("1" if b else "0" for b in bits), 2)


def test_every_field_round_trips_bit_for_bit():
    """Each PerceptionResult field comes back equal (floats exactly), except the local-only ones (None)."""
    m = _msg()
    d, sent = decode_perception(encode_perception(m, sent=12.5))
    assert sent == 12.5 and type(d) is PerceptionResult
    for f in dataclasses.fields(PerceptionResult):
        a, b = getattr(m, f.name), getattr(d, f.name)
        if f.name in LOCAL_ONLY:
            assert b is None, f.name
        elif f.name == "dynamic_layers":
            assert len(a) == len(b) and all(np.array_equal(x, y) and y.dtype == bool for x, y in zip(a, b))
        elif isinstance(a, np.ndarray):
            assert np.array_equal(a, b) and b.dtype == a.dtype and b.shape == a.shape, f.name
        else:
            assert a == b and type(a) is type(b), f.name
    assert d.flow_valid.tolist() == [True, False] and d.timings_ms == {"decode": 1.5}
    assert decode_perception(encode_perception(m)).sent is None


def test_no_obstacle_round_trips():
    m = _msg(layers=0)
    d = decode_perception(encode_perception(m)).result
    assert d.dynamic_layers == [] and d.velocities_kf.shape == (0, 2) and d.track_ids.shape == (0,)


def test_unusable_frame_age_round_trips():
    """A carried-over result before any good frame has age_s = inf (JSON's Infinity, read back as inf)."""
    m = dataclasses.replace(_msg(), ok=False, gap=True, status="undecodable", detail="no JPEG", age_s=float("inf"))
    d = decode_perception(encode_perception(m)).result
    assert d.age_s == float("inf") and not d.ok and d.status == "undecodable" and d.detail == "no JPEG"


def test_the_planning_side_reads_only_what_the_message_has():
    """Every attribute of the protocol the safety and planning stages accept is a PerceptionResult field."""
    wanted = {name for name in vars(ObstacleLayers) if not name.startswith("_")}
    assert wanted == {"stamp", "ok", "detail", "static_occupancy", "dynamic_layers", "velocities_kf",
                      "velocities_flow", "flow_valid", "timings_ms"}
    assert wanted <= {f.name for f in dataclasses.fields(PerceptionResult)} - set(LOCAL_ONLY)
    hints = typing.get_type_hints(PerceptionResult)
    assert hints["stamp"] is float and hints["ok"] is bool


def test_a_field_without_a_codec_fails_encoding(monkeypatch):
    """A new PerceptionResult field must get a wire codec: encoding and decoding name it until it has one."""
    import perception.wire as wire

    @dataclasses.dataclass(frozen=True)
    class Wider(PerceptionResult):
        obstacle_heights: tuple = ()

    data = encode_perception(_msg())
    monkeypatch.setattr(wire, "PerceptionResult", Wider)
    wire._check_codecs.cache_clear()
    try:
        with pytest.raises(TypeError, match="obstacle_heights"):
            encode_perception(_msg())
        with pytest.raises(TypeError, match="obstacle_heights"):
            decode_perception(data)
    finally:
        monkeypatch.undo()
        wire._check_codecs.cache_clear()


@pytest.mark.parametrize("cut", [0, 3, 10, -1])
def test_malformed_messages_raise_input_error(cut):
    data = encode_perception(_msg())
    with pytest.raises(InputError, match="malformed perception message"):
        decode_perception(data[:cut] if cut >= 0 else data + b"\x00")


def test_perception_and_planner_nodes_over_zenoh():
    """Perception node -> Zenoh -> planner node -> Go2Link -> simulated Go2, on loopback with three sessions."""
    from pathlib import Path

    from bridge import Go2Link, SimGo2
    from bridge.transport import open_session, session_config
    from go2_safety.config import load_config
    from go2_safety.experiment.dodgeball import loopback_endpoint
    from go2_safety.experiment.nodes import PerceptionNode, PlannerNode
    from go2_safety.experiment.replay import replay_config
    from go2_safety.recording import RecordingReader, pose_to_xyyaw

    root = Path(__file__).resolve().parents[1]
    rec = root / "data" / "recordings" / "dodgeball_seed0.mcap"
    reader = RecordingReader(rec)
    cfg = replay_config(load_config(root / "configs" / "sim.yaml"), reader, "/camera/image")
    robot_ep, planner_ep = loopback_endpoint(), loopback_endpoint()
    bcfg = cfg.bridge.replace(listen=(), connect=(robot_ep,))
    with SimGo2(bcfg, endpoint=robot_ep) as sim, Go2Link(bcfg, listen=(planner_ep,), connect=(robot_ep,)) as link:
        sim.start()
        link.start()
        camera_session = open_session(session_config(bcfg, listen=(), connect=(planner_ep,)))
        try:
            perception = PerceptionNode(cfg, camera_session)
            from go2_safety.pose import PoseSample

            class SimArenaPose:  # the arena pose (configs/sim.yaml's odometry frame is rotated from it)
                def for_frame(self, stamp, received, payload, now):
                    tr = sim.truth()
                    return PoseSample(now, tr.x, tr.y, tr.yaw, "truth")

            planner = PlannerNode(cfg, link.session, link, pose=SimArenaPose())
            assert link.wait_state(1, 5.0)
            pose, commands = (1.75, 2.75, 0.0), []
            for msg in reader.messages(["/camera/image", "/robot/pose"], end=1.0):
                if msg.topic == "/robot/pose":
                    pose = pose_to_xyyaw(msg.message)
                    continue
                now = link.clock.now()
                n = planner.received
                perception.step(now, bytes(msg.message.data), pose)
                assert planner.wait_received(n + 1, 5.0), "the planner node did not get the perception message"
                cmd = planner.step(link.clock.now())
                if cmd is not None:
                    commands.append(cmd)
        finally:
            camera_session.close()
    assert len(commands) >= 50 and planner.malformed == 0
    statuses = [c.status for c in commands]
    assert "error" not in statuses, statuses
    # Fresh plans on (nearly) every frame; a rare 'failed' QP or a frame delayed past
    # camera.stale_s by the shared machine's load gives a zero command, which is allowed.
    assert sum(s in ("solved", "slack") for s in statuses) >= 0.9 * len(statuses), statuses
    # The capture stamp travelled with the message: frame -> command latency is measurable and small.
    assert all(0.0 <= c.timings_ms.get("planner", 0.0) < 1000.0 for c in commands)
    assert sim.received > 0


class _Clock:
    """A settable monotonic clock shared by both nodes (one host: the measured offset is exactly 0)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class _Sink:
    """The planner node's command sink: a standing robot's state, and every submitted command kept."""

    def __init__(self) -> None:
        from bridge.codec import RobotState

        self.state = RobotState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.submitted: list[tuple[float, float, bool]] = []

    def latest_state(self):
        return self.state

    def submit(self, vx: float, vy: float, stamp: float | None = None, hold: bool = False) -> None:
        self.submitted.append((vx, vy, hold))


def test_node_path_gives_the_in_process_commands():
    """The same recorded frames through Pipeline.step and through PerceptionNode -> real Zenoh (peer mode,
    127.0.0.1, scouting off) -> PlannerNode: every command equal (status, u, h, plan, capture stamp)."""
    from bridge.transport import open_session, session_config
    from go2_safety.config import load_config
    from go2_safety.experiment.dodgeball import loopback_endpoint
    from go2_safety.experiment.nodes import PerceptionNode, PlannerNode
    from go2_safety.experiment.pipeline import Pipeline
    from go2_safety.experiment.replay import replay_config
    from go2_safety.pose import PoseSample
    from go2_safety.recording import RecordingReader, pose_to_xyyaw

    reader = RecordingReader(SHIPPED)
    cfg = replay_config(load_config(ROOT / "configs" / "sim.yaml"), reader, "/camera/image")
    frames, pose = [], (1.75, 2.75, 0.0)
    for msg in reader.messages(["/camera/image", "/robot/pose"], end=0.6):
        if msg.topic == "/robot/pose":
            pose = pose_to_xyyaw(msg.message)
        else:
            frames.append((msg.stamp, bytes(msg.message.data), pose))
    assert len(frames) >= 30

    pipeline = Pipeline(cfg)
    local = [pipeline.step(stamp, image, p, now=stamp) for stamp, image, p in frames]

    class RecordedPose:  # the pose the in-process run planned from, for the frame being planned
        current = frames[0][2]

        def for_frame(self, stamp, received, payload, now):
            return PoseSample(now, *self.current, "recorded")

    ep = loopback_endpoint()
    bcfg = cfg.bridge.replace(listen=(ep,), connect=())
    zc_planner = session_config(bcfg)
    assert json.loads(zc_planner.get_json("scouting/multicast/enabled")) is False
    clock, sink, remote = _Clock(), _Sink(), []
    planner_session = open_session(zc_planner)
    camera_session = open_session(session_config(bcfg, listen=(), connect=(ep,)))
    try:
        arena_pose = RecordedPose()
        planner = PlannerNode(cfg, planner_session, sink, pose=arena_pose, monotonic=clock)
        perception = PerceptionNode(cfg, camera_session, monotonic=clock)
        for stamp, image, p in frames:
            clock.t = stamp
            arena_pose.current = p
            n = planner.received
            perception.step(stamp, image, p)
            assert planner.wait_received(n + 1, 10.0), "the planner node did not get the perception message"
            remote.append(planner.step(stamp))
    finally:
        camera_session.close()
        planner_session.close()
    assert planner.malformed == 0 and len(remote) == len(local) and len(sink.submitted) == len(local)
    fresh = sum(c.fresh for c in local)
    assert fresh >= 0.9 * len(local), [c.status for c in local]  # the comparison covers real plans
    for k, (a, b) in enumerate(zip(local, remote)):
        assert b is not None, k
        assert (a.status, a.capture_stamp, a.detail) == (b.status, b.capture_stamp, b.detail), k
        assert np.array_equal(a.u, b.u) and np.array_equal(a.plan, b.plan), k
        assert a.h == b.h or (np.isnan(a.h) and np.isnan(b.h)), k
        assert sink.submitted[k] == (float(a.u[0]), float(a.u[1]), not a.fresh), k


def test_planner_node_replans_between_messages_under_replan_tick():
    """controller.replan: tick: one perception message updates h; every later step re-plans from
    the pose at that instant (the plan starts there, xi_0 = x_k) and is submitted; no step before
    the first field."""
    from bridge.transport import open_session, session_config
    from go2_safety.config import load_config
    from go2_safety.experiment.dodgeball import loopback_endpoint
    from go2_safety.experiment.nodes import PerceptionNode, PlannerNode
    from go2_safety.experiment.replay import replay_config
    from go2_safety.pose import PoseSample
    from go2_safety.recording import RecordingReader

    reader = RecordingReader(SHIPPED)
    base = load_config(ROOT / "configs" / "sim.yaml")
    cfg = replay_config(base.replace(controller=base.controller.replace(replan="tick")), reader, "/camera/image")
    (msg,) = list(reader.messages(["/camera/image"], end=0.01))

    class MovingPose:
        current = (1.75, 2.75, 0.0)

        def for_frame(self, stamp, received, payload, now):
            return PoseSample(now, *self.current, "test")

    ep = loopback_endpoint()
    bcfg = cfg.bridge.replace(listen=(ep,), connect=())
    clock, sink, pose = _Clock(), _Sink(), MovingPose()
    planner_session = open_session(session_config(bcfg))
    camera_session = open_session(session_config(bcfg, listen=(), connect=(ep,)))
    try:
        planner = PlannerNode(cfg, planner_session, sink, pose=pose, monotonic=clock)
        perception = PerceptionNode(cfg, camera_session, monotonic=clock)
        assert planner.step(0.0) is None  # no field yet: nothing planned
        perception.step(0.0, bytes(msg.message.data), pose.current)
        assert planner.wait_received(1, 10.0)
        cmds = []
        for k, p in enumerate([(1.75, 2.75, 0.0), (1.72, 2.70, 0.0), (1.70, 2.65, 0.0)]):
            pose.current = p
            clock.t = 0.01 * k
            cmds.append(planner.step(clock.t))
    finally:
        camera_session.close()
        planner_session.close()
    assert all(c is not None and c.fresh for c in cmds), [c and c.status for c in cmds]
    for c, p in zip(cmds, [(1.75, 2.75), (1.72, 2.70), (1.70, 2.65)]):
        assert np.allclose(c.plan[0], p, atol=1e-6)
    assert len(sink.submitted) == 3
